"""Robot motion (the JSON body of ``robot=nao|pepper``) as files a robot stack plays as they are.

- :func:`naoqi_script`: a Python script that plays the motion with ``ALMotion.angleInterpolation``
  (NAOqi's ``qi`` for Python 3, or the Python 2 ``naoqi`` SDK);
- :func:`joint_trajectory`: a ROS ``trajectory_msgs/JointTrajectory`` as JSON (``rostopic pub -f``,
  ``rosbridge``, or ``ros2 topic pub`` after conversion).

Pure Python on purpose: the client that writes them needs only httpx.
"""

from __future__ import annotations

import json
from typing import Any

LEAD_IN_SECONDS = 1.0  # time to move from wherever the robot stands to the first frame

_SCRIPT = '''#!/usr/bin/env python
# -*- coding: utf-8 -*-
"""{frames} frames ({seconds:.2f} s at {fps} FPS) of gestures for {robot}, made by the gesture service.
Every angle is inside the robot's joint limits and speed limits.

    python <this file> [ROBOT_IP] [PORT]        (default 127.0.0.1 9559, e.g. a simulated robot)
"""
import sys

MADE_BY = {made_by}  # the bundle and the seed, as data (never as code)

NAMES = {names}
# Per joint: the angles (radians) and the times (seconds) at which to reach them; the first frame is
# reached after a {lead:g}-s lead-in from the current pose.
ANGLES = {angles}
TIMES = {times}


def motion_service(ip, port):
    try:
        import qi  # NAOqi 2.5+ (Python 3)
        session = qi.Session()
        session.connect("tcp://%s:%d" % (ip, port))
        return session.service("ALMotion")
    except ImportError:
        from naoqi import ALProxy  # the Python 2 SDK
        return ALProxy("ALMotion", ip, port)


if __name__ == "__main__":
    ip = sys.argv[1] if len(sys.argv) > 1 else "127.0.0.1"
    port = int(sys.argv[2]) if len(sys.argv) > 2 else 9559
    motion = motion_service(ip, port)
    motion.wakeUp()
    motion.angleInterpolation(NAMES, ANGLES, TIMES, True)
'''


def _frames(motion: dict[str, Any]) -> tuple[list[str], list[list[float]], float]:
    robot = motion.get("robot")
    if not robot:
        raise ValueError("the motion has no robot: ask the service for format=json with robot=nao or robot=pepper")
    return list(motion["joints"]), motion["frames"], float(motion["fps"])


def naoqi_script(motion: dict[str, Any]) -> str:
    """The script text; run it with the robot's address to play the motion. Whatever came from the service
    (names, versions) enters the script only as JSON literals, which are valid Python and cannot be code."""
    names, frames, fps = _frames(motion)
    if not frames:
        raise ValueError("the motion has no frames: there is nothing for angleInterpolation to play")
    angles = [[round(frame[j], 6) for frame in frames] for j in range(len(names))]
    times = [round(LEAD_IN_SECONDS + k / fps, 6) for k in range(len(frames))]
    return _SCRIPT.format(frames=len(frames), seconds=len(frames) / fps, fps=int(fps),
                          robot={"nao": "NAO", "pepper": "Pepper"}.get(motion["robot"]["name"], "a robot"),
                          made_by=json.dumps({"model": f"{motion['model']['name']}/{motion['model']['version']}",
                                              "seed": motion["seed"]}),
                          names=json.dumps(names), angles=json.dumps(angles),
                          times=json.dumps([times] * len(names)), lead=LEAD_IN_SECONDS)


def joint_trajectory(motion: dict[str, Any]) -> dict[str, Any]:
    """A trajectory_msgs/JointTrajectory message as a JSON-ready dict (velocities by central differences)."""
    names, frames, fps = _frames(motion)
    points = []
    for k, frame in enumerate(frames):
        before, after = frames[max(k - 1, 0)], frames[min(k + 1, len(frames) - 1)]
        span = (min(k + 1, len(frames) - 1) - max(k - 1, 0)) / fps
        velocities = [round((a - b) / span, 6) if span else 0.0 for a, b in zip(after, before)]
        secs, nsecs = divmod(round((LEAD_IN_SECONDS + k / fps) * 1e9), 10**9)
        points.append({"positions": frame, "velocities": velocities,
                       "time_from_start": {"secs": secs, "nsecs": nsecs}})
    return {"header": {"seq": 0, "stamp": {"secs": 0, "nsecs": 0}, "frame_id": ""},
            "joint_names": names, "points": points}
