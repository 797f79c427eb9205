"""Gestures for the demo corpus, driven by both the words and the sound of a synthesised clip.

So that a model (and its no-text / no-audio ablations) has something to learn from each modality:
- text: trigger words start gestures keyed to their times ("I" hand to chest, "you" arm forward, "all"
  both arms spread, "no" head shake, "this" point down, "that" point away, "up" raise the hand); most
  stressed content words get a gesture too, as people gesture on more than keywords: each word its own
  habitual kind and hand (see ``habit``), each gesture with preparation, stroke, hold and retraction;
- audio: beats (a quick down-up stroke of forearm and hand, a head nod) on stressed syllables, their size
  measured from the waveform's loudness there; the arms rise into gesture space while someone speaks;
- neither: breathing, slow sway and small variability of the arms, as in motion capture.
Gestures start 0.1–0.2 s before their word and move with minimum-jerk profiles (attack ~0.3 s).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from app.motion.bvh import Motion
from app.speech.text import TextEncoder
from exporter.synth.envelopes import keyframe_track, slow_noise, stroke
from exporter.synth.skeleton import (
    HIP_HEIGHT,
    JOINT_NAMES,
    demo_skeleton,
    mirror,
    rest_angles,
)
from exporter.synth.speech import SAMPLE_RATE, Speech, SpokenWord
from exporter.synth.text import TRIGGERS, VOCABULARY

TEXT_ENCODER = Path(__file__).resolve().parents[2] / "model_store" / "text-encoders" / "all-minilm-l6-v2"

BVH_FPS = 60
ARM = ("RightArm", "RightForeArm", "RightHand")
# Right-arm poses, (Z, X, Y) degrees per joint of ARM; found by inverse kinematics on the demo skeleton so
# that the wrist lands where the gesture needs it (hip-centred cm: chest ≈ (-8, 38, 20), etc.).
ENGAGED = ((76.0, 0.0, 8.0), (0.0, 0.0, 80.0), (0.0, 0.0, 0.0))  # forearms forward at waist height
HAND_GESTURES: dict[str, tuple[tuple[float, float, float], ...]] = {
    "self": ((53.0, 40.0, 33.0), (0.0, 0.0, 134.0), (0.0, 15.0, 0.0)),
    "you": ((76.0, -1.0, 78.0), (0.0, 0.0, 18.0), (-10.0, 0.0, 0.0)),
    "spread": ((22.0, 0.0, 5.0), (0.0, -20.0, 40.0), (0.0, -30.0, 0.0)),
    "point_down": ((92.0, 0.0, 33.0), (0.0, 0.0, 38.0), (25.0, 0.0, 0.0)),
    "point_away": ((49.0, -30.0, 44.0), (0.0, 0.0, 50.0), (0.0, 0.0, 0.0)),
    "raise": ((51.0, -72.0, 94.0), (0.0, 0.0, 65.0), (0.0, 0.0, 0.0)),
}
KINDS = tuple(HAND_GESTURES)
# A beat stroke of amplitude 1 (right side): forearm and hand drop, then come back.
BEAT = ((0.0, 0.0, -8.0), (0.0, 0.0, -40.0), (20.0, 0.0, 0.0))
BEAT_DOWN, BEAT_UP = 0.2, 0.28  # seconds to the beat's apex and back
BEAT_GAP = 0.35  # seconds: the closest two beats come; stressed syllables between them get none
BEAT_QUIETEST = 0.25  # loudness under which a stressed syllable gets no beat
# A stressed non-trigger word habitually gets a gesture of its own where its fourth axis of meaning is above
# this (about 70 % of the grammar's words), and the left hand where its fifth is below the other (about a third).
GESTURE_AXIS_CUT, LEFT_AXIS_CUT = -0.52, -0.43
SKIP_P = 0.05  # chance that a habitual gesture is left out this time
OTHER_HAND_P = 0.05  # chance that a one-handed gesture is made with the other hand this time
CONTENT_KINDS = ("you", "spread", "point_away", "raise", "self", "point_down")
# Human motion statistics these settings were tuned to (15 upper-body joints, hip-centred, 20 FPS; measured
# by `python -m exporter stats`): mean speed 12-20 cm/s, acceleration 110-180 cm/s², jerk 1,750-2,900 cm/s³.
SHAKE_HZ, SHAKE_DEG = 2.6, 13.0
# The torso takes part: (joint, channel 0=Z 1=X 2=Y, degrees at full weight) per gesture of the right hand
# (mirrored for the left; "spread" uses both hands, so each adds half). People lean into "you", open the
# chest for "all", and turn a little toward the gesturing hand.
TORSO: dict[str, tuple[tuple[str, int, float], ...]] = {
    "self": (("Spine2", 1, 2.0), ("Spine", 2, -2.0)),
    "you": (("Spine1", 1, 3.5), ("Spine", 2, -4.0), ("RightShoulder", 2, 5.0)),
    "spread": (("Spine2", 1, -1.5), ("Spine3", 1, -1.5), ("RightShoulder", 0, -4.0)),
    "point_down": (("Spine1", 1, 2.5), ("Spine", 2, -3.0)),
    "point_away": (("Spine", 2, -5.0), ("Neck", 2, -4.0)),
    "raise": (("RightShoulder", 0, -7.0), ("Spine", 0, 2.0), ("Spine2", 1, -1.5)),
}


@dataclass(frozen=True)
class Gesture:
    """A word-triggered gesture: starts at ``onset``, fully on at ``peak``, held to ``hold_end``."""

    kind: str
    side: str  # "right", "left", "both" or "head"
    onset: float
    peak: float
    hold_end: float
    release: float
    amplitude: float


def loudness(samples: np.ndarray, n_frames: int, fps: float = BVH_FPS) -> np.ndarray:
    """(n_frames,) loudness in [0, 1] from the waveform: RMS over 40 ms at each frame, dB relative to the
    clip's loudest speech (99.5th percentile, robust to a click); 0 means 24 dB or more below it, or silence."""
    width = int(0.04 * SAMPLE_RATE)
    power = np.convolve(samples.astype(np.float64) ** 2, np.ones(width) / width, mode="same")
    centres = np.minimum((np.arange(n_frames) / fps * SAMPLE_RATE).astype(int), len(samples) - 1)
    db = 10.0 * np.log10(power[centres] + 1e-10)
    voiced = db[db > db.max() - 40.0]
    reference = np.percentile(voiced, 99.5) if len(voiced) else db.max()
    return np.clip((db - reference + 24.0) / 24.0, 0.0, 1.0)


