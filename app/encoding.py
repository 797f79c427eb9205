"""Response encoders: the model's 20 FPS expmap frames → BVH text, JSON frames, JSONL lines, SSE events.

Rotations leave in the form the client asked for: Euler degrees in each joint's channel order of the
bundle's skeleton (what a BVH player expects), exponential maps (radians, as the model makes them), or
unit quaternions (w, x, y, z); with a robot, frames hold the robot's joint angles (``angles``) instead. The JSON body is built by the same per-frame code as the streams, so it
holds exactly the frames a stream would have sent.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from typing import Any

import numpy as np

from app.inference.generator import GestureModel
from app.motion.bvh import write_bvh
from app.motion.features import features_to_motion
from app.motion.kinematics import FeatureKinematics
from app.motion.resample import resample_count, slerp_quaternions
from app.motion.robots import ROBOTS, RobotRetargeter
from app.motion.rotations import continuous_expmap, expmap_to_euler, expmap_to_quaternion, quaternion_to_expmap
from app.speech.audio import frame_count

DECIMALS = 6  # 1e-6 rad / deg / cm: far below what a renderer shows, and halves the JSON size


def dumps(obj: Any) -> str:
    """Compact JSON (no spaces): the bodies are mostly numbers."""
    return json.dumps(obj, separators=(",", ":"), ensure_ascii=False, allow_nan=False)


_FRAME_KEYS = ("type", "index", "time")


def event_json(obj: dict[str, Any]) -> str:
    """``dumps(obj)`` of a stream object; frames, the bulk of a stream, take a path five times faster.

    The bytes are the same: json writes floats as ``float.__repr__`` and ints as ``int.__repr__``.
    """
    keys = tuple(obj)
    if (keys[:3] != _FRAME_KEYS or keys[3:] not in (("rotations",), ("rotations", "positions"), ("angles",))
            or obj["type"] != "frame"):
        return dumps(obj)
    values = keys[3]
    if not all(map(math.isfinite, obj[values])):  # json refuses NaN and Inf; so must this path
        return dumps(obj)
    text = (f'{{"type":"frame","index":{obj["index"]!r},"time":{obj["time"]!r},'
            f'"{values}":[{",".join(map(float.__repr__, obj[values]))}]')
    if "positions" in obj:
        if not all(math.isfinite(v) for p in obj["positions"] for v in p):
            return dumps(obj)
        joints = ("[" + ",".join(map(float.__repr__, p)) + "]" for p in obj["positions"])
        text += f',"positions":[{",".join(joints)}]'
    return text + "}"


def ndjson_line(obj: dict[str, Any]) -> bytes:
    """One NDJSON line."""
    return (event_json(obj) + "\n").encode()


def sse_event(obj: dict[str, Any]) -> bytes:
    """One server-sent event named after the object's ``type`` (header, frame, end, error); frames carry
    their index as the event ``id`` so a client knows where a stream it lost had got to."""
    event_id = f"id: {obj['index']}\n" if obj.get("type") == "frame" else ""
    return f"event: {obj['type']}\n{event_id}data: {event_json(obj)}\n\n".encode()


def output_count(model_frames: int, model_fps: int, fps: int, duration: float) -> int:
    """Output frames of an utterance at ``fps``: one every 1/fps s to the end of its audio (frame_count), as the
    model's own frames run. Resampling alone stops at the last model frame, up to 1/model_fps before the end
    (2 frames at 60 FPS); the frames after it hold its pose (never fewer than resampling gives)."""
    return max(resample_count(model_frames, model_fps, fps), frame_count(duration, fps))


def bvh_text(model: GestureModel, features: np.ndarray, fps: int, duration: float) -> str:
    """The bundle's full skeleton with the generated joints; frame time exactly 1/fps, frames to the audio's end.

    features: (frames, 45) expmap radians at the model's rate.
    """
    motion = features_to_motion(features, model.template, joints=model.joints, fps=model.fps, out_fps=fps)
    held = output_count(len(features), model.fps, fps, duration) - motion.n_frames
    if held > 0 and motion.n_frames:
        motion = replace(motion, values=np.concatenate([motion.values, np.repeat(motion.values[-1:], held, axis=0)]))
    return write_bvh(motion)


def output_fields(model: GestureModel, options: Any) -> dict[str, Any]:
    """What the frames hold, for the JSON body and the stream headers: joint names, rotation, the robot."""
    robot = getattr(options, "robot", None)
    if robot is None:
        return {"joints": list(model.joints), "rotation": options.rotation}
    return {"joints": list(ROBOTS[robot].joints), "rotation": "angle", "robot": ROBOTS[robot].describe()}


class FrameEncoder:
    """Turns model frames into output frame objects (``{"type": "frame", "index", "time", "rotations"}``).

    Feed model frames with :meth:`push` as they are generated, one or a block at a time, and call
    :meth:`finish` at the end; each call returns the output frames that are complete. The output rate
    follows app.motion.resample (same frame count rule, slerp, continuous expmaps; Euler angles unwrapped
    over time as in the BVH), so a stream can send frame j before frame j+1 exists. A block is converted
    in a few array operations, so pushing blocks costs little more per frame than the whole-body path.
    """

    def __init__(self, model: GestureModel, source_frames: int, options: Any, duration: float | None = None) -> None:
        self.model = model
        self.fps: int = int(options.fps)
        self.rotation: str = options.rotation
        self.positions: bool = bool(options.positions)
        self.source_frames = source_frames
        self.total = self._count(source_frames, duration)
        skeleton = model.template.skeleton
        self._kinematics = FeatureKinematics(model.template, model.joints) if self.positions else None
        robot = getattr(options, "robot", None)
        self._robot = RobotRetargeter(ROBOTS[robot], model.template, model.joints, self.fps) if robot else None
        self._by_order: dict[str, list[int]] = {}
        for k, name in enumerate(model.joints):
            self._by_order.setdefault(skeleton.joints[skeleton.index(name)].rotation_order, []).append(k)
        self._received = 0  # model frames received so far
        self._tail: np.ndarray | None = None  # the last of them, (joints, 3): a span may start there
        self._resampled = 0  # output frames resampled so far
        self._next = 0  # next output index to emit
        self._last_expmap: np.ndarray | None = None  # (joints, 3) previous output, for continuity
        self._last_euler: np.ndarray | None = None  # (joints, 3) previous output, for unwrapping

    def push(self, frames: np.ndarray) -> list[dict[str, Any]]:
        """Accept the next model frame (pose_dim,) or block (n, pose_dim), radians; return completed output frames."""
        block = np.asarray(frames, dtype=np.float64).reshape(-1, len(self.model.joints), 3)
        if not len(block):
            return []
        return self._emit(self._complete(block))

    def set_source_frames(self, source_frames: int, duration: float | None = None) -> None:
        """The model frames of the whole utterance and its audio's length, once known (a live session at its end)."""
        self.source_frames = source_frames
        self.total = self._count(source_frames, duration)

    def _count(self, source_frames: int, duration: float | None) -> int:
        if duration is None:  # not known yet (live) or not asked: the frames resampling gives
            return resample_count(source_frames, self.model.fps, self.fps)
        return output_count(source_frames, self.model.fps, self.fps, duration)

    def finish(self) -> list[dict[str, Any]]:
        """The output frames after the last model frame, up to the end of the audio: its pose, held."""
        held = self.total - self._next
        if held <= 0 or self._last_expmap is None:
            return []
        self._resampled += held
        return self._emit(np.repeat(self._last_expmap[None], held, axis=0))

    def encode_all(self, features: np.ndarray) -> list[dict[str, Any]]:
        """Every output frame of a whole (frames, pose_dim) rollout: exactly the frames a stream sends."""
        return self.push(features) + self.finish()

    def _complete(self, block: np.ndarray) -> np.ndarray:
        """Output expmaps (n, joints, 3) that the frames received so far determine, in order.

        Output j is slerp(model frame a, a + 1, w) with j · src = a · dst + w · dst (exact integers); it is
        complete once its later frame has arrived, i.e. for every j ≤ (received - 1) · dst / src.
        """
        base = self._received - (self._tail is not None)  # model index of source[0]
        source = block if self._tail is None else np.concatenate([self._tail[None], block])
        self._received += len(block)
        self._tail = block[-1]
        src, dst = self.model.fps, self.fps
        end = min(self.total, (self._received - 1) * dst // src + 1)
        j = np.arange(self._resampled, end)
        self._resampled = max(self._resampled, end)
        if not len(j):
            return np.empty((0,) + block.shape[1:])
        a, rest = np.divmod(j * src, dst)
        if src == dst:
            self._last_expmap = source[a[-1] - base]
            return source[a - base]
        w = rest / dst
        b = a + (rest > 0)
        q = slerp_quaternions(expmap_to_quaternion(source[a - base]), expmap_to_quaternion(source[b - base]),
                              w[:, None])
        out = quaternion_to_expmap(q)
        if self._last_expmap is not None:  # each frame the nearest 2π-equivalent to the one before
            out = continuous_expmap(np.concatenate([self._last_expmap[None], out]))[1:]
        else:
            out = continuous_expmap(out)
        self._last_expmap = out[-1]
        return out

    def _emit(self, block: np.ndarray) -> list[dict[str, Any]]:
        """(n, joints, 3) output expmaps → frame objects, rotations as asked, positions batched."""
        if not len(block):
            return []
        if self._robot is not None:  # the robot's joint angles, radians, in its joint order
            angles = np.round(self._robot.push(block), DECIMALS).tolist()
            first = self._next
            self._next += len(angles)
            return [{"type": "frame", "index": first + k, "time": round((first + k) / self.fps, 6), "angles": row}
                    for k, row in enumerate(angles)]
        positions = None
        if self._kinematics is not None:  # forward kinematics batched: one call per push, not per frame
            positions = np.round(self._kinematics.positions(block.reshape(len(block), -1)), DECIMALS)
        rotations = np.round(self._rotations(block), DECIMALS).reshape(len(block), -1).tolist()
        objs = []
        for k, row in enumerate(rotations):
            index = self._next + k
            obj: dict[str, Any] = {"type": "frame", "index": index, "time": round(index / self.fps, 6),
                                   "rotations": row}
            if positions is not None:
                obj["positions"] = positions[k].tolist()
            objs.append(obj)
        self._next += len(objs)
        return objs

    def _rotations(self, block: np.ndarray) -> np.ndarray:
        """(n, joints, 3) expmap → (n, joints, 3) expmap / Euler degrees in channel order, or (n, joints, 4)."""
        if self.rotation == "expmap":
            return block
        if self.rotation == "quaternion":
            return expmap_to_quaternion(block)
        euler = np.empty_like(block)
        for order, joints in self._by_order.items():  # one call per rotation order, not per joint
            euler[:, joints] = expmap_to_euler(block[:, joints], order)
        if self._last_euler is not None:  # unwrap against the previous frame, as features_to_euler does
            euler = np.unwrap(np.concatenate([self._last_euler[None], euler]), period=360.0, axis=0)[1:]
        else:
            euler = np.unwrap(euler, period=360.0, axis=0)
        self._last_euler = euler[-1]
        return euler
