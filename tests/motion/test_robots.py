"""Robot retargeting: known poses, the arm's forward model against the human's directions, limits, speeds,
continuity, and blocks equal to the whole."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from app.encoding import DECIMALS
from app.motion.bvh import Motion
from app.motion.features import motion_features
from app.motion.joints import UPPER_BODY_JOINTS as J
from app.motion.robots import (
    NAO,
    PEPPER,
    ROBOTS,
    Robot,
    RobotRetargeter,
    arm_angles,
    arm_directions,
)
from tests.motion.conftest import upper_body_skeleton

FPS = 20


def _template() -> Motion:
    skeleton = upper_body_skeleton()
    return Motion(skeleton=skeleton, frame_time=1 / FPS, values=np.zeros((1, skeleton.channel_count)))


def pose(**rotations: tuple[str, float]) -> np.ndarray:
    """One frame of the 15 joints' expmaps: joint=(axes, degrees) rotations of the T-pose rest."""
    x = np.zeros((len(J), 3))
    for name, (axes, degrees) in rotations.items():
        x[J.index(name)] = Rotation.from_euler(axes, degrees, degrees=True).as_rotvec()
    return x.reshape(1, -1)


def settle(robot: Robot, frame: np.ndarray, frames: int = 60) -> dict[str, float]:
    """The angles a held pose settles to (speed limits may take a few frames to get there)."""
    angles = RobotRetargeter(robot, _template(), J, FPS).push(np.repeat(frame, frames, axis=0))[-1]
    return dict(zip(robot.joints, angles))


ARMS_DOWN = pose(LeftArm=("z", -90), RightArm=("z", 90))
POINT_FORWARD = pose(LeftArm=("y", -90), RightArm=("y", 90))
SPREAD = pose()  # the rest pose is a T-pose: arms straight out sideways


def _aim(parent: tuple[str, float], rest: tuple[float, float, float], direction: tuple[float, float, float]) -> np.ndarray:
    """The local rotation that turns a bone along ``rest`` to ``direction`` (world) under its parent's."""
    inside = Rotation.from_euler(*parent, degrees=True).inv().apply(direction)
    return Rotation.align_vectors([inside], [rest])[0].as_rotvec()


HAND_TO_CHEST = pose(LeftArm=("z", -80), RightArm=("z", 80))  # upper arms nearly down, forearms across the chest
HAND_TO_CHEST[0, 3 * J.index("LeftForeArm"):][:3] = _aim(("z", -80), (1, 0, 0), (-0.9, 0.1, 0.4))
HAND_TO_CHEST[0, 3 * J.index("RightForeArm"):][:3] = _aim(("z", 80), (-1, 0, 0), (0.9, 0.1, 0.4))


@pytest.mark.parametrize("robot", [NAO, PEPPER], ids=lambda r: r.name)
def test_known_poses_give_the_expected_angles(robot: Robot) -> None:
    down = settle(robot, ARMS_DOWN)
    for side, sign in (("L", 1), ("R", -1)):
        assert down[f"{side}ShoulderPitch"] == pytest.approx(np.pi / 2, abs=0.05)  # pitch down
        assert down[f"{side}ShoulderRoll"] == pytest.approx(0.0, abs=0.05)
        straight = max(-robot.limits["LElbowRoll"][1], abs(robot.elbow_offset))  # Pepper's elbow has a 9° kink
        assert abs(down[f"{side}ElbowRoll"]) == pytest.approx(straight, abs=0.01)
    forward = settle(robot, POINT_FORWARD)
    for side in "LR":
        assert forward[f"{side}ShoulderPitch"] == pytest.approx(0.0, abs=0.05)
        assert forward[f"{side}ShoulderRoll"] == pytest.approx(0.0, abs=0.05)
    spread = settle(robot, SPREAD)
    assert spread["LShoulderRoll"] == pytest.approx(robot.limits["LShoulderRoll"][1])  # as far out as it goes
    assert spread["RShoulderRoll"] == pytest.approx(robot.limits["RShoulderRoll"][0])
    chest = settle(robot, HAND_TO_CHEST)
    for side, inward in (("L", -1), ("R", 1)):
        assert abs(chest[f"{side}ElbowRoll"]) > 1.2  # elbow well bent
        _, forearm = arm_directions(*(np.array([chest[f"{side}{j}"]]) for j in
                                      ("ShoulderPitch", "ShoulderRoll", "ElbowYaw", "ElbowRoll")),
                                    offset=robot.elbow_offset)
        assert forearm[0, 1] * inward > 0.7  # the forearm crosses towards the chest's middle
    assert settle(robot, pose(Head=("y", 30)))["HeadYaw"] == pytest.approx(np.radians(30), abs=1e-3)  # to its left
    assert settle(robot, pose(Head=("x", 20)))["HeadPitch"] == pytest.approx(np.radians(20), abs=1e-3)  # down


