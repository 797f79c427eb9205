"""Live input: poses from audio and words that arrive while the person is still speaking.

A :class:`LiveGenerator` takes raw PCM chunks of any length and word lists at any time, and gives back
every pose whose inputs are complete. Frame t's speech code reads input frames t - past .. t + future - 1,
and audio frame i reads samples up to (i + 1) × HOP, so pose t leaves as soon as the samples up to
(t + future) × HOP have arrived: the model's look-ahead (1 s at 20 FPS), plus the frames a smoothing bundle
holds back (app.inference.smoothing), is the floor of the delay.
Every step is the offline one (soxr's stream is bit-identical to its one-shot resampling, audio rows use
the offline framing, noise is the same single draw, text vectors use the same word windows), so when the
words arrive before their frames are due the poses equal the offline rollout.
"""

from __future__ import annotations

import bisect
import json
from collections.abc import Sequence

import numpy as np
import soxr

from app.errors import InvalidAudio, InvalidTranscript, OverLimit, shortened
from app.inference.generator import GestureModel, PoseLoop, correlated
from app.inference.smoothing import Smoother
from app.speech.acoustic import audio_frames_at
from app.speech.audio import (
    HOP, MAX_CHANNELS, MAX_FLOAT_PEAK, MAX_SAMPLE_RATE, MIN_SAMPLE_RATE, SAMPLE_RATE, downmix, frame_count,
)
from app.speech.text import WordVectors, frame_words, token_budget
from app.speech.timed_words import RawWord, spoken_words
from app.speech.transcripts import OVERLAP_TOLERANCE, Word, check_word_rate, validate_words

ENCODINGS = {"pcm_s16le": (np.dtype("<i2"), 1.0 / 32768.0), "float32le": (np.dtype("<f4"), 1.0)}


