"""POST /v1/gestures through the real uvicorn server: every format, streaming order, seeds, models, rates."""

from __future__ import annotations

import json
import math

import httpx
import numpy as np
import pytest

from app.motion.bvh import read_bvh
from tests.api.conftest import speech_wav, words_json, words_tsv

JOINTS = 15


def post(http: httpx.Client, wav: bytes, transcript: str | bytes | None = None, *, as_file: bool = True,
         **params: object) -> httpx.Response:
    files: dict = {"audio": ("speech.wav", wav, "audio/wav")}
    data: dict = {}
    if transcript is not None and as_file:
        files["transcript"] = ("words.txt", transcript, "text/plain")
    elif transcript is not None:
        data["transcript"] = transcript
    return http.post("/v1/gestures", files=files, data=data, params=params)


def test_gestures_bvh_full_skeleton_exact_frame_time(http: httpx.Client, wav_2s: bytes) -> None:
    response = post(http, wav_2s, words_tsv(4, 2.0), seed=1)
    assert response.status_code == 200, response.text
    assert response.headers["content-type"].startswith("text/plain")
    motion = read_bvh(response.content)
    assert motion.n_frames == 40 == int(response.headers["X-Gesture-Frames"])
    assert "Frame Time: 0.050000" in response.text
    assert {"Spine", "Head", "LeftHand", "RightHand"} <= set(motion.skeleton.names)
    assert response.headers["X-Gesture-Seed"] == "1"
    assert response.headers["X-Gesture-Transcript"] == "genea-tsv"


@pytest.mark.parametrize("fps", [30, 60])
def test_gestures_bvh_resampled_frame_time(http: httpx.Client, wav_2s: bytes, fps: int) -> None:
    response = post(http, wav_2s, seed=3, fps=fps)
    assert response.status_code == 200, response.text
    motion = read_bvh(response.content)
    assert math.isclose(motion.frame_time, 1 / fps, rel_tol=1e-12)
    # A frame every 1/fps s to the end of the 2-s audio, as at 20 FPS: the frames after the last model frame
    # (at 1.95 s) hold its pose, so the motion does not stop before the speech.
    assert motion.n_frames == int(response.headers["X-Gesture-Frames"]) == 2 * fps
    resampled = (40 - 1) * fps // 20 + 1
    assert (motion.values[resampled - 1:] == motion.values[resampled - 1]).all()
    assert not (motion.values[resampled - 2] == motion.values[resampled - 1]).all()


def test_gestures_json_body_matches_design(http: httpx.Client, wav_2s: bytes) -> None:
    response = post(http, wav_2s, words_json(5, 2.0), format="json", seed=5, positions="true")
    assert response.status_code == 200, response.text
    assert response.headers["content-type"] == "application/json"
    body = response.json()
    assert body["model"] == {"name": "tiny", "version": body["model"]["version"]}
    assert body["fps"] == 20 and body["seed"] == 5 and body["rotation"] == "euler"
    assert math.isclose(body["duration"], 2.0, abs_tol=1e-3)
    assert len(body["joints"]) == JOINTS
    assert len(body["frames"]) == 40 and all(len(f) == 3 * JOINTS for f in body["frames"])
    assert np.asarray(body["positions"]).shape == (40, JOINTS, 3)
    assert body["transcript"]["words"] == 5


def test_gestures_quaternion_and_expmap_agree(http: httpx.Client, wav_2s: bytes) -> None:
    from app.motion.rotations import expmap_to_quaternion

    quat = post(http, wav_2s, format="json", seed=9, rotation="quaternion").json()
    expmap = post(http, wav_2s, format="json", seed=9, rotation="expmap").json()
    q = np.asarray(quat["frames"]).reshape(-1, JOINTS, 4)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-5)
    expected = expmap_to_quaternion(np.asarray(expmap["frames"]).reshape(-1, JOINTS, 3))
    np.testing.assert_allclose(q, expected, atol=1e-5)


def test_gestures_same_seed_same_motion_other_seed_differs(http: httpx.Client, wav_2s: bytes) -> None:
    a = post(http, wav_2s, format="json", seed=42).json()["frames"]
    b = post(http, wav_2s, format="json", seed=42).json()["frames"]
    c = post(http, wav_2s, format="json", seed=43).json()["frames"]
    assert a == b
    assert a != c


def test_gestures_without_seed_reports_the_one_picked(http: httpx.Client, wav_2s: bytes) -> None:
    first = post(http, wav_2s, format="json")
    seed = int(first.headers["X-Gesture-Seed"])
    assert first.json()["seed"] == seed
    again = post(http, wav_2s, format="json", seed=seed)
    assert again.json()["frames"] == first.json()["frames"]


