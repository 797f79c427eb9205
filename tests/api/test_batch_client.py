"""`python -m app.client batch`: a GENEA-layout folder through a real server, resumed without resubmitting."""

from __future__ import annotations

import json
import io
import subprocess
import sys
from pathlib import Path

import httpx
import pytest

from app.batch_client import BatchError, collect, run_batch
from tests.api.conftest import REPO, Server, speech_wav, words_tsv


def results(out: Path) -> list[str]:
    """The result files, without the folder's record of which job wrote them (a hidden file)."""
    return sorted(p.name for p in out.iterdir() if not p.name.startswith("."))


@pytest.fixture
def genea_folder(tmp_path: Path) -> Path:
    """GENEA 2022 layout: wav/ and tsv/ with the same stems; one recording has no transcript."""
    for n in range(3):
        (tmp_path / "corpus" / "wav").mkdir(parents=True, exist_ok=True)
        (tmp_path / "corpus" / "wav" / f"rec_{n}.wav").write_bytes(speech_wav(1.0, seed=n))
    (tmp_path / "corpus" / "tsv").mkdir()
    for n in range(2):
        (tmp_path / "corpus" / "tsv" / f"rec_{n}.tsv").write_text(words_tsv(3, 1.0))
    return tmp_path / "corpus"


def test_collect_pairs_by_stem_across_folders(genea_folder: Path) -> None:
    pairs = collect(genea_folder)
    assert [(s, w.parent.name, t.parent.name if t else None) for s, w, t in pairs] == [
        ("rec_0", "wav", "tsv"), ("rec_1", "wav", "tsv"), ("rec_2", "wav", None)]
    (genea_folder / "rec_0.wav").write_bytes(b"")
    with pytest.raises(BatchError, match="two WAVs named 'rec_0'.*keep one of them in the folder or rename the other"):
        collect(genea_folder)
    (genea_folder / "rec_0.wav").unlink()
    (genea_folder / "tsv" / "rec_9_words.tsv").write_text(words_tsv(3, 1.0))
    with pytest.raises(BatchError, match=r"1 transcript\(s\) with no WAV of the same name: .*rec_9_words.tsv; a "
                                         r"transcript pairs with the WAV of its name \(rec_9_words.wav\)"):
        collect(genea_folder)


def test_batch_downloads_every_result_and_resumes(server: Server, http: httpx.Client, genea_folder: Path,
                                                 tmp_path: Path) -> None:
    out = tmp_path / "motion"
    log = io.StringIO()
    assert run_batch(server.url, genea_folder, out, {"format": "bvh", "seed": 4}, poll=0.05, stream=log) == 0
    assert results(out) == ["rec_0.bvh", "rec_1.bvh", "rec_2.bvh"]
    sync = http.post("/v1/gestures", params={"seed": 4}, files={
        "audio": ("x.wav", speech_wav(1.0, seed=0), "audio/wav"), "transcript": ("x.tsv", words_tsv(3, 1.0))})
    assert (out / "rec_0.bvh").read_bytes() == sync.content
    assert "3/3 done" in log.getvalue() and "resumed" not in log.getvalue()
    jobs_before = http.get("/v1/jobs").json()["total"]

    (out / "rec_1.bvh").unlink()  # as if the first run had stopped before this download
    again = io.StringIO()
    assert run_batch(server.url, genea_folder, out, {"format": "bvh", "seed": 4}, poll=0.05, stream=again) == 0
    assert "resumed" in again.getvalue()
    assert http.get("/v1/jobs").json()["total"] == jobs_before  # nothing resubmitted
    assert (out / "rec_1.bvh").is_file()


def test_batch_replaces_what_another_run_or_an_edit_left_and_keeps_what_this_job_wrote(
        server: Server, genea_folder: Path, tmp_path: Path) -> None:
    out = tmp_path / "motion"
    assert run_batch(server.url, genea_folder, out, {"format": "bvh", "seed": 3}, poll=0.05, stream=io.StringIO()) == 0
    seed_3 = (out / "rec_0.bvh").read_bytes()
    assert run_batch(server.url, genea_folder, out, {"format": "bvh", "seed": 4, "fps": 60}, poll=0.05,
                     stream=io.StringIO()) == 0
    assert (out / "rec_0.bvh").read_bytes() != seed_3 and b"Frame Time: 0.01666" in (out / "rec_0.bvh").read_bytes()
    (out / "rec_1.bvh").write_text("junk")  # edited since: not the job's file any more
    kept = (out / "rec_2.bvh").stat().st_mtime_ns
    assert run_batch(server.url, genea_folder, out, {"format": "bvh", "seed": 4, "fps": 60}, poll=0.05,
                     stream=io.StringIO()) == 0
    assert (out / "rec_1.bvh").read_text().startswith("HIERARCHY") and (out / "rec_2.bvh").stat().st_mtime_ns == kept
    json_too = io.StringIO()  # another format beside the BVHs: written, not skipped for the stems already there
    assert run_batch(server.url, genea_folder, out, {"format": "json", "seed": 4}, poll=0.05, stream=json_too) == 0
    assert sorted(p.suffix for p in out.glob("rec_0.*")) == [".bvh", ".json"]
    beside = genea_folder / "wav"  # the results written into the input folder, beside the WAVs of their names
    assert run_batch(server.url, genea_folder, beside, {"format": "bvh", "seed": 4}, poll=0.05, stream=io.StringIO()) == 0
    assert (beside / "rec_0.bvh").is_file() and (beside / "rec_0.wav").is_file()
    with pytest.raises(BatchError, match="is a file; give a folder"):
        run_batch(server.url, genea_folder, out / "rec_0.bvh", {"format": "bvh"}, stream=io.StringIO())