class LiveGenerator:
    """One live utterance: feed :meth:`add_audio` / :meth:`add_words`, then :meth:`finish`.

    Each call returns the new poses, (n, pose_dim) float64 expmap radians at the model's rate.
    """

    def __init__(self, model: GestureModel, seed: int, *, sample_rate: int, channels: int, encoding: str,
                 max_seconds: float, max_words: int) -> None:
        sample_rate, channels = _whole(sample_rate), _whole(channels)  # 16000.0: what Python's and JS audio APIs give
        if not isinstance(encoding, str) or encoding not in ENCODINGS:
            raise InvalidAudio(f"encoding {shortened(repr(encoding))} is not supported; send one of {sorted(ENCODINGS)}.")
        if sample_rate is None:
            raise InvalidAudio(f'the start message has no "sample_rate"; send the audio\'s samples a second, '
                               f"{MIN_SAMPLE_RATE} to {MAX_SAMPLE_RATE}.")
        for name, value in (("sample_rate", sample_rate), ("channels", channels)):
            if type(value) is not int:  # "16000", true, 16000.5: the JSON value is of the wrong kind
                raise InvalidAudio(f"{name} is {shortened(_json(value))}; send it as a whole JSON number, like "
                                   f"{{\"{name}\": {16000 if name == 'sample_rate' else 1}}}.")
        if not MIN_SAMPLE_RATE <= sample_rate <= MAX_SAMPLE_RATE:
            raise InvalidAudio(f"sample_rate {sample_rate} is not supported; send {MIN_SAMPLE_RATE} to {MAX_SAMPLE_RATE} Hz.")
        if not 1 <= channels <= MAX_CHANNELS:
            raise InvalidAudio(f"channels {channels} is not supported; send 1 to {MAX_CHANNELS} interleaved channels.")
        self.model, self.seed = model, seed
        self.sample_rate, self.channels = sample_rate, channels
        self._dtype, self._scale = ENCODINGS[encoding]
        self._max_seconds, self._max_words = max_seconds, max_words
        self._pending = b""  # bytes of an incomplete sample frame, kept for the next chunk
        self._resampler = (soxr.ResampleStream(sample_rate, SAMPLE_RATE, 1, dtype="float32", quality="HQ")
                           if sample_rate != SAMPLE_RATE else None)
        self._samples = Rows(1, SAMPLE_RATE * 10)  # 16 kHz mono

        self.input_frames = 0  # sample frames (all channels) received: the offline duration's numerator
        features = model._features
        self._features = features
        self._audio = Rows(features.audio_dim)  # normalised audio rows made so far
        self._noise_rng = np.random.default_rng(seed)  # the offline noise is one draw; rows are its prefix
        self._noise = Rows(model.noise_dim)
        self.words: list[Word] = []  # sorted by (start, end), none overlapping
        self._times: list[tuple[float, float]] = []  # (start, end) of each word, for bisect
        self._last_end = 0.0
        self._vectors: WordVectors | None = None
        self._stale: WordVectors | None = None  # the vectors before the latest words
        self._owner: np.ndarray | None = None  # the word at each frame up to the last word's end (-1: none)
        self._loop = PoseLoop(model)
        self._smoother = Smoother(model.smoothing, model.pose_dim)  # holds back its radius of frames
        self.made = 0  # poses made so far
        self.finished = False

    @property
    def seconds(self) -> float:
        return self.input_frames / self.sample_rate

    def add_audio(self, raw: bytes) -> np.ndarray:
        """Append interleaved samples (any length, even mid-sample); return the poses now complete."""
        if self.finished:
            raise InvalidAudio("audio after the end message; start a new session.")
        data = self._pending + raw
        width = self._dtype.itemsize * self.channels
        usable = len(data) - len(data) % width
        self._pending = data[usable:]
        samples = np.frombuffer(data[:usable], dtype=self._dtype).reshape(-1, self.channels)
        if self.seconds + len(samples) / self.sample_rate > self._max_seconds:
            raise OverLimit(f"The session is over {self._max_seconds:g} s of audio (GESTURE_MAX_AUDIO_SECONDS); "
                            "end it and start another.", limit=self._max_seconds)
        if self._dtype.kind == "f" and len(samples):  # as decode_wav checks float files
            if not np.isfinite(samples).all() or float(np.abs(samples).max()) > MAX_FLOAT_PEAK:
                raise InvalidAudio("float32 samples must be finite and near full scale (±1); send pcm_s16le or "
                                   "normalised floats.")
        mono = downmix(samples, self._scale)  # the offline downmix and scaling, bit for bit
        self.input_frames += len(samples)
        if self._resampler is not None:
            mono = self._resampler.resample_chunk(mono, last=False)
        self._samples.extend(mono[:, None])
        return self._advance(final=False)

    def add_words(self, words: Sequence[RawWord]) -> None:
        """Words as an ASR emits them (seconds from the first sample); they count for frames not yet made.

        Checked as an upload's words are (app.speech.transcripts.validate_words), against the words of the
        earlier messages too: no overlap beyond OVERLAP_TOLERANCE, no more words than speech holds. Silence
        and noise labels and invisible ones are skipped, control characters dropped, and a word sent again with the
        same times (a client's retry) counts once.
        Each word costs O(log n) and an insertion, not a sort of all.
        """
        fresh, _ = spoken_words(words)
        unique = {(w.word, w.start, w.end): w for w in reversed(fresh)}  # a word twice in the message: its first
        fresh = [w for w in reversed(unique.values()) if not self._known(w)]
        if not fresh:
            return
        if len(self.words) + len(fresh) > self._max_words:
            raise OverLimit(f"The session is over {self._max_words} words (GESTURE_MAX_WORDS).", limit=self._max_words)
        checked = validate_words(fresh)  # times, order and overlaps within the message, each named by its `where`
        span = max(self._last_end, max(w.end for w in checked))
        check_word_rate(len(self.words) + len(checked), max(span, self.seconds))  # the audio so far, or up to the last word
        where = {(w.word, w.start, w.end): w.where for w in fresh}
        for word in checked:  # all checked before any is kept: a refused message leaves the words as they were
            self._check_neighbours(word, where[(word.word, word.start, word.end)])
        for word in checked:
            at = bisect.bisect(self._times, (word.start, word.end))
            self.words.insert(at, word)
            self._times.insert(at, (word.start, word.end))
        self._last_end = span
        self._owner = None  # frames' words and the plan of word windows change; both are made when a frame needs them
        if self._vectors is not None:  # its batches of windows that still hold the same words are reused
            self._stale, self._vectors = self._vectors, None

    def _check_neighbours(self, word: Word, where: str) -> None:
        """The rule of uploads between words in start order: the later starts by the earlier's end (less
        OVERLAP_TOLERANCE). The known words hold to it, so it holds for all once it holds for the two beside."""
        at = bisect.bisect(self._times, (word.start, word.end))
        pairs = ([(self.words[at - 1], word)] if at else []) + ([(word, self.words[at])] if at < len(self.words) else [])
        for first, second in pairs:
            if second.start < first.end - OVERLAP_TOLERANCE:
                other = first if second is word else second
                raise InvalidTranscript(
                    f'the word "{shortened(word.word)}" ({where}, {word.start:.3f}-{word.end:.3f} s) overlaps '
                    f'"{shortened(other.word)}", sent before ({other.start:.3f}-{other.end:.3f} s), by '
                    f"{first.end - second.start:.3f} s (more than {OVERLAP_TOLERANCE} s); make each word start at "
                    "or after the end of the one before.")

    def _known(self, word: RawWord) -> bool:
        times = (word.start, word.end)
        same = Word(word.word, word.start, word.end)
        return any(self.words[at] == same for at in range(bisect.bisect_left(self._times, times),
                                                           bisect.bisect_right(self._times, times)))

    def finish(self) -> np.ndarray:
        """The end of the audio: the remaining poses (zeros past the last sample, as offline)."""
        if self.finished:
            return np.empty((0, self.model.pose_dim))
        self.finished = True
        if self._resampler is not None:
            self._samples.extend(self._resampler.resample_chunk(np.zeros(0, dtype=np.float32), last=True)[:, None])
        return np.concatenate([self._advance(final=True), self._smoother.finish()])

    @property
    def total_frames(self) -> int | None:
        """The utterance's frame count, known once it has finished."""
        return frame_count(self.seconds, self.model.fps) if self.finished else None

    def _advance(self, final: bool) -> np.ndarray:
        samples = self._samples.view[:, 0]
        # Audio rows whose window is complete (all of them at the end, zeros past the last sample).
        rows = self.total_frames if final else len(samples) // HOP
        assert rows is not None
        if rows > len(self._audio):
            self._audio.extend(self._audio_rows(samples, len(self._audio), rows))
        # Poses whose window of input frames is complete.
        stop = rows if final else max(0, rows - (self.model.future - 1))
        if stop <= self.made:
            return np.empty((0, self.model.pose_dim))  # nothing new for the smoother either
        need = min(rows, stop + self.model.future - 1)
        self._grow_noise(need)
        lo = max(0, self.made - self.model.past)
        text = _FromRow(lo, self._text_rows(lo, need))
        encoded = self.model.encode_range(text, self._audio.view, self._noise.view, self.made, stop, rows)
        self.made = stop
        return self._smoother.push(self._loop.run(encoded))

    def _audio_rows(self, samples: np.ndarray, first: int, stop: int) -> np.ndarray:
        f = self._features
        if not f.use_audio:
            return np.zeros((stop - first, f.audio_dim), dtype=np.float32)
        return f.audio_norm(audio_frames_at(samples, f.audio_kind, first, stop - first))

    def _grow_noise(self, rows: int) -> None:
        if rows > len(self._noise):
            white = self._noise_rng.standard_normal((rows - len(self._noise), self.model.noise_dim), dtype=np.float32)
            last = self._noise.view[len(self._noise) - 1] if len(self._noise) else None
            self._noise.extend(correlated(white, self.model.noise_correlation, last))

    def _text_rows(self, first: int, stop: int) -> np.ndarray:
        """Normalised text rows [first, stop) from the words known now (offline: TextFrames)."""
        f = self._features
        if not (f.use_text and f.encoder is not None):
            return np.zeros((stop - first, f.text_dim), dtype=np.float32)
        silence = f.text_norm(f.encoder.silence_vector.astype(np.float32)[None])[0]
        rows = np.tile(silence, (stop - first, 1))
        if self.words:
            if self._owner is None:  # as offline places the words; frames past the last word's end have none
                self._owner = frame_words(self.words, frame_count(self._last_end, self.model.fps) + 1, self.model.fps)
            owner = np.full(stop - first, -1, dtype=np.int64)
            known = self._owner[first:stop]
            owner[: len(known)] = known
            spoken = owner >= 0
            if spoken.any():
                if self._vectors is None:
                    self._vectors = f.encoder.lazy_word_vectors(
                        [w.word for w in self.words], reuse=self._stale, reusable=True,
                        max_tokens=token_budget(max(self._last_end, self.seconds)))
                    self._stale = None
                rows[spoken] = f.text_norm(self._vectors.get(owner[spoken]))
        return rows


