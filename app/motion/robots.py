"""Robot joint angles (NAO, Pepper) from the model's motion, inside the robots' joint and speed limits.

The arms are solved from directions, not by copying Euler angles: the upper arm's and the forearm's 3D
directions in the chest's frame give shoulder pitch and roll, elbow yaw and roll by the analytic inverse
of the robot's arm chain (as NaoGestures does), so a pointing or spread-arms gesture points and spreads on
the robot whatever the two skeletons' rest poses are. The wrist turns the robot's palm towards the human
palm's direction about the forearm; the head follows the head's facing direction relative to the chest;
Pepper's hip and knee follow the upper and lower spine's lean.

Robot frame (Aldebaran): x forward, y to the robot's left, z up. The arm chain is
ShoulderPitch (y) → ShoulderRoll (z) → [Pepper: 9° pitch at the elbow] → ElbowYaw (x) → ElbowRoll (z) →
WristYaw (x), each link along x at zero, so

    upper arm = Ry(pitch) Rz(roll) x̂
    forearm   = Ry(pitch) Rz(roll) Ry(offset) Rx(elbow_yaw) Rz(elbow_roll) x̂

Frames are filtered in order: where a solution is degenerate (arm straight out sideways, elbow straight)
the angle it no longer determines stays where it was; angles are unwrapped against the previous frame (no
flips between equivalent solutions), clipped to the joint limits (NAO's head pitch by its head-yaw table),
and moved towards their target by at most the joint's speed limit per frame, so motion the motors cannot
follow is slowed rather than cut into steps.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.motion.bvh import Motion
from app.motion.kinematics import FeatureKinematics

SENT_PRECISION = 1e-6  # radians: the angles are sent rounded to 6 decimals (app.encoding.DECIMALS)
Arm = tuple[str, str, str, str]  # the human's Arm, ForeArm, Hand joints and the robot's side prefix


@dataclass(frozen=True)
class Robot:
    """A robot's joints in output order with their limits (Aldebaran's joint tables) and speed limits."""

    name: str
    limits: dict[str, tuple[float, float]]  # radians
    speeds: dict[str, float]  # rad/s
    elbow_offset: float = 0.0  # pitch between the upper arm and the elbow-yaw axis (Pepper: −9°)
    head_pitch_table: tuple[tuple[float, float, float], ...] = ()  # (head yaw, min pitch, max pitch), radians
    source: str = ""

    @property
    def joints(self) -> tuple[str, ...]:
        return tuple(self.limits)

    def head_pitch_range(self, yaw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The head pitch allowed at each head yaw: the anti-collision table, linearly interpolated."""
        lo, hi = self.limits["HeadPitch"]
        if not self.head_pitch_table:
            return np.full_like(yaw, lo), np.full_like(yaw, hi)
        table = np.array(self.head_pitch_table)
        return np.interp(yaw, table[:, 0], table[:, 1]), np.interp(yaw, table[:, 0], table[:, 2])

    def describe(self) -> dict[str, Any]:
        """What a client needs to check or replay the angles: joints, limits, speeds, the head table."""
        out: dict[str, Any] = {
            "name": self.name,
            "joints": list(self.joints),
            "limits": {j: list(v) for j, v in self.limits.items()},
            "speed_limits": dict(self.speeds),
            "units": "radians, radians per second",
            "source": self.source,
        }
        if self.head_pitch_table:
            out["head_pitch_by_yaw"] = [list(row) for row in self.head_pitch_table]
        return out


_ARM_JOINTS = ("ShoulderPitch", "ShoulderRoll", "ElbowYaw", "ElbowRoll", "WristYaw")