@functools.cache
def _encoder() -> TextEncoder:
    """The text encoder the committed store ships: the word vectors the habits are read from."""
    if not (TEXT_ENCODER / "model.onnx").is_file():
        raise RuntimeError(f"the demo corpus needs the text encoder in {TEXT_ENCODER}; "
                           "write it with `python -m exporter text-encoder`")
    return TextEncoder.load(TEXT_ENCODER)


@functools.cache
def _meaning_axes() -> tuple[np.ndarray, np.ndarray]:
    """(mean, (5, dim) axes): the grammar's words' vectors (each word encoded alone by the shipped text
    encoder), centred, and their first five principal axes, scaled so each coordinate has unit variance and
    turned so that each axis's largest component is positive (the same axes on any machine)."""
    vectors = np.stack([_encoder().word_vectors([word])[0] for word in VOCABULARY]).astype(np.float64)
    mean = vectors.mean(axis=0)
    _, scale, axes = np.linalg.svd(vectors - mean, full_matrices=False)
    axes = axes[:5] * np.sign(axes[:5, np.abs(axes[:5]).argmax(axis=1)].diagonal())[:, None]  # LAPACK's signs are arbitrary
    return mean, axes * (np.sqrt(len(VOCABULARY)) / scale[:5, None])


@functools.cache
def meaning(word: str) -> np.ndarray:
    """(5,) where ``word`` (encoded alone) lies on the main axes of meaning of the grammar's words."""
    mean, axes = _meaning_axes()
    return axes @ (_encoder().word_vectors([word.lower()])[0].astype(np.float64) - mean)


