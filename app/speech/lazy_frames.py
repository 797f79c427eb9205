"""Per-frame feature matrices computed in frame order as rows are asked for.

A long utterance's first frames then wait only for the features of its first block: the speech encoder
slices its blocks in order, and each slice computes the rows up to its end, once.
"""

from __future__ import annotations

from typing import Any

import numpy as np


class LazyFrames:
    """(n_frames, dim) float32 rows; ``frames[a:b]`` computes up to ``b``, ``np.asarray(frames)`` everything.

    Subclasses compute rows ``start .. stop - 1`` into ``out`` in :meth:`_compute`, always in order.
    """

    def __init__(self, n_frames: int, dim: int) -> None:
        self.shape = (n_frames, dim)
        self.dtype = np.dtype(np.float32)
        self._rows = np.empty(self.shape, dtype=np.float32)
        self._done = 0

    def _compute(self, start: int, stop: int, out: np.ndarray) -> None:
        raise NotImplementedError

    def __len__(self) -> int:
        return self.shape[0]

    def _fill(self, stop: int) -> None:
        stop = min(max(stop, 0), self.shape[0])
        if stop > self._done:
            self._compute(self._done, stop, self._rows[self._done : stop])
            self._done = stop

    def __getitem__(self, key: slice) -> np.ndarray:
        if not isinstance(key, slice) or key.step not in (None, 1):
            raise TypeError(f"{type(self).__name__} supports contiguous slices only")
        self._fill(key.indices(self.shape[0])[1])
        return self._rows[key]

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        self._fill(self.shape[0])
        return self._rows if dtype is None else self._rows.astype(dtype)