NAO = Robot(
    name="nao",
    limits={
        "HeadYaw": (-2.0857, 2.0857), "HeadPitch": (-0.6720, 0.5149),
        "LShoulderPitch": (-2.0857, 2.0857), "LShoulderRoll": (-0.3142, 1.3265),
        "LElbowYaw": (-2.0857, 2.0857), "LElbowRoll": (-1.5446, -0.0349), "LWristYaw": (-1.8238, 1.8238),
        "RShoulderPitch": (-2.0857, 2.0857), "RShoulderRoll": (-1.3265, 0.3142),
        "RElbowYaw": (-2.0857, 2.0857), "RElbowRoll": (0.0349, 1.5446), "RWristYaw": (-1.8238, 1.8238),
    },
    speeds={"HeadYaw": 8.26797, "HeadPitch": 7.19407,
            **{f"{s}{j}": v for s in "LR" for j, v in zip(_ARM_JOINTS, (8.26797, 7.19407, 8.26797, 7.19407,
                                                                           24.6229))}},
    head_pitch_table=(
        (-2.086017, -0.449073, 0.330041), (-1.526988, -0.330041, 0.200015), (-1.089958, -0.430049, 0.300022),
        (-0.903033, -0.479965, 0.330041), (-0.756077, -0.548033, 0.370010), (-0.486074, -0.671951, 0.422021),
        (0.0, -0.671951, 0.515047), (0.486074, -0.671951, 0.422021), (0.756077, -0.548033, 0.370010),
        (0.903033, -0.479965, 0.330041), (1.089958, -0.430049, 0.300022), (1.526988, -0.330041, 0.200015),
        (2.086017, -0.449073, 0.330041),
    ),
    source="Aldebaran NAO V4+ joint tables (head anti-collision table included); speeds from the NAO V5 URDF",
)

PEPPER = Robot(
    name="pepper",
    limits={
        "HeadYaw": (-2.0857, 2.0857), "HeadPitch": (-0.7068, 0.6371),
        "LShoulderPitch": (-2.0857, 2.0857), "LShoulderRoll": (0.0087, 1.5620),
        "LElbowYaw": (-2.0857, 2.0857), "LElbowRoll": (-1.5620, -0.0087), "LWristYaw": (-1.8239, 1.8239),
        "RShoulderPitch": (-2.0857, 2.0857), "RShoulderRoll": (-1.5620, -0.0087),
        "RElbowYaw": (-2.0857, 2.0857), "RElbowRoll": (0.0087, 1.5620), "RWristYaw": (-1.8239, 1.8239),
        "HipRoll": (-0.5149, 0.5149), "HipPitch": (-1.0385, 1.0385), "KneePitch": (-0.5149, 0.5149),
    },
    speeds={"HeadYaw": 7.33998, "HeadPitch": 9.22756,
            **{f"{s}{j}": v for s in "LR" for j, v in zip(_ARM_JOINTS, (7.33998, 9.22756, 7.33998, 9.22756,
                                                                           17.3835))},
            "HipRoll": 2.27032, "HipPitch": 2.93276, "KneePitch": 2.93276},
    elbow_offset=-0.157079,
    source="Aldebaran Pepper 1.8 joint table and URDF (limits, speeds, the elbow's 9° offset)",
)

ROBOTS: dict[str, Robot] = {"nao": NAO, "pepper": PEPPER}
_ARMS: tuple[Arm, ...] = (("LeftArm", "LeftForeArm", "LeftHand", "L"), ("RightArm", "RightForeArm", "RightHand", "R"))
NEEDED_JOINTS = ("Spine1", "Spine3", "Head", "LeftArm", "LeftForeArm", "LeftHand", "RightArm", "RightForeArm",
                 "RightHand")


def _rx(a: np.ndarray) -> np.ndarray:
    c, s, o, i = np.cos(a), np.sin(a), np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([i, o, o], -1), np.stack([o, c, -s], -1), np.stack([o, s, c], -1)], -2)


def _ry(a: np.ndarray) -> np.ndarray:
    c, s, o, i = np.cos(a), np.sin(a), np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, o, s], -1), np.stack([o, i, o], -1), np.stack([-s, o, c], -1)], -2)


