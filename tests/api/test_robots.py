"""robot=nao|pepper through a real server: json, jsonl, sse, jobs and live input give the same angles inside
the robot's limits; contradicting options are 422s; the client writes NAOqi and ROS files."""

from __future__ import annotations

import json
import py_compile
from pathlib import Path

import httpx
import numpy as np
import pytest

from app.client import main as client_main
from app.live_client import stream_live
from app.motion.robots import ROBOTS
from tests.api.conftest import Server, speech_wav, words_json
from tests.api.test_errors import assert_problem
from tests.api.test_jobs import job_files, wait_for


def _files(seconds: float = 2.0) -> dict:
    return {"audio": ("s.wav", speech_wav(seconds, seed=4), "audio/wav"),
            "transcript": ("w.json", words_json(4, seconds), "application/json")}


def _inside(robot: str, frames: np.ndarray) -> None:
    limits = np.array([ROBOTS[robot].limits[j] for j in ROBOTS[robot].joints])
    assert (frames >= limits[:, 0] - 1e-6).all() and (frames <= limits[:, 1] + 1e-6).all()


@pytest.mark.parametrize("robot", ["nao", "pepper"])
def test_json_jsonl_and_sse_carry_the_same_robot_angles(http: httpx.Client, robot: str) -> None:
    params = {"robot": robot, "seed": 3, "fps": 30}
    body = http.post("/v1/gestures", params=params | {"format": "json"}, files=_files()).json()
    assert body["joints"] == list(ROBOTS[robot].joints) and body["rotation"] == "angle"
    assert body["robot"]["name"] == robot and body["robot"]["limits"]["HeadYaw"] == [-2.0857, 2.0857]
    frames = np.array(body["frames"])
    assert frames.shape == (body["frame_count"], len(ROBOTS[robot].joints))
    _inside(robot, frames)
    lines = [json.loads(line) for line in
             http.post("/v1/gestures", params=params | {"format": "jsonl"}, files=_files()).text.splitlines()]
    assert lines[0]["type"] == "header" and lines[0]["robot"] == body["robot"]
    assert np.array_equal(np.array([line["angles"] for line in lines[1:-1]]), frames)
    sse = http.post("/v1/gestures", params=params | {"format": "sse"}, files=_files()).text
    data = [json.loads(line[6:]) for line in sse.splitlines() if line.startswith("data: ")]
    assert np.array_equal(np.array([d["angles"] for d in data if d["type"] == "frame"]), frames)


@pytest.mark.parametrize("params, says", [
    ({"robot": "nao"}, "format=json, jsonl or sse"),  # bvh is the default format
    ({"robot": "nao", "format": "json", "positions": "true"}, "positions"),
    ({"robot": "pepper", "format": "json", "rotation": "expmap"}, "Leave out rotation"),
])
def test_options_that_contradict_robot_are_422(http: httpx.Client, params: dict, says: str) -> None:
    problem = assert_problem(http.post("/v1/gestures", params=params, files=_files()), 422, "invalid-options")
    assert says in problem["detail"]
    job = http.post("/v1/jobs", params=params, files=job_files(("a",)))
    assert assert_problem(job, 422, "invalid-options")["detail"] == problem["detail"]


def test_an_unknown_robot_is_422_naming_the_robots(http: httpx.Client) -> None:
    problem = assert_problem(http.post("/v1/gestures", params={"robot": "r2d2", "format": "json"}, files=_files()),
                             422, "invalid-request")
    assert "nao" in problem["detail"] and "pepper" in problem["detail"]


def test_jobs_give_the_robot_angles_of_the_synchronous_endpoint(http: httpx.Client) -> None:
    params = {"robot": "pepper", "format": "json", "seed": 8}
    job = wait_for(http, http.post("/v1/jobs", params=params, files=job_files(("a",))).json()["id"])
    assert job["status"] == "succeeded", job
    result = http.get(f"/v1/jobs/{job['id']}/items/a.json").json()
    files = {"audio": ("a.wav", job_files(("a",))[0][1][1], "audio/wav"),
             "transcript": ("a.tsv", job_files(("a",))[1][1][1], "text/tab-separated-values")}
    direct = http.post("/v1/gestures", params=params, files=files).json()
    assert result["frames"] == direct["frames"] and result["robot"]["name"] == "pepper"


def test_live_sessions_send_robot_angles_equal_to_the_endpoint(server: Server, tmp_path: Path) -> None:
    wav, words = tmp_path / "s.wav", tmp_path / "w.json"
    wav.write_bytes(speech_wav(2.0, seed=4))
    words.write_text(words_json(4, 2.0))
    live = stream_live(server.url, wav, words, realtime=False, words_first=True, seed=3, robot="nao")
    assert live.header["robot"]["name"] == "nao" and live.last["type"] == "end"
    assert live.last["frame_count"] == len(live.frames)
    body = httpx.post(server.url + "/v1/gestures", params={"robot": "nao", "format": "json", "seed": 3},
                      files={"audio": ("s.wav", wav.read_bytes()), "transcript": ("w.json", words.read_bytes())}).json()
    # The rotations agree to 1e-5 (test_live); the arm's inverse is ill-conditioned where the elbow is nearly
    # straight, so there the elbow yaws of equal poses may differ by a few 1e-4 rad (measured 1.3e-4).
    assert np.abs(np.array([f["angles"] for f in live.frames]) - np.array(body["frames"])).max() < 1e-3


def test_client_writes_a_naoqi_script_and_a_ros_trajectory(server: Server, tmp_path: Path) -> None:
    wav = tmp_path / "s.wav"
    wav.write_bytes(speech_wav(2.0, seed=4))
    script, ros, out = tmp_path / "play.py", tmp_path / "trajectory.json", tmp_path / "motion.json"
    assert client_main([str(wav), "--url", server.url, "--robot", "nao", "--seed", "2", "-o", str(out),
                        "--naoqi", str(script), "--ros", str(ros)]) == 0
    motion = json.loads(out.read_text())
    py_compile.compile(str(script), doraise=True)  # valid Python; NAOqi itself is not needed to check that
    namespace: dict = {}
    exec(compile(script.read_text().split("def motion_service")[0], "play.py", "exec"), namespace)
    assert namespace["NAMES"] == motion["joints"]
    assert np.allclose(np.array(namespace["ANGLES"]).T, motion["frames"])
    times = np.array(namespace["TIMES"][0])
    assert times[0] > 0 and (np.diff(times) > 0).all()  # angleInterpolation needs increasing times
    trajectory = json.loads(ros.read_text())
    assert trajectory["joint_names"] == motion["joints"] and len(trajectory["points"]) == len(motion["frames"])
    assert [p["positions"] for p in trajectory["points"]] == motion["frames"]
    stamps = [p["time_from_start"]["secs"] + p["time_from_start"]["nsecs"] / 1e9 for p in trajectory["points"]]
    assert np.allclose(np.diff(stamps), 1 / motion["fps"])
    speeds = np.abs(np.array([p["velocities"] for p in trajectory["points"]]))
    assert (speeds <= np.array([ROBOTS["nao"].speeds[j] for j in motion["joints"]]) + 1e-3).all()


def test_client_refuses_robot_files_without_a_robot(server: Server, tmp_path: Path) -> None:
    wav = tmp_path / "s.wav"
    wav.write_bytes(speech_wav(1.0))
    with pytest.raises(SystemExit) as stopped:
        client_main([str(wav), "--url", server.url, "--naoqi", str(tmp_path / "play.py")])
    assert stopped.value.code == 2