def test_pepper_leans_on_hip_and_knee() -> None:
    upper = settle(PEPPER, pose(Spine2=("x", 20)))  # upper spine forward
    assert upper["HipPitch"] == pytest.approx(-np.radians(20), abs=1e-3) and upper["KneePitch"] == pytest.approx(0)
    lower = settle(PEPPER, pose(Spine=("x", 15)))  # lower spine forward
    assert lower["KneePitch"] == pytest.approx(-np.radians(15), abs=1e-3)
    assert lower["HipPitch"] == pytest.approx(0, abs=1e-3)
    side = settle(PEPPER, pose(Spine2=("z", -10)))  # about the forward axis: a lean to the character's left
    assert side["HipRoll"] == pytest.approx(np.radians(10), abs=1e-3)


@pytest.mark.parametrize("offset", [0.0, PEPPER.elbow_offset])
@pytest.mark.parametrize("left", [True, False])
def test_the_inverse_reproduces_the_forward_model(left: bool, offset: float) -> None:
    rng = np.random.default_rng(0)
    n = 2000
    pitch, yaw = rng.uniform(-2.0, 2.0, n), rng.uniform(-2.0, 2.0, n)
    roll = rng.uniform(0.1, 1.3, n) * (1 if left else -1)
    bend = rng.uniform(0.1, 1.5, n) * (-1 if left else 1)
    upper, forearm = arm_directions(pitch, roll, yaw, bend, offset)
    a = arm_angles(upper, forearm, left=left, offset=offset)
    upper2, forearm2 = arm_directions(a["pitch"], a["roll"], a["elbow_yaw"], a["elbow_roll"], offset)
    assert np.abs(upper2 - upper).max() < 1e-9 and np.abs(forearm2 - forearm).max() < 1e-9
    assert np.allclose(a["roll"], roll) and np.allclose(a["elbow_roll"], bend)


def _human_directions(retargeter: RobotRetargeter, x: np.ndarray, arm: str, forearm: str, hand: str):
    positions, rotations = retargeter.kinematics.pose(x)
    index = retargeter._index
    chest = rotations[index["Spine3"]] @ retargeter._axes["Spine3"]
    up = np.einsum("nji,nj->ni", chest, positions[index[forearm]] - positions[index[arm]])
    low = np.einsum("nji,nj->ni", chest, positions[index[hand]] - positions[index[forearm]])
    return up / np.linalg.norm(up, axis=1, keepdims=True), low / np.linalg.norm(low, axis=1, keepdims=True)


@pytest.mark.parametrize("robot", [NAO, PEPPER], ids=lambda r: r.name)
def test_robot_arms_point_where_the_human_arms_point_when_the_limits_allow(robot: Robot) -> None:
    """Random held arm poses: where the solution lies inside the limits, the robot's forward model gives the
    human's upper-arm and forearm directions within 1°."""
    rng = np.random.default_rng(1)
    checked = 0
    for _ in range(60):
        frame = np.zeros((1, len(J) * 3))
        for name in ("LeftArm", "LeftForeArm", "RightArm", "RightForeArm"):
            frame[0, 3 * J.index(name):3 * J.index(name) + 3] = Rotation.random(random_state=rng).as_rotvec() * 0.7
        retargeter = RobotRetargeter(robot, _template(), J, FPS)
        human = retargeter.human(frame)
        angles = retargeter.push(np.repeat(frame, 80, axis=0))[-1]
        for arm, forearm, hand, side in (("LeftArm", "LeftForeArm", "LeftHand", "L"),
                                         ("RightArm", "RightForeArm", "RightHand", "R")):
            names = [f"{side}{j}" for j in ("ShoulderPitch", "ShoulderRoll", "ElbowYaw", "ElbowRoll")]
            cols = [robot.joints.index(n) for n in names]
            a = arm_angles(human[side + "upper"], human[side + "forearm"], left=side == "L", offset=robot.elbow_offset)
            target = [a["pitch"][0], a["roll"][0], a["elbow_yaw"][0], a["elbow_roll"][0]]
            inside = all(robot.limits[n][0] + 1e-3 < value < robot.limits[n][1] - 1e-3
                         for n, value in zip(names, target))
            if not inside:
                continue
            up, low = arm_directions(*(angles[[c]] for c in cols), offset=robot.elbow_offset)
            human_up, human_low = _human_directions(retargeter, frame, arm, forearm, hand)
            assert np.degrees(np.arccos(np.clip(up @ human_up[0], -1, 1)))[0] < 1.0
            assert np.degrees(np.arccos(np.clip(low @ human_low[0], -1, 1)))[0] < 1.0
            checked += 1
    assert checked >= 20


def _check_limits(robot: Robot, angles: np.ndarray, fps: int) -> None:
    lo = np.array([robot.limits[j][0] for j in robot.joints])
    hi = np.array([robot.limits[j][1] for j in robot.joints])
    assert (angles >= lo - 1e-12).all() and (angles <= hi + 1e-12).all()
    speed = np.abs(np.diff(angles, axis=0)) * fps
    assert (speed <= np.array([robot.speeds[j] for j in robot.joints]) * (1 + 1e-9)).all()
    yaw, pitch = angles[:, robot.joints.index("HeadYaw")], angles[:, robot.joints.index("HeadPitch")]
    low, high = robot.head_pitch_range(yaw)
    assert (pitch >= low - 1e-12).all() and (pitch <= high + 1e-12).all()


