"""Stick figures of the robot retargeting: each pose of the skeleton beside the NAO or Pepper pose made from it.

    python docs/robot_figures.py [--genea ../shared/data/genea/sample_genea2020_skeleton.bvh] [--out docs]

writes robot-nao.png and robot-pepper.png: known poses (arms down, arms spread, pointing forward, hand to
chest), then frames of a real capture when one is given. The robot is drawn from its own forward model
(link lengths from Aldebaran's documentation) and the angles of ``app.motion.robots``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from app.motion.bvh import Motion, read_bvh  # noqa: E402
from app.motion.features import motion_features  # noqa: E402
from app.motion.joints import UPPER_BODY_JOINTS as J  # noqa: E402
from app.motion.robots import ROBOTS, Robot, RobotRetargeter, arm_directions  # noqa: E402
from app.settings import DEFAULT_MODEL_STORE  # noqa: E402

# metres: shoulder (x, y, z) from the torso, upper arm, forearm with hand, neck height
BODY = {"nao": ((0.0, 0.098, 0.100), 0.105, 0.1137, 0.1265), "pepper": ((-0.057, 0.1497, 0.0868), 0.1812, 0.245, 0.17)}
BONES = [("Spine", "Spine1"), ("Spine1", "Spine2"), ("Spine2", "Spine3"), ("Spine3", "Neck"), ("Neck", "Neck1"),
         ("Neck1", "Head"), ("Spine3", "RightShoulder"), ("RightShoulder", "RightArm"), ("RightArm", "RightForeArm"),
         ("RightForeArm", "RightHand"), ("Spine3", "LeftShoulder"), ("LeftShoulder", "LeftArm"),
         ("LeftArm", "LeftForeArm"), ("LeftForeArm", "LeftHand")]


def _pose(**rotations: tuple[str, float]) -> np.ndarray:
    x = np.zeros((len(J), 3))
    for name, (axes, degrees) in rotations.items():
        x[J.index(name)] = Rotation.from_euler(axes, degrees, degrees=True).as_rotvec()
    return x.reshape(-1)


def _aim(parent: tuple[str, float], rest: tuple[float, float, float], direction: tuple[float, float, float]):
    inside = Rotation.from_euler(*parent, degrees=True).inv().apply(direction)
    return Rotation.align_vectors([inside], [rest])[0].as_rotvec()


def known_poses() -> dict[str, np.ndarray]:
    """The poses the tests check, on a T-pose rest skeleton (GENEA's axes: y up, z forward, x left)."""
    chest = _pose(LeftArm=("z", -80), RightArm=("z", 80))
    chest[3 * J.index("LeftForeArm"):][:3] = _aim(("z", -80), (1, 0, 0), (-0.9, 0.1, 0.4))
    chest[3 * J.index("RightForeArm"):][:3] = _aim(("z", 80), (-1, 0, 0), (0.9, 0.1, 0.4))
    point = _pose(RightArm=("y", 90), LeftArm=("z", -85), Head=("y", -20))
    return {"arms down": _pose(LeftArm=("z", -88), RightArm=("z", 88)), "arms spread": _pose(),
            "pointing (right)": point, "hand to chest": chest}


def human_points(retargeter: RobotRetargeter, frame: np.ndarray) -> dict[str, np.ndarray]:
    """The skeleton's joints in the robot's axes (x forward, y left, z up), metres, chest at the origin."""
    positions, _ = retargeter.kinematics.pose(frame[None])
    names = dict(zip(J, retargeter.kinematics.driven))
    body = retargeter._axes["Spine"]  # rest frame of the body; the root hardly turns in these takes
    rest = retargeter.kinematics.pose(np.zeros((1, len(frame))))[1][retargeter._index["Spine"]][0] @ body
    origin = positions[retargeter._index["Spine3"]][0]
    return {n: rest.T @ (positions[i][0] - origin) / 100.0 for n, i in names.items()}


def robot_points(robot: Robot, angles: dict[str, float]) -> list[tuple[np.ndarray, np.ndarray]]:
    """Line segments of the robot's stick figure from its joint angles (its own forward kinematics)."""
    (sx, sy, sz), upper, lower, neck = BODY[robot.name]
    segments = []
    lean = np.eye(3)
    if "HipPitch" in angles:  # the torso turns on the legs: base → knee → hip pitch → hip roll → torso
        pitch = -(angles["KneePitch"] + angles["HipPitch"])
        lean = Rotation.from_euler("YX", [pitch, -angles["HipRoll"]]).as_matrix()  # Ry(pitch) Rx(-roll)
        segments.append((np.array([0, 0, -0.45]), np.array([0, 0, -0.2])))
    base = lean @ np.array([0, 0, -0.2 if robot.name == "pepper" else -0.1])
    top = lean @ np.array([0, 0, neck])
    segments.append((base, top))
    facing = Rotation.from_euler("ZY", [angles["HeadYaw"], angles["HeadPitch"]]).as_matrix()[:, 0]
    segments.append((top, top + lean @ facing * 0.06))
    for side, sign in (("L", 1), ("R", -1)):
        shoulder = lean @ np.array([sx, sign * sy, sz])
        segments.append((lean @ np.array([sx, 0, sz]), shoulder))
        a = [np.array([angles[f"{side}{j}"]]) for j in ("ShoulderPitch", "ShoulderRoll", "ElbowYaw", "ElbowRoll")]
        up_dir, fore_dir = arm_directions(*a, offset=robot.elbow_offset)
        elbow = shoulder + lean @ up_dir[0] * upper
        wrist = elbow + lean @ fore_dir[0] * lower
        segments += [(shoulder, elbow), (elbow, wrist)]
    return segments


def _draw(ax, segments: list[tuple[np.ndarray, np.ndarray]], colour: str, title: str, span: float) -> None:
    for a, b in segments:
        ax.plot(*zip(a, b), color=colour, lw=2.5)
    ax.set_xlim(-span, span), ax.set_ylim(-span, span), ax.set_zlim(-span, span)
    ax.view_init(elev=15, azim=55)  # in front of the figure and to its left, so reaching forward shows
    ax.set_box_aspect((1, 1, 1))
    ax.set_xticks([]), ax.set_yticks([]), ax.set_zticks([])
    ax.set_title(title, fontsize=9)


def figure(robot: Robot, template: Motion, frames: dict[str, np.ndarray], path: Path) -> Path:
    """One PNG: a column per frame, the skeleton above, the robot below."""
    fig = plt.figure(figsize=(2.3 * len(frames), 4.8))
    for k, (name, frame) in enumerate(frames.items()):
        retargeter = RobotRetargeter(robot, template, J, 20)
        angles = dict(zip(robot.joints, retargeter.push(np.repeat(frame[None], 60, axis=0))[-1]))
        points = human_points(retargeter, frame)
        human = [(points[a], points[b]) for a, b in BONES]
        _draw(fig.add_subplot(2, len(frames), k + 1, projection="3d"), human, "#335", name, 0.75)
        _draw(fig.add_subplot(2, len(frames), len(frames) + k + 1, projection="3d"), robot_points(robot, angles),
              "#c50", robot.name.upper() if robot.name == "nao" else "Pepper", 0.4 if robot.name == "nao" else 0.55)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--genea", type=Path, help="a real capture (BVH) to take frames from as well")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    template = read_bvh(DEFAULT_MODEL_STORE / "demo" / "skeleton.bvh")
    capture = read_bvh(args.genea) if args.genea else None
    for robot in ROBOTS.values():
        print(figure(robot, template, known_poses(), args.out / f"robot-{robot.name}.png"))
        if capture is not None:  # frames of the take, on its own skeleton
            features = motion_features(capture)
            frames = {f"capture {t:g} s": features[int(t * 20)] for t in (2.0, 4.5, 7.0, 9.5)}
            print(figure(robot, capture, frames, args.out / f"robot-{robot.name}-capture.png"))

if __name__ == "__main__":
    main()