def test_gestures_without_transcript_says_silence(http: httpx.Client, wav_2s: bytes) -> None:
    response = post(http, wav_2s, format="json", seed=1)
    assert response.headers["X-Gesture-Transcript"] == "none"
    assert response.json()["transcript"] == {"format": None, "words": 0, "skipped": []}


def test_gestures_transcript_as_text_field_equals_file(http: httpx.Client, wav_2s: bytes) -> None:
    words = words_json(4, 2.0)
    as_file = post(http, wav_2s, words, format="json", seed=2).json()
    as_text = post(http, wav_2s, words, as_file=False, format="json", seed=2).json()
    assert as_file["frames"] == as_text["frames"]
    assert as_text["transcript"]["words"] == 4


def _lines(response: httpx.Response) -> list[dict]:
    return [json.loads(line) for line in response.iter_lines() if line]


def test_gestures_jsonl_streams_header_frames_in_order_then_end(http: httpx.Client) -> None:
    wav = speech_wav(10.0)
    with http.stream("POST", "/v1/gestures", files={"audio": ("s.wav", wav, "audio/wav")},
                     params={"format": "jsonl", "seed": 4}) as response:
        assert response.status_code == 200
        assert response.headers["content-type"].startswith("application/x-ndjson")
        lines = response.iter_lines()
        header = json.loads(next(lines))
        assert header["type"] == "header" and header["seed"] == 4 and header["frame_count"] == 200
        first = json.loads(next(lines))  # read before the rest of the body has arrived
        assert first == {"type": "frame", "index": 0, "time": 0.0, "rotations": first["rotations"]}
        rest = [json.loads(line) for line in lines if line]
    frames, end = rest[:-1], rest[-1]
    assert [f["index"] for f in frames] == list(range(1, 200))
    assert end == {"type": "end", "frame_count": 200}
    # The stream carries exactly the JSON body's frames.
    body = post(http, wav, format="json", seed=4).json()
    assert [first["rotations"]] + [f["rotations"] for f in frames] == body["frames"]


def test_gestures_sse_names_events(http: httpx.Client, wav_2s: bytes) -> None:
    with http.stream("POST", "/v1/gestures", files={"audio": ("s.wav", wav_2s, "audio/wav")},
                     params={"format": "sse", "seed": 4, "fps": 60, "positions": "true"}) as response:
        assert response.headers["content-type"].startswith("text/event-stream")
        text = response.read().decode()
    events = [dict(line.split(": ", 1) for line in block.split("\n")) for block in text.strip().split("\n\n")]
    names = [e["event"] for e in events]
    data = [json.loads(e["data"]) for e in events]
    assert names[0] == "header" and names[-1] == "end" and set(names[1:-1]) == {"frame"}
    assert [int(e["id"]) for e in events[1:-1]] == [d["index"] for d in data[1:-1]]  # frames carry their id
    assert "id" not in events[0] and "id" not in events[-1]
    assert [d["index"] for d in data[1:-1]] == list(range(120))  # 2 s at 60 FPS: the last two hold the last pose
    assert data[-2]["rotations"] == data[-3]["rotations"] == data[-4]["rotations"] != data[-5]["rotations"]
    assert data[-1] == {"type": "end", "frame_count": 120}
    assert math.isclose(data[2]["time"], 1 / 60, abs_tol=1e-6)
    assert len(data[1]["positions"]) == JOINTS


def test_gestures_picks_model_by_name(http: httpx.Client, wav_2s: bytes) -> None:
    response = post(http, wav_2s, format="json", seed=1, model="tiny-b")
    assert response.status_code == 200
    assert response.json()["model"] == {"name": "tiny-b", "version": "2.0.0"}
    assert response.headers["X-Gesture-Model"] == "tiny-b/2.0.0"


def test_gestures_unknown_model_is_404_problem(http: httpx.Client, wav_2s: bytes) -> None:
    response = post(http, wav_2s, model="nope")
    assert response.status_code == 404
    assert response.headers["content-type"] == "application/problem+json"
    assert response.json()["code"] == "model-not-found" and "tiny" in response.json()["detail"]


def test_gestures_broken_model_is_not_served(http: httpx.Client, wav_2s: bytes) -> None:
    response = post(http, wav_2s, model="broken")
    assert response.status_code == 503
    assert response.json()["code"] == "model-not-ready"
    assert "sha256" in response.json()["detail"] or "match" in response.json()["detail"]
    assert "Retry-After" not in response.headers  # retrying does not fix a bundle