@pytest.mark.parametrize("robot", [NAO, PEPPER], ids=lambda r: r.name)
@pytest.mark.parametrize("fps", [20, 60])
def test_limits_and_speed_limits_hold_on_random_motion(robot: Robot, fps: int) -> None:
    """Wild motion (random jumps and fast swings through every singular pose) stays inside the tables."""
    rng = np.random.default_rng(2)
    jumps = Rotation.random(400 * len(J), random_state=rng).as_rotvec().reshape(400, -1)
    t = np.arange(400)[:, None] / fps
    swings = np.sin(2 * np.pi * rng.uniform(0.2, 3.0, 3 * len(J)) * t + rng.uniform(0, 6, 3 * len(J))) * 2.5
    angles = RobotRetargeter(robot, _template(), J, fps).push(np.concatenate([jumps, swings]))
    _check_limits(robot, angles, fps)
    _check_limits(robot, np.round(angles, DECIMALS), fps)  # as sent: rounding must not push a speed over its limit
    assert np.ptp(angles, axis=0).min() > 0.01  # every joint moved


@pytest.mark.parametrize("robot", [NAO, PEPPER], ids=lambda r: r.name)
def test_real_capture_stays_inside_the_limits_and_moves_every_joint(robot: Robot, genea_motion: Motion) -> None:
    features = motion_features(genea_motion)  # the real GENEA take at 20 FPS
    angles = RobotRetargeter(robot, genea_motion, J, FPS).push(features)
    _check_limits(robot, angles, FPS)
    assert (np.ptp(angles, axis=0) > 0.01).all(), dict(zip(robot.joints, np.ptp(angles, axis=0).round(3)))
    step = np.abs(np.diff(angles, axis=0))
    assert step.max() < 0.5  # continuous: no flips between equivalent solutions


@pytest.mark.parametrize("robot", list(ROBOTS.values()), ids=lambda r: r.name)
def test_blocks_give_the_angles_of_the_whole(robot: Robot) -> None:
    rng = np.random.default_rng(3)
    x = np.cumsum(rng.normal(0, 0.05, (300, len(J) * 3)), axis=0)
    whole = RobotRetargeter(robot, _template(), J, FPS).push(x)
    pieces = RobotRetargeter(robot, _template(), J, FPS)
    cuts = [0, 1, 2, 40, 41, 177, 300]
    parts = np.concatenate([pieces.push(x[a:b]) for a, b in zip(cuts, cuts[1:])])
    assert np.array_equal(parts, whole)


def _directions(robot: Robot, angles: np.ndarray, side: str) -> tuple[np.ndarray, np.ndarray]:
    cols = [robot.joints.index(f"{side}{j}") for j in ("ShoulderPitch", "ShoulderRoll", "ElbowYaw", "ElbowRoll")]
    return arm_directions(*(angles[:, c] for c in cols), offset=robot.elbow_offset)


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))))


@pytest.mark.parametrize("robot", [NAO, PEPPER], ids=lambda r: r.name)
def test_an_arm_raised_overhead_past_the_side_comes_back_to_a_reachable_solution(robot: Robot) -> None:
    """Raised sideways a little behind the body from down to overhead, then held: the unwrapped shoulder
    pitch runs past its limit, and must come back to the equivalent the joint can reach (arm up, not down)."""
    sweep = [pose(LeftArm=("zy", (a, 20))) for a in np.linspace(-90, 90, 40)]
    frames = np.concatenate(sweep + [sweep[-1]] * 60)
    angles = RobotRetargeter(robot, _template(), J, FPS).push(frames)
    upper, _ = _directions(robot, angles[-1:], "L")
    human = RobotRetargeter(robot, _template(), J, FPS).human(frames[-1:])["Lupper"][0]
    assert upper[0, 2] > 0.5 and _angle(upper[0], human) < 30  # the robot's arm points up too


@pytest.mark.parametrize("robot", [NAO, PEPPER], ids=lambda r: r.name)
def test_the_elbow_follows_the_shoulder_the_filter_kept(robot: Robot) -> None:
    """Arm forward with the forearm up, then straight out sideways with the forearm up: shoulder pitch is
    held there (sideways leaves it open), so the elbow must be solved from the held shoulder."""
    forward_up = pose(LeftArm=("y", -60))
    forward_up[0, 3 * J.index("LeftForeArm"):][:3] = _aim(("y", -60), (1, 0, 0), (0, 1, 0))
    side_up = pose(LeftArm=("zy", (2, 2)))  # within 3° of straight out sideways: pitch is left open
    side_up[0, 3 * J.index("LeftForeArm"):][:3] = _aim(("zy", (2, 2)), (1, 0, 0), (0, 1, 0))
    frames = np.concatenate([np.repeat(forward_up, 30, axis=0), np.repeat(side_up, 60, axis=0)])
    angles = RobotRetargeter(robot, _template(), J, FPS).push(frames)
    _, forearm = _directions(robot, angles[-1:], "L")
    assert forearm[0, 2] > 0.8  # the robot's forearm points up, as the human's does