def test_batch_command_line(server: Server, genea_folder: Path, tmp_path: Path) -> None:
    done = subprocess.run([sys.executable, "-m", "app.client", "batch", str(genea_folder), "--out",
                           str(tmp_path / "o"), "--url", server.url, "--format", "json"],
                          cwd=REPO, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert len(list((tmp_path / "o").glob("*.json"))) == 3
    missing = subprocess.run([sys.executable, "-m", "app.client", "batch", str(tmp_path / "nothing"), "--out",
                              str(tmp_path / "o2"), "--url", server.url], cwd=REPO, capture_output=True, text=True)
    assert missing.returncode == 1 and "no .wav files" in missing.stderr
    for option, out in ((["--robot", "nao"], "r"), (["--positions"], "p")):
        done = subprocess.run([sys.executable, "-m", "app.client", "batch", str(genea_folder), "--out",
                               str(tmp_path / out), "--url", server.url, "--format", "json", *option],
                              cwd=REPO, capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stderr
    assert json.loads(next((tmp_path / "r").glob("*.json")).read_text())["robot"]["name"] == "nao"
    assert "positions" in json.loads(next((tmp_path / "p").glob("*.json")).read_text())
    bvh = subprocess.run([sys.executable, "-m", "app.client", "batch", str(genea_folder), "--out", str(tmp_path / "b"),
                          "--robot", "nao"], cwd=REPO, capture_output=True, text=True)
    assert bvh.returncode == 2 and "a BVH cannot hold" in bvh.stderr


def test_batch_keeps_names_in_any_script_and_with_brackets(server: Server, tmp_path: Path) -> None:
    folder, out = tmp_path / "in", tmp_path / "out"
    folder.mkdir()
    for n, stem in enumerate(("école", "a[1]", "会議 (2)")):
        (folder / f"{stem}.wav").write_bytes(speech_wav(1.0, seed=n))
    log = io.StringIO()
    assert run_batch(server.url, folder, out, {"format": "bvh", "seed": 1}, poll=0.05, stream=log) == 0, log.getvalue()
    assert results(out) == sorted(["a[1].bvh", "école.bvh", "会議 (2).bvh"])
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    assert run_batch(server.url, folder, out, {"format": "bvh", "seed": 1}, poll=0.05, stream=io.StringIO()) == 0
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == before  # nothing downloaded again


def test_a_busy_service_is_asked_again_after_its_retry_after_with_the_same_key() -> None:
    from app.batch_client import SUBMIT_TRIES, _submit

    sent: list[httpx.Request] = []

    def service(request: httpx.Request) -> httpx.Response:
        sent.append(request)
        if len(sent) < 3:
            return httpx.Response(503, headers={"Retry-After": "0"}, json={"detail": "4 job submissions are being uploaded"})
        return httpx.Response(202, json={"id": "j"})

    log = io.StringIO()
    with httpx.Client(base_url="http://gestures", transport=httpx.MockTransport(service)) as http:
        response = _submit(http, {"seed": 1}, [("audio", ("a.wav", b"RIFF", "audio/wav"))], "k", log)
    assert response.status_code == 202 and len(sent) == 3
    assert {r.headers["idempotency-key"] for r in sent} == {'"k"'}  # a retry that did land finds its job
    assert log.getvalue().count("busy: 4 job submissions are being uploaded (try ") == 2

    def always_busy(request: httpx.Request) -> httpx.Response:
        sent.append(request)
        return httpx.Response(503, headers={"Retry-After": "0"}, json={"detail": "busy"})

    sent.clear()
    with httpx.Client(base_url="http://gestures", transport=httpx.MockTransport(always_busy)) as http:
        assert _submit(http, {}, [], "k", io.StringIO()).status_code == 503
    assert len(sent) == SUBMIT_TRIES  # then it gives up, and run_batch prints the 503's detail