def _rz(a: np.ndarray) -> np.ndarray:
    c, s, o, i = np.cos(a), np.sin(a), np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, -s, o], -1), np.stack([s, c, o], -1), np.stack([o, o, i], -1)], -2)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def upper_arm_frame(pitch: np.ndarray, roll: np.ndarray, offset: float = 0.0) -> np.ndarray:
    """(n, 3, 3) orientation of the elbow-yaw frame in the torso: Ry(pitch) Rz(roll) Ry(offset)."""
    return _ry(pitch) @ _rz(roll) @ _ry(np.full_like(pitch, offset))


def forearm_frame(pitch: np.ndarray, roll: np.ndarray, elbow_yaw: np.ndarray, elbow_roll: np.ndarray,
                  offset: float = 0.0) -> np.ndarray:
    """(n, 3, 3) orientation of the forearm (before wrist yaw) in the torso: the robot's forward model."""
    return upper_arm_frame(pitch, roll, offset) @ _rx(elbow_yaw) @ _rz(elbow_roll)


def arm_directions(pitch: np.ndarray, roll: np.ndarray, elbow_yaw: np.ndarray, elbow_roll: np.ndarray,
                   offset: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Forward kinematics of the arm chain: (n, 3) unit directions of the upper arm and the forearm."""
    upper = (_ry(pitch) @ _rz(roll))[..., :, 0]
    return upper, forearm_frame(pitch, roll, elbow_yaw, elbow_roll, offset)[..., :, 0]


def shoulder_angles(upper: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pitch, roll and how well the direction determines pitch (0 with the arm straight out sideways)."""
    upper = _unit(upper)
    roll = np.arcsin(np.clip(upper[:, 1], -1.0, 1.0))
    return np.arctan2(-upper[:, 2], upper[:, 0]), roll, _ramp(np.cos(roll), 0.05, 0.25)


def elbow_angles(pitch: np.ndarray, roll: np.ndarray, forearm: np.ndarray, left: bool,
                 offset: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Elbow yaw and roll that point the forearm along ``forearm`` from the shoulder at (pitch, roll), and how
    well it determines the yaw (0 with the elbow straight)."""
    local = np.einsum("nji,nj->ni", upper_arm_frame(pitch, roll, offset), _unit(forearm))  # in the elbow frame
    bend = np.arccos(np.clip(local[:, 0], -1.0, 1.0))
    sign = -1.0 if left else 1.0  # LElbowRoll bends negative, RElbowRoll positive
    return np.arctan2(sign * local[:, 2], sign * local[:, 1]), sign * bend, _ramp(np.sin(bend), 0.05, 0.25)


def arm_angles(upper: np.ndarray, forearm: np.ndarray, left: bool, offset: float = 0.0) -> dict[str, np.ndarray]:
    """The analytic inverse of :func:`arm_directions` for unit directions in the robot's torso frame."""
    pitch, roll, pitch_weight = shoulder_angles(upper)
    elbow_yaw, elbow_roll, yaw_weight = elbow_angles(pitch, roll, forearm, left, offset)
    return {"pitch": pitch, "roll": roll, "elbow_yaw": elbow_yaw, "elbow_roll": elbow_roll,
            "pitch_weight": pitch_weight, "yaw_weight": yaw_weight}


def _ramp(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    return np.clip((x - lo) / (hi - lo), 0.0, 1.0)


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def signed_angle(a: np.ndarray, b: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """The angle that turns ``a`` onto ``b`` about ``axis`` (right-handed), each (n, 3)."""
    return np.arctan2(np.einsum("ni,ni->n", axis, np.cross(a, b)), np.einsum("ni,ni->n", a, b))


class RobotRetargeter:
    """Model frames (expmaps of the 15 joints) → one robot's joint angles, frame by frame or in blocks.

    Stateful like a stream: each :meth:`push` continues from the last frame of the one before, so blocks
    of any size give the same angles as the whole motion at once.
    """

    def __init__(self, robot: Robot, template: Motion, joints: Sequence[str], fps: int) -> None:
        self.robot = robot
        self.dt = 1.0 / fps
        self.kinematics = FeatureKinematics(template, joints)
        names = template.skeleton.names
        self._index = {name: names.index(name) for name in NEEDED_JOINTS + ("Spine",)}
        root = next(i for i, j in enumerate(template.skeleton.joints) if j.parent < 0)
        self._index["root"] = root
        positions, rotations = self.kinematics.pose(np.zeros((1, 3 * len(joints))))  # the skeleton's rest pose
        p = {k: positions[i][0] for k, i in self._index.items() if i in positions}
        up = _unit(p["Head"] - p["Spine"])
        left = p["LeftArm"] - p["RightArm"]
        left = _unit(left - up * (left @ up))
        body = np.stack([np.cross(left, up), left, up], axis=1)  # columns: forward, left, up (world, at rest)
        # Each joint's frame → the robot's axes, fixed at rest; a joint's robot frame at time t is R_t · M.
        self._axes = {k: rotations[i][0].T @ body for k, i in self._index.items() if i in rotations}
        self._palm = {hand: rotations[self._index[hand]][0].T @ -up for hand in ("LeftHand", "RightHand")}
        self._last = np.zeros(len(robot.joints))  # angles sent for the previous frame
        self._raw = np.zeros(len(robot.joints))  # unwrapped targets of the previous frame
        self._started = np.zeros(len(robot.joints), dtype=bool)  # False until a joint's first frame
        self._columns = {name: k for k, name in enumerate(robot.joints)}
        limits = np.array([robot.limits[j] for j in robot.joints])
        self._lo, self._hi = limits[:, 0], limits[:, 1]
        # The most a joint moves in a frame, less the rounding of the angles sent (two ends of half a unit each),
        # so the speed between two rounded frames stays inside the limit too.
        self._step = np.array([robot.speeds[j] for j in robot.joints]) * self.dt - SENT_PRECISION

    def push(self, expmaps: np.ndarray) -> np.ndarray:
        """(n, joints, 3) or (n, joints·3) expmap frames → (n, robot joints) angles in radians."""
        x = np.asarray(expmaps, dtype=np.float64).reshape(len(expmaps), -1)
        if not len(x):
            return np.empty((0, len(self.robot.joints)))
        pose = self.human(x)
        first = self.targets(pose)  # every frame at once, each stage from its parents' unfiltered angles
        return np.stack([self._frame({k: v[t:t + 1] for k, v in pose.items()},
                                     {k: (float(a[t]), float(w[t])) for k, (a, w) in first.items()})
                         for t in range(len(x))])

    def targets(self, pose: dict[str, np.ndarray]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Per joint, (target, weight) for every frame, each stage solved from its parents' unfiltered angles:
        what the frames get wherever the filter leaves a parent as it was (most frames), in a few array ops."""
        col, offset = self._columns, self.robot.elbow_offset
        out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        ones = np.ones(len(pose["facing"]))
        facing = pose["facing"]
        out["HeadYaw"] = (np.arctan2(facing[:, 1], facing[:, 0]), ones)
        out["HeadPitch"] = (np.arctan2(-facing[:, 2], np.hypot(facing[:, 0], facing[:, 1])), ones)
        for side in "LR":
            pitch, roll, weight = shoulder_angles(pose[side + "upper"])
            yaw, bend, yaw_weight = elbow_angles(pitch, roll, pose[side + "forearm"], side == "L", offset)
            wrist, wrist_weight = wrist_angle(pitch, roll, yaw, bend, pose[side + "palm"], side == "L", offset)
            out |= {side + "ShoulderPitch": (pitch, weight), side + "ShoulderRoll": (roll, ones),
                    side + "ElbowYaw": (yaw, yaw_weight), side + "ElbowRoll": (bend, ones),
                    side + "WristYaw": (wrist, wrist_weight)}
        if "HipPitch" in col:  # Pepper: the lower spine bends the knee, the rest of the lean the hip
            up, lower = pose["torso_up"], pose["lower_up"]
            knee = -np.arctan2(lower[:, 0], lower[:, 2])
            out["KneePitch"] = (knee, ones)
            out["HipRoll"] = (np.arcsin(np.clip(up[:, 1], -1.0, 1.0)), ones)
            out["HipPitch"] = (-np.arctan2(up[:, 0], up[:, 2]) - knee, ones)  # total lean − the knee's share
        return out

    def human(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """Per frame, what the robot follows, in the robot torso's axes: each arm's upper-arm and forearm
        directions and palm normal, the head's facing direction, and (Pepper) the torso's and the lower
        spine's up directions relative to the hips."""
        positions, rotations = self.kinematics.pose(x)
        frame = {k: rotations[i] @ self._axes[k] for k, i in self._index.items() if k in self._axes}
        chest = frame["Spine3"]  # (n, 3, 3): columns are the robot torso's axes in the world

        def torso(v: np.ndarray) -> np.ndarray:
            return np.einsum("nji,nj->ni", chest, v)

        out: dict[str, np.ndarray] = {}
        for arm, forearm, hand, side in _ARMS:
            p = {name: positions[self._index[name]] for name in (arm, forearm, hand)}
            out[side + "upper"] = torso(p[forearm] - p[arm])
            out[side + "forearm"] = torso(p[hand] - p[forearm])
            out[side + "palm"] = torso(rotations[self._index[hand]] @ self._palm[hand])
        out["facing"] = torso(frame["Head"][..., :, 0])
        base = frame["root"]
        out["torso_up"] = np.einsum("nji,nj->ni", base, chest[..., :, 2])
        out["lower_up"] = np.einsum("nji,nj->ni", base, frame["Spine1"][..., :, 2])
        return out

    def _frame(self, h: dict[str, np.ndarray], first: dict[str, tuple[float, float]]) -> np.ndarray:
        """One frame, solved in chain order: each stage starts from the filtered angles of the one before, so
        a held, clipped or slowed shoulder still gets the elbow that points the forearm where the human's does.
        Where the filter left the parents at their targets, ``first`` (solved from those) already holds it."""
        col, offset = self._columns, self.robot.elbow_offset
        names = ["HeadYaw", "LShoulderPitch", "LShoulderRoll", "RShoulderPitch", "RShoulderRoll"]
        got = self._filter({j: first[j] for j in names + (["KneePitch", "HipRoll"] if "HipPitch" in col else [])})
        stage = {"HeadPitch": first["HeadPitch"]}
        if "HipPitch" in col:  # the hip takes the lean the (possibly clipped) knee does not
            stage["HipPitch"] = (first["HipPitch"][0] + first["KneePitch"][0] - got["KneePitch"], 1.0)
        def moved(side: str, joints: tuple[str, ...]) -> bool:
            return not all(_same(got[side + j], first[side + j][0]) for j in joints)

        shoulder_moved = {side: moved(side, ("ShoulderPitch", "ShoulderRoll")) for side in "LR"}
        for side in "LR":
            if shoulder_moved[side]:
                yaw, bend, weight = elbow_angles(np.array([got[side + "ShoulderPitch"]]),
                                                 np.array([got[side + "ShoulderRoll"]]), h[side + "forearm"],
                                                 left=side == "L", offset=offset)
                stage[side + "ElbowYaw"] = (float(yaw[0]), float(weight[0]))
                stage[side + "ElbowRoll"] = (float(bend[0]), 1.0)
            else:
                stage |= {side + j: first[side + j] for j in ("ElbowYaw", "ElbowRoll")}
        got |= self._filter(stage, head_yaw=got["HeadYaw"])
        stage = {}
        for side in "LR":
            if shoulder_moved[side] or moved(side, ("ElbowYaw", "ElbowRoll")):
                wrist, weight = wrist_angle(*(np.array([got[side + j]]) for j in ("ShoulderPitch", "ShoulderRoll",
                                                                                  "ElbowYaw", "ElbowRoll")),
                                            h[side + "palm"], side == "L", offset)
                stage[side + "WristYaw"] = (float(wrist[0]), float(weight[0]))
            else:
                stage[side + "WristYaw"] = first[side + "WristYaw"]
        got |= self._filter(stage)
        return np.array([got[j] for j in self.robot.joints])

    def _filter(self, stage: dict[str, tuple[float, float]], head_yaw: float | None = None) -> dict[str, float]:
        """Hold, unwrap, clip, then slew towards the targets at no more than the speed limits."""
        cols = np.array([self._columns[j] for j in stage])
        target = np.array([t for t, _ in stage.values()])
        weight = np.array([w for _, w in stage.values()])
        lo, hi = self._lo[cols].copy(), self._hi[cols].copy()
        if "HeadPitch" in stage and head_yaw is not None:  # NAO's pitch range depends on the head's yaw
            k = list(stage).index("HeadPitch")
            low, high = self.robot.head_pitch_range(np.array([head_yaw]))
            # inside by the rounding of pitch and of the yaw that sets the range, so the angles sent hold it too
            lo[k], hi[k] = low[0] + 2 * SENT_PRECISION, high[0] - 2 * SENT_PRECISION
        started = self._started[cols]
        # The nearest 2π-equivalent of the target, blended towards the last where the pose leaves it open
        # (on a joint's first frame such an angle starts at zero).
        raw = np.where(started, self._raw[cols] + weight * _wrap(target - self._raw[cols]), weight * target)
        raw = np.where(started, _nearest_inside(raw, lo, hi), raw)
        goal = np.clip(raw, lo, hi)
        last = self._last[cols]
        goal = np.where(started, np.clip(np.clip(goal, last - self._step[cols], last + self._step[cols]), lo, hi),
                        goal)
        self._raw[cols], self._last[cols], self._started[cols] = raw, goal, True
        return dict(zip(stage, goal.tolist()))


def _same(a: float, b: float) -> bool:
    """The same angle (to 1e-12, modulo a full turn): what a parent must be for its children's targets to hold."""
    return abs((a - b + np.pi) % (2 * np.pi) - np.pi) < 1e-12


def wrist_angle(pitch: np.ndarray, roll: np.ndarray, elbow_yaw: np.ndarray, elbow_roll: np.ndarray,
                palm: np.ndarray, left: bool, offset: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Wrist yaw that turns the robot's palm (facing inwards at 0) towards ``palm`` about the forearm, and how
    well ``palm`` determines it (0 when it points along the forearm)."""
    axes = forearm_frame(pitch, roll, elbow_yaw, elbow_roll, offset)
    along = axes[..., :, 0]
    across = np.linalg.norm(palm - along * np.einsum("ni,ni->n", palm, along)[:, None], axis=1)
    inward = axes[..., :, 1] * (-1.0 if left else 1.0)
    return signed_angle(inward, palm, along), _ramp(across, 0.05, 0.25)


def _nearest_inside(raw: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The 2π-equivalent of each angle nearest to its range [lo, hi] (the angle itself on a tie), so an
    unwrapped angle that went round past a limit comes back to where the joint can follow it."""
    def outside(a: np.ndarray) -> np.ndarray:
        return np.maximum(np.maximum(lo - a, a - hi), 0.0)

    best, gap = raw, outside(raw)
    for k in (-2, -1, 1, 2):
        other = raw + 2 * np.pi * k
        better = outside(other) < gap - 1e-9
        best, gap = np.where(better, other, best), np.where(better, outside(other), gap)
    return best
