"""A folder written beside its destination and put in its place only when whole: a command that fails or is
interrupted leaves the destination as it was (a bundle the service loads, a features folder training reads)."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def replaced_when_done(out: Path) -> Iterator[Path]:
    """Yield a new empty folder beside ``out``; when the block ends without an error, it replaces ``out``."""
    out.parent.mkdir(parents=True, exist_ok=True)
    # Beside the destination, so the final rename is atomic and relative paths ("../text-encoders") resolve alike.
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    # mkdtemp makes the folder private (0700); what it holds is read by other users too (the service's own).
    umask = os.umask(0)
    os.umask(umask)
    staging.chmod(0o777 & ~umask)
    try:
        yield staging
        if out.exists():
            shutil.rmtree(out)
        staging.rename(out)
    finally:
        if staging.exists():
            shutil.rmtree(staging, ignore_errors=True)