def _json(value: object) -> str:
    """A start message's value as the client wrote it (true, "16000"), not as Python prints it (True, '16000')."""
    try:
        return json.dumps(value)
    except (TypeError, ValueError):
        return repr(value)


def _whole(value: object) -> object:
    """A float that is a whole number as that int; anything else as it is (the checks say what is wrong)."""
    return int(value) if isinstance(value, float) and value.is_integer() else value


class Rows:
    """A float32 (n, width) array that grows by appending rows, in amortised constant time per row."""

    def __init__(self, width: int, capacity: int = 256) -> None:
        self._data = np.zeros((capacity, width), dtype=np.float32)
        self._n = 0

    def __len__(self) -> int:
        return self._n

    @property
    def view(self) -> np.ndarray:
        """The rows so far (a view: valid until the next extend)."""
        return self._data[: self._n]

    def extend(self, rows: np.ndarray) -> None:
        end = self._n + len(rows)
        if end > len(self._data):
            grown = np.zeros((max(end, 2 * len(self._data)), self._data.shape[1]), dtype=np.float32)
            grown[: self._n] = self._data[: self._n]
            self._data = grown
        self._data[self._n : end] = rows
        self._n = end


class _FromRow:
    """Rows ``first ..`` of a longer sequence, sliced with absolute indices (what encode_range reads)."""

    def __init__(self, first: int, rows: np.ndarray) -> None:
        self._first, self._rows = first, rows

    def __getitem__(self, key: slice) -> np.ndarray:
        return self._rows[key.start - self._first : key.stop - self._first]