def habit(word: str) -> tuple[str, str] | None:
    """The gesture kind and hand this speaker habitually uses with ``word``, or None for a content word they
    do not gesture on.

    People have gesture habits: the same word tends to bring the same gesture with the same hand, and words
    alike in meaning bring alike gestures. Here a word's place on the main axes of meaning (``meaning``)
    decides: the farthest of the first three axes, and its direction, pick the kind; the fourth whether
    the word gets a gesture at all; the fifth the hand. So the corpus's gestures follow from its words, a
    model can learn them from the word vectors, and a word the corpus never says still has a habit. Timing,
    size and now and then the hand, or the gesture itself, change between repetitions.
    """
    key = word.lower()
    kind = TRIGGERS.get(key)
    place = meaning(key)
    if kind is None:
        if place[3] < GESTURE_AXIS_CUT:
            return None
        axis = int(np.argmax(np.abs(place[:3])))
        kind = CONTENT_KINDS[2 * axis + int(place[axis] > 0)]
    side = "head" if kind == "shake" else "both" if kind == "spread" else ("right", "left")[int(place[4] < LEFT_AXIS_CUT)]
    return kind, side


def _word_gestures(words: tuple[SpokenWord, ...], loud: np.ndarray, rng: np.random.Generator) -> list[Gesture]:
    out: list[Gesture] = []
    for word in words:
        plan = habit(word.text)
        trigger = word.text.lower() in TRIGGERS  # trigger words gesture even unstressed
        if plan is None or (not trigger and (word.stress is None or word.filler)):
            continue
        if rng.random() < SKIP_P:  # people do not gesture on every word they habitually gesture on
            continue
        kind, side = plan
        if side in ("right", "left") and rng.random() < OTHER_HAND_P:
            side = "left" if side == "right" else "right"
        frames = slice(int(word.start * BVH_FPS), int(word.end * BVH_FPS) + 1)
        amplitude = float(rng.uniform(0.95, 1.15)) * (1.05 + 0.35 * float(loud[frames].max(initial=0.0)))
        onset = word.start - rng.uniform(0.1, 0.2)
        peak = onset + rng.uniform(0.35, 0.5)
        hold_end = max(word.end + rng.uniform(0.1, 0.3), peak + 0.05)
        out.append(Gesture(kind, side, onset, peak, hold_end, float(rng.uniform(0.55, 0.75)), amplitude))
    return out


def _gesture_track(gestures: list[Gesture], kinds: tuple[str, ...], t: np.ndarray) -> np.ndarray:
    """(frames, len(kinds)) weights: each gesture a key of amplitude × one-hot; one gesture flows into the
    next when they overlap instead of both adding up."""
    times: list[float] = [-1.0]
    values: list[np.ndarray] = [np.zeros(len(kinds))]
    for g in sorted(gestures, key=lambda g: g.onset):
        target = np.zeros(len(kinds))
        target[kinds.index(g.kind)] = g.amplitude
        if g.onset < times[-1]:  # still releasing the previous gesture: go straight from its hold to this one
            times.pop()
            values.pop()
        else:
            times.append(g.onset)
            values.append(np.zeros(len(kinds)))
        peak = max(g.peak, times[-1] + 0.35)
        for key, value in ((peak, target), (max(g.hold_end, peak + 0.05), target), (max(g.hold_end, peak + 0.05) + g.release, np.zeros(len(kinds)))):
            times.append(key)
            values.append(value)
    return keyframe_track(times, np.array(values), t)


def _phrases(words: tuple[SpokenWord, ...], gap: float = 1.0) -> list[tuple[float, float]]:
    """(start, end) of runs of words separated by less than ``gap`` seconds."""
    spans: list[list[float]] = []
    for word in words:
        if spans and word.start - spans[-1][1] < gap:
            spans[-1][1] = word.end
        else:
            spans.append([word.start, word.end])
    return [(a, b) for a, b in spans]


