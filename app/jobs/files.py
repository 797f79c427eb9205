"""Where a job's inputs and results live under the data directory (shared by replicas as a volume).

    {data_dir}/jobs/{job_id}/input/{name}.wav, {name}.transcript
    {data_dir}/jobs/{job_id}/results/{name}.{bvh|json|jsonl|sse}

Every file is written to a temporary name in the same folder and renamed, so a reader (or a replica
that takes over a dead worker's item) never sees half a file, and a result becomes visible exactly once.
"""

from __future__ import annotations

import os
import shutil
import uuid
from pathlib import Path

RESULT_SUFFIX = {"bvh": ".bvh", "json": ".json", "jsonl": ".jsonl", "sse": ".sse"}


class JobFiles:
    def __init__(self, data_dir: Path) -> None:
        self.root = Path(data_dir) / "jobs"

    def folder(self, job_id: str) -> Path:
        return self.root / job_id

    def audio(self, job_id: str, name: str) -> Path:
        return self.folder(job_id) / "input" / f"{name}.wav"

    def transcript(self, job_id: str, name: str) -> Path:
        return self.folder(job_id) / "input" / f"{name}.transcript"

    def result(self, job_id: str, result: str) -> Path:
        return self.folder(job_id) / "results" / result

    @staticmethod
    def write_atomic(path: Path, data: bytes) -> None:
        """Write to a unique temporary name, fsync, rename: the file appears whole or not at all."""
        path.parent.mkdir(parents=True, exist_ok=True)
        temporary = path.with_name(f".{path.name}.{uuid.uuid4().hex}.partial")
        try:
            with open(temporary, "wb") as handle:
                handle.write(data)
                handle.flush()
                os.fsync(handle.fileno())
            os.replace(temporary, path)
        finally:
            temporary.unlink(missing_ok=True)

    def remove(self, job_id: str) -> None:
        shutil.rmtree(self.folder(job_id), ignore_errors=True)

    def orphans(self, known: set[str]) -> list[str]:
        """Job folders with no job record (a delete or expiry that stopped half-way)."""
        if not self.root.is_dir():
            return []
        return [p.name for p in self.root.iterdir() if p.is_dir() and p.name not in known]
