"""The smaller read-only endpoints through a real server: a bundle's skeleton, a transcript's words, the
viewer's page, assets and example."""

from __future__ import annotations

import json
import httpx

from app.motion.bvh import read_bvh
from tests.api.conftest import REPO, speech_wav, words_tsv
from tests.api.test_errors import assert_problem


def test_a_bundles_skeleton_is_a_one_frame_bvh_with_its_joints(http: httpx.Client) -> None:
    response = http.get("/v1/models/tiny/skeleton.bvh")
    assert response.status_code == 200 and response.headers["content-type"].startswith("text/plain")
    skeleton = read_bvh(response.text)
    assert skeleton.n_frames == 1 and {"Spine3", "LeftHand", "Head"} <= set(skeleton.skeleton.names)
    assert skeleton.frame_time == 0.05  # the model's 20 FPS, not the template's own spacing
    motion = read_bvh(http.post("/v1/gestures", params={"seed": 1}, files={"audio": ("a.wav", speech_wav(1.0))}).content)
    assert motion.skeleton.names == skeleton.skeleton.names
    driven = {motion.skeleton.channel_index(motion.skeleton.index(j), c)
              for j in ("Spine", "Spine1", "Spine2", "Spine3", "Neck", "Neck1", "Head", "RightShoulder", "RightArm",
                        "RightForeArm", "RightHand", "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand")
              for c in motion.skeleton.joints[motion.skeleton.index(j)].channels if c.endswith("rotation")}
    rest = [c for c in range(motion.values.shape[1]) if c not in driven]
    assert (motion.values[:, rest] == skeleton.values[0, rest]).all()  # the channels the model leaves as the frame
    assert_problem(http.get("/v1/models/nope/skeleton.bvh"), 404, "model-not-found")


def test_transcripts_are_read_as_the_gestures_endpoint_reads_them(http: httpx.Client) -> None:
    body = http.post("/v1/transcripts", content=words_tsv(3, 2.0)).json()
    assert body["format"] == "genea-tsv" and len(body["words"]) == 3
    assert all(set(w) == {"word", "start", "end"} for w in body["words"])
    textgrid = http.post("/v1/transcripts", content=(REPO / "examples" / "words.TextGrid").read_bytes()).json()
    assert textgrid["format"] == "textgrid" and textgrid["words"][0]["word"] == "hello"
    late = http.post("/v1/transcripts", params={"duration": 1.0}, content=words_tsv(3, 2.0))
    assert "1.00" in assert_problem(late, 422, "invalid-transcript")["detail"]
    assert_problem(http.post("/v1/transcripts", content=b"\x00\x01 not a transcript"), 422, "invalid-transcript")
    for nothing in (b"", b"\xef\xbb\xbf\r\n", "\ufeff \n".encode("utf-16")):  # empty, or only a byte-order mark
        assert "empty" in assert_problem(http.post("/v1/transcripts", content=nothing), 422, "invalid-transcript")["detail"]
    # `curl -d @words.tsv` sends the file form-encoded, its line breaks gone: refused, with the option that keeps them.
    form = {"content-type": "application/x-www-form-urlencoded"}  # what curl sends for -d and --data-binary alike
    flattened = http.post("/v1/transcripts", content=words_tsv(3, 2.0).replace("\n", ""), headers=form)
    assert "--data-binary" in assert_problem(flattened, 422, "invalid-transcript")["detail"]
    kept = http.post("/v1/transcripts", content=words_tsv(3, 2.0), headers=form)  # curl --data-binary @words.tsv
    assert kept.status_code == 200 and len(kept.json()["words"]) == 3
    ctm = "".join(f"utt1 A {0.3 + 0.5 * i:.2f} 0.40 w{i}\n" for i in range(4))  # spaces, not tabs, between fields
    spaced = "".join(f"{0.3 + 0.5 * i:.2f} {0.7 + 0.5 * i:.2f} w{i}\n" for i in range(4))
    for lines in (ctm, spaced):
        flattened = http.post("/v1/transcripts", content=lines.replace("\n", ""), headers=form)
        assert "--data-binary" in assert_problem(flattened, 422, "invalid-transcript")["detail"]
        assert len(http.post("/v1/transcripts", content=lines, headers=form).json()["words"]) == 4
    one_line_json = json.dumps([{"word": f"w{i}", "start": 0.5 * i, "end": 0.5 * i + 0.4} for i in range(4)])
    assert len(http.post("/v1/transcripts", content=one_line_json, headers=form).json()["words"]) == 4


def test_the_viewer_its_assets_and_the_example_are_served(http: httpx.Client) -> None:
    page = http.get("/")
    assert page.status_code == 200 and "viewer.js" in page.text and "importmap" in page.text
    for asset in ("/static/viewer/viewer.js", "/static/vendor/three/three.module.js",
                  "/static/vendor/three/addons/loaders/BVHLoader.js", "/static/vendor/swagger-ui/swagger-ui-bundle.js",
                  "/static/vendor/redoc/redoc.standalone.js"):
        assert http.get(asset).status_code == 200, asset
    for page_path in ("/docs", "/redoc"):
        html = http.get(page_path).text
        assert "/static/vendor/" in html and "cdn.jsdelivr" not in html and "fonts.googleapis" not in html
    wav = http.get("/examples/speech.wav")
    assert wav.status_code == 200 and wav.content[:4] == b"RIFF"
    assert_problem(http.get("/examples/..%2fpyproject.toml"), 404, "not-found")
    assert_problem(http.get("/examples/secret.txt"), 404, "not-found")


def test_range_requests_follow_rfc_9110(http: httpx.Client) -> None:
    whole = http.get("/static/viewer/viewer.js").content
    part = http.get("/static/viewer/viewer.js", headers={"Range": "bytes=0-9"})
    assert part.status_code == 206 and part.content == whole[:10]
    for malformed in ("bytes=5-1", "items=0-1", "bytes=", "garbage"):  # ignored: the whole file
        response = http.get("/static/viewer/viewer.js", headers={"Range": malformed})
        assert (response.status_code, response.content) == (200, whole), malformed
    past = http.get("/examples/speech.wav", headers={"Range": "bytes=999999999-"})
    problem = assert_problem(past, 416, "range-not-satisfiable")
    size = len(http.get("/examples/speech.wav").content)
    assert past.headers["content-range"] == f"bytes */{size}" and "Content-Range" in problem["detail"]
