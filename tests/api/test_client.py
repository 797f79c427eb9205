"""app.client: the copyable httpx client and its CLI, against the real server."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from app.client import GestureClient, GestureServiceError, main
from app.motion.bvh import read_bvh
from tests.api.conftest import SERVER_ENV, Server, words_tsv


def test_client_bvh_json_stream_models(server: Server, wav_2s: bytes) -> None:
    with GestureClient(server.url) as client:
        assert client.ready()
        assert read_bvh(client.gestures_bvh(wav_2s, seed=1).encode()).n_frames == 40
        body = client.gestures_json(wav_2s, words_tsv(3, 2.0), seed=1, rotation="quaternion")
        assert len(body["frames"][0]) == 60
        events = list(client.stream(wav_2s, seed=1))
        assert events[0]["type"] == "header" and events[-1] == {"type": "end", "frame_count": 40}
        assert client.models()["default"] == "tiny"
        with pytest.raises(GestureServiceError) as caught:
            client.gestures(b"nope")
        assert caught.value.status == 422 and caught.value.problem["code"] == "invalid-audio"


def test_client_cli_writes_bvh(server: Server, wav_2s: bytes, tmp_path: Path,
                               capsys: pytest.CaptureFixture[str]) -> None:
    wav, words, out = tmp_path / "speech.wav", tmp_path / "words.tsv", tmp_path / "out.bvh"
    wav.write_bytes(wav_2s)
    words.write_text(words_tsv(3, 2.0))
    assert main([str(wav), "--transcript", str(words), "-o", str(out), "--url", server.url, "--seed", "5"]) == 0
    assert read_bvh(out).n_frames == 40
    assert "seed 5" in capsys.readouterr().err
    kept = out.read_bytes()
    for failing in (["--model", "nope"], ["--seed", "99999999999"], ["--format", "jsonl", "--model", "nope"]):
        assert main([str(wav), "-o", str(out), "--url", server.url, *failing]) == 1
        assert out.read_bytes() == kept, failing  # a failed request leaves the file as it was
    assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".partial")] == []


def test_client_cli_takes_the_key_from_the_environment(model_store: Path, wav_2s: bytes, tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    wav = tmp_path / "speech.wav"
    wav.write_bytes(wav_2s)
    keyed = Server([sys.executable, "-m", "app", "--port", "{port}", "--model-store", str(model_store),
                    "--default-model", "tiny"], SERVER_ENV | {"GESTURE_API_KEYS": "k1secret",
                                                              "GESTURE_DATA_DIR": str(tmp_path / "data")})
    try:
        keyed.wait_ready()
        assert main([str(wav), "-o", str(tmp_path / "a.bvh"), "--url", keyed.url]) == 1
        assert "--api-key KEY or in $GESTURE_API_KEY" in capsys.readouterr().err
        monkeypatch.setenv("GESTURE_API_KEY", "k1secret")
        assert main([str(wav), "-o", str(tmp_path / "a.bvh"), "--url", keyed.url]) == 0
    finally:
        keyed.stop()


def test_clients_say_what_is_wrong_with_local_files(server: Server, wav_2s: bytes, tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    """A missing file, a folder, an output folder that does not exist: one error line each, no traceback,
    and no request sent (or file left) for them."""
    from app.live_client import main as live_main

    wav = tmp_path / "a.wav"
    wav.write_bytes(wav_2s)
    (tmp_path / "bad.json").write_text("hello")
    for run, argv, said in (
        (main, [str(tmp_path / "nope.wav")], "cannot read the audio file"),
        (main, [str(tmp_path)], "it is a folder"),
        (main, [str(wav), "--transcript", str(tmp_path / "nope.json")], "cannot read the transcript file"),
        (main, [str(wav), "-o", str(tmp_path / "no" / "such" / "a.bvh")], "cannot write"),
        (live_main, [str(tmp_path / "nope.wav")], "cannot read the audio file"),
        (live_main, [str(wav), "--transcript", str(tmp_path / "bad.json")], "text without times"),
        (live_main, [str(tmp_path / "bad.json")], "as audio"),
        (main, [str(wav), "-o", str(tmp_path)], "it is a folder; give a file name"),
        (live_main, [str(wav), "-o", str(tmp_path)], "it is a folder; give a file name"),
        (live_main, [str(wav), "-o", str(tmp_path / "no" / "a.jsonl")], "the folder"),
    ):
        assert run([*argv, "--url", server.url]) == 2, argv
        err = capsys.readouterr().err
        assert err.startswith("error: ") and said in err and "Traceback" not in err, err
    assert not (tmp_path / "no").exists()


def test_clients_refuse_a_url_without_its_scheme_and_say_so(wav_2s: bytes, tmp_path: Path,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    from app.batch_client import main as batch_main
    from app.live_client import main as live_main

    wav = tmp_path / "a.wav"
    wav.write_bytes(wav_2s)
    for run, argv in ((main, [str(wav)]), (live_main, [str(wav)]), (batch_main, [str(tmp_path), "--out", str(tmp_path / "o")])):
        assert run([*argv, "--url", "127.0.0.1:8000"]) == 2
        assert capsys.readouterr().err == "error: the URL '127.0.0.1:8000' needs its scheme: http://127.0.0.1:8000 or https://…\n"


def test_live_client_keeps_the_whole_session_and_a_file_a_failure_would_spoil(
        server: Server, wav_2s: bytes, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import json
    import subprocess

    from app.live_client import main as live_main
    from tests.api.conftest import REPO

    wav, out = tmp_path / "a.wav", tmp_path / "s.jsonl"
    wav.write_bytes(wav_2s)
    assert live_main([str(wav), "--fast", "--seed", "9", "-o", str(out), "--url", server.url]) == 0
    lines = [json.loads(line) for line in out.read_text().splitlines()]
    assert lines[0]["type"] == "header" and lines[0]["seed"] == 9 and lines[-1]["type"] == "end"
    assert [m["type"] for m in lines[1:-1]] == ["frame"] * 40
    assert capsys.readouterr().err.startswith("seed 9, model tiny; 40 frames")
    kept = out.read_bytes()
    assert live_main([str(wav), "--fast", "--model", "nope", "-o", str(out), "--url", server.url]) == 1
    assert out.read_bytes() == kept  # a failed session leaves the file as it was
    assert "error: 404" in capsys.readouterr().err
    assert live_main([str(wav), "--url", server.url + "/elsewhere"]) == 1
    assert "refused the WebSocket" in capsys.readouterr().err
    helped = subprocess.run([sys.executable, "-m", "app.live_client", "--help"], cwd=REPO, capture_output=True, text=True)
    assert helped.returncode == 0 and "--words-first" in helped.stdout