def _engagement(words: tuple[SpokenWord, ...], t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(frames,) 0 at rest → ~1 with the forearms raised in gesture space while speaking."""
    times, values = [-1.0], [0.0]
    for start, end in _phrases(words):
        level = float(rng.uniform(0.6, 1.0))
        if start - 0.55 > times[-1]:
            times.append(start - 0.55)
            values.append(0.0)
        else:
            times.pop()
            values.pop()
        times += [max(start - 0.05, times[-1] + 0.3), end + 0.1, end + 0.8]
        values += [level, level, 0.0]
    return keyframe_track(times, np.array(values), t)[:, 0]


def _beats(words: tuple[SpokenWord, ...], loud: np.ndarray, t: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(frames, 2) right/left beat strokes and (frames,) nods, on stressed syllables, sized by loudness."""
    hands = np.zeros((len(t), 2))
    nods = np.zeros(len(t))
    phrase_of = np.searchsorted([s for s, _ in _phrases(words, gap=0.4)], [w.start for w in words], side="right")
    modes = rng.choice(3, size=max(1, int(phrase_of.max(initial=0)) + 1), p=[0.4, 0.25, 0.35])  # right, left, both
    last = -1.0
    for word, phrase in zip(words, phrase_of, strict=True):
        if word.stress is None or word.filler or word.stress - last < BEAT_GAP:
            continue
        frame = int(round(word.stress * BVH_FPS))
        size = float(loud[max(0, frame - 4): frame + 5].max(initial=0.0))
        if size < BEAT_QUIETEST:
            continue
        last = word.stress
        apex = word.stress - 0.02
        bump = size * stroke(t, apex, down=BEAT_DOWN, up=BEAT_UP)
        mode = modes[phrase]
        if mode in (0, 2):
            hands[:, 0] += bump
        if mode in (1, 2):
            hands[:, 1] += bump
        nods += size * stroke(t, apex, down=0.18, up=0.26)
    return hands, nods


def _arm(
    angles: np.ndarray, j: dict[str, int], side: str, gestures: list[Gesture],
    engaged: np.ndarray, beats: np.ndarray, t: np.ndarray,
) -> None:
    """Add one side's arm (and the torso's share) in place: rest → gesture space → word gestures + beats."""
    left = side == "Left"
    flip = mirror if left else (lambda angles: angles)
    weights = _gesture_track(gestures, KINDS, t)  # (frames, kinds)
    busy = np.clip(weights.sum(axis=1), 0.0, 1.0)
    for k, joint in enumerate(ARM):
        index = j[joint.replace("Right", side)]
        engaged_pose = np.array(flip(ENGAGED[k]))
        pose = engaged[:, None] * (engaged_pose - angles[0, index])
        for c, kind in enumerate(KINDS):
            pose += weights[:, c: c + 1] * (np.array(flip(HAND_GESTURES[kind][k])) - engaged_pose)
        # Beats happen in gesture space, less so while the hand holds a word gesture.
        pose += (beats[:, int(left)] * engaged * (1.0 - 0.7 * busy))[:, None] * np.array(flip(BEAT[k]))
        angles[:, index] += pose
    for c, kind in enumerate(KINDS):
        share = 0.5 if kind == "spread" else 1.0  # both arms spread: each side adds half
        for joint, channel, degrees in TORSO[kind]:
            sign = -1.0 if left and channel != 1 else 1.0  # mirror: Z and Y change sign, X does not
            angles[:, j[joint.replace("Right", side)], channel] += share * sign * degrees * weights[:, c]


def gesture_motion(speech: Speech, duration: float, rng: np.random.Generator) -> Motion:
    """A 60 FPS motion of ``duration`` seconds on the demo skeleton that goes with ``speech``."""
    n = int(round(duration * BVH_FPS))
    t = np.arange(n) / BVH_FPS
    j = {name: i for i, name in enumerate(JOINT_NAMES)}
    angles = np.repeat(rest_angles()[None], n, axis=0)  # (frames, joints, 3) degrees, (Z, X, Y)
    loud = loudness(speech.samples, n)
    engaged = _engagement(speech.words, t, rng)
    gestures = _word_gestures(speech.words, loud, rng)
    beats, nods = _beats(speech.words, loud, t, rng)
    for side in ("Right", "Left"):
        _arm(angles, j, side, [g for g in gestures if g.side in (side.lower(), "both")], engaged, beats, t)
    head = _gesture_track([g for g in gestures if g.side == "head"], ("shake",), t)[:, 0]
    shake = head * np.sin(2.0 * np.pi * SHAKE_HZ * t + rng.uniform(0, 2 * np.pi))
    angles[:, j["Head"], 2] += SHAKE_DEG * shake
    angles[:, j["Neck1"], 2] += 0.4 * SHAKE_DEG * shake
    angles[:, j["Head"], 1] += 5.0 * nods
    angles[:, j["Neck"], 1] += 2.0 * nods
    angles[:, j["Spine2"], 1] += 1.2 * nods * engaged  # the upper body joins a beat a little
    angles[:, j["Spine3"], 1] += 0.8 * nods * engaged
    positions = _idle(angles, t, rng, j)
    values = np.concatenate([positions, angles.reshape(n, -1)], axis=1)
    return Motion(skeleton=demo_skeleton(), frame_time=1.0 / BVH_FPS, values=values)


def _idle(angles: np.ndarray, t: np.ndarray, rng: np.random.Generator, j: dict[str, int]) -> np.ndarray:
    """Add breathing, sway and small variability in place; returns the root positions (frames, 3) cm."""
    n = len(t)
    rate = 0.25 + 0.03 * slow_noise(rng, n, BVH_FPS, 0.05)[:, 0]  # breaths per second, drifting
    breath = np.sin(2.0 * np.pi * np.cumsum(rate) / BVH_FPS + rng.uniform(0, 2 * np.pi))
    angles[:, j["Spine"], 1] += 0.8 * breath
    angles[:, j["Spine1"], 1] += 0.5 * breath
    angles[:, j["Neck"], 1] -= 0.6 * breath  # the head stays level while the chest moves
    angles[:, j["RightShoulder"], 0] -= 0.8 * breath
    angles[:, j["LeftShoulder"], 0] += 0.8 * breath
    sway = slow_noise(rng, n, BVH_FPS, 0.12, dims=6)
    angles[:, j["Hips"], 2] += 2.5 * sway[:, 0]  # yaw
    angles[:, j["Hips"], 0] += 0.8 * sway[:, 1]  # roll
    angles[:, j["Spine"], 2] += 1.2 * sway[:, 2]
    angles[:, j["Spine1"], 0] += 0.6 * sway[:, 3]
    torso = slow_noise(rng, n, BVH_FPS, 1.0, dims=6)
    for k, name in enumerate(("Spine1", "Spine2", "Neck")):
        angles[:, j[name], 1] += 0.8 * torso[:, 2 * k]
        angles[:, j[name], 2] += 1.0 * torso[:, 2 * k + 1]
    drift = slow_noise(rng, n, BVH_FPS, 0.25, dims=2)
    angles[:, j["Head"], 1] += 2.0 * drift[:, 0]
    angles[:, j["Head"], 2] += 3.0 * drift[:, 1]
    # Motion capture is never still: small variability of every arm joint, faster than the sway.
    for name in ARM + tuple(a.replace("Right", "Left") for a in ARM):
        angles[:, j[name]] += 1.0 * slow_noise(rng, n, BVH_FPS, 2.0, dims=3)
    root = np.zeros((n, 3))
    root[:, 0] = 1.2 * sway[:, 4]
    root[:, 1] = HIP_HEIGHT + 0.15 * breath
    root[:, 2] = 0.8 * sway[:, 5]
    return root
