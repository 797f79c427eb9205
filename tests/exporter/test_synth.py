"""The demo corpus: GENEA layout, determinism, readable motion, and gestures that follow words and sound."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from app.motion.bvh import Motion, read_bvh
from app.motion.features import motion_features, skeleton_template
from app.motion.joints import UPPER_BODY_JOINTS
from app.motion.kinematics import feature_positions, joint_positions
from app.speech.transcripts import parse_transcript
from exporter.__main__ import main as exporter_main
from exporter.metrics import acceleration, jerk
from exporter.synth import clip_durations, synth_corpus
from exporter.synth.envelopes import keyframe_track, minimum_jerk
from exporter.metrics import rmse
from exporter.synth.gestures import (
    BEAT_GAP,
    BEAT_QUIETEST,
    BVH_FPS,
    _word_gestures,
    gesture_motion,
    habit,
    loudness,
    meaning,
)
from exporter.synth.text import VOCABULARY
from exporter.synth.skeleton import demo_skeleton, rest_angles
from exporter.synth.speech import SAMPLE_RATE, EspeakVoice, Speech, espeak_path, speak

HAS_ESPEAK = espeak_path() is not None
ENGINES = ["builtin", pytest.param("espeak", marks=pytest.mark.skipif(not HAS_ESPEAK, reason="espeak-ng not installed"))]
SPREAD = {"all", "big", "everything", "huge", "everyone"}
SHAKE = {"no", "not", "never", "nothing"}


@pytest.fixture(scope="module")
def corpus(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[Path]]:
    """30 s of corpus in two clips, builtin voice (works without espeak-ng)."""
    out = tmp_path_factory.mktemp("synth")
    return out, synth_corpus(out, minutes=0.5, seed=7, clip_seconds=15.0, speech="builtin")


@pytest.fixture(scope="module")
def long_clip() -> tuple[Speech, Motion]:
    """One 60 s clip in memory, enough trigger words and beats for the statistical checks."""
    rng = np.random.default_rng(11)
    speech = speak(60.0, rng, None)
    return speech, gesture_motion(speech, 60.0, rng)


def _clip(out: Path, wav: Path) -> tuple[np.ndarray, Motion, list[dict]]:
    samples, rate = sf.read(wav, dtype="float32")
    assert rate == SAMPLE_RATE
    motion = read_bvh(out / "Motion" / f"{wav.stem}.bvh")
    words = json.loads((out / "Transcripts" / f"{wav.stem}.json").read_text())
    return samples, motion, words


def _channel(motion: Motion, joint: str, axis: str) -> np.ndarray:
    skeleton = motion.skeleton
    return motion.values[:, skeleton.channel_index(skeleton.index(joint), f"{axis}rotation")]


def _word_frames(speech: Speech, n: int, chosen: set[str], pad: float = 0.15) -> np.ndarray:
    """Boolean (frames,) mask: inside a chosen word (plus ``pad`` s after it)."""
    mask = np.zeros(n, dtype=bool)
    for w in speech.words:
        if w.text.lower() in chosen:
            mask[int(w.start * BVH_FPS): int((w.end + pad) * BVH_FPS)] = True
    return mask


def test_clip_durations_split_minutes_into_clips() -> None:
    assert clip_durations(10, 60) == [60.0] * 10
    assert clip_durations(2.5, 60) == [60.0, 60.0, 30.0]
    assert clip_durations(0.4, 60) == [24.0]
    with pytest.raises(ValueError):
        clip_durations(0, 60)


def test_synth_corpus_writes_genea_layout(corpus: tuple[Path, list[Path]]) -> None:
    out, wavs = corpus
    assert [p.name for p in wavs] == ["Synth_7_001.wav", "Synth_7_002.wav"]
    stems = {p.stem for p in wavs}
    assert {p.stem for p in (out / "Audio").glob("*.wav")} == stems
    assert {p.stem for p in (out / "Motion").glob("*.bvh")} == stems
    assert {p.stem for p in (out / "Transcripts").glob("*.json")} == stems


def test_synth_corpus_same_seed_same_bytes(tmp_path: Path) -> None:
    first = synth_corpus(tmp_path / "a", minutes=0.1, seed=3, speech="builtin")
    again = synth_corpus(tmp_path / "b", minutes=0.1, seed=3, speech="builtin")
    other = synth_corpus(tmp_path / "c", minutes=0.1, seed=4, speech="builtin")
    for folder, ext in (("Audio", "wav"), ("Motion", "bvh"), ("Transcripts", "json")):
        a = (tmp_path / "a" / folder / f"{first[0].stem}.{ext}").read_bytes()
        assert a == (tmp_path / "b" / folder / f"{again[0].stem}.{ext}").read_bytes()
        assert a != (tmp_path / "c" / folder / f"{other[0].stem}.{ext}").read_bytes()


def test_synth_bvh_is_60fps_genea_skeleton(corpus: tuple[Path, list[Path]]) -> None:
    out, wavs = corpus
    motion = read_bvh(out / "Motion" / f"{wavs[0].stem}.bvh")
    assert motion.fps == pytest.approx(60.0)
    names = motion.skeleton.names
    assert set(UPPER_BODY_JOINTS) <= set(names)
    root = motion.skeleton.joints[0]
    assert root.name == "Hips" and root.channels == ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")
    assert all(j.rotation_order == "ZXY" for j in motion.skeleton.joints)
    assert motion_features(motion).shape == (300, 45)  # 15 s at 20 FPS


def test_synth_audio_and_motion_same_duration(corpus: tuple[Path, list[Path]]) -> None:
    out, wavs = corpus
    for wav in wavs:
        samples, motion, _ = _clip(out, wav)
        assert abs(len(samples) / SAMPLE_RATE - motion.n_frames / 60.0) <= 1 / 60.0
        assert np.abs(samples).max() > 0.1  # there is speech, within PCM range


def test_synth_transcript_times_inside_audio_and_ordered(corpus: tuple[Path, list[Path]]) -> None:
    out, wavs = corpus
    for wav in wavs:
        samples, _, words = _clip(out, wav)
        duration = len(samples) / SAMPLE_RATE
        starts = np.array([w["start"] for w in words])
        ends = np.array([w["end"] for w in words])
        assert len(words) > 15
        assert (starts >= 0).all() and (ends <= duration).all() and (starts < ends).all()
        assert (starts[1:] >= ends[:-1]).all()  # no overlap
        assert len(parse_transcript(json.dumps(words), duration=duration).words) == len(words)


def test_synth_words_are_where_the_sound_is(corpus: tuple[Path, list[Path]]) -> None:
    out, wavs = corpus
    samples, _, words = _clip(out, wavs[0])
    inside = np.zeros(len(samples), dtype=bool)
    for w in words:
        inside[int(w["start"] * SAMPLE_RATE): int(w["end"] * SAMPLE_RATE)] = True
    assert np.mean(samples[~inside] ** 2) < 1e-3 * np.mean(samples[inside] ** 2)


@pytest.mark.parametrize("engine", ENGINES)
def test_speak_stressed_syllables_are_louder(engine: str, tmp_path: Path) -> None:
    voice = EspeakVoice(espeak_path() or "", tmp_path) if engine == "espeak" else None
    speech = speak(20.0, np.random.default_rng(5), voice)
    loud = loudness(speech.samples, int(20.0 * BVH_FPS))
    stressed = [loud[int(w.stress * BVH_FPS)] for w in speech.words if w.stress is not None]
    weak = [loud[int((w.start + w.end) / 2 * BVH_FPS)] for w in speech.words if w.stress is None and not w.filler]
    assert np.mean(stressed) > np.mean(weak) + 0.1


def test_synth_trigger_all_spreads_the_arms(long_clip: tuple[Speech, Motion]) -> None:
    speech, motion = long_clip
    spread = _word_frames(speech, motion.n_frames, SPREAD)
    talking = _word_frames(speech, motion.n_frames, {w.text.lower() for w in speech.words}) & ~spread
    assert spread.sum() > 30
    for joint, sign in (("RightArm", 1.0), ("LeftArm", -1.0)):
        z = sign * _channel(motion, joint, "Z")  # smaller = arm further from the body
        assert z[talking].mean() - z[spread].mean() > 15.0


def test_synth_trigger_no_shakes_the_head(long_clip: tuple[Speech, Motion]) -> None:
    speech, motion = long_clip
    shake = _word_frames(speech, motion.n_frames, SHAKE)
    yaw = _channel(motion, "Head", "Y")
    velocity = np.abs(np.diff(yaw, prepend=yaw[0]))
    assert shake.sum() > 20
    assert velocity[shake].mean() > 3.0 * velocity[~shake].mean()


def test_synth_trigger_i_brings_a_hand_to_the_chest(long_clip: tuple[Speech, Motion]) -> None:
    speech, motion = long_clip
    names = motion.skeleton.names
    positions = joint_positions(motion)
    chest = positions[:, names.index("Spine3")]
    hands = positions[:, [names.index("RightHand"), names.index("LeftHand")]]
    nearest = np.linalg.norm(hands - chest[:, None], axis=-1).min(axis=1)
    self_frames = _word_frames(speech, motion.n_frames, {"i", "me", "my"})
    others = _word_frames(speech, motion.n_frames, {w.text.lower() for w in speech.words}) & ~self_frames
    assert self_frames.sum() > 20
    assert nearest[others].mean() - nearest[self_frames].mean() > 8.0


def test_word_gestures_start_before_the_word(long_clip: tuple[Speech, Motion]) -> None:
    speech, motion = long_clip
    loud = loudness(speech.samples, motion.n_frames)
    gestures = _word_gestures(speech.words, loud, np.random.default_rng(0))
    starts = np.array([w.start for w in speech.words])
    assert len(gestures) > 10
    for g in gestures:  # each gesture leads some word by 0.1-0.2 s and peaks after it has begun
        lead = starts - g.onset
        assert ((lead >= 0.1 - 1e-9) & (lead <= 0.2 + 1e-9)).any()
        assert g.peak > g.onset + 0.2


def test_synth_beat_size_follows_loudness(long_clip: tuple[Speech, Motion]) -> None:
    """The beats on louder syllables are deeper strokes: over the beats the generator makes (not the stressed
    syllables it skips), the louder half dips further than the quieter half."""
    speech, motion = long_clip
    loud = loudness(speech.samples, motion.n_frames)  # measured from the waveform, like the generator does
    forearm = np.stack([_channel(motion, "RightForeArm", "Y"), -_channel(motion, "LeftForeArm", "Y")], axis=1)
    gesturing = {w.text.lower() for w in speech.words if (habit(w.text) or ("", "head"))[1] != "head"}
    gestures = _word_frames(speech, motion.n_frames, gesturing, pad=0.0)  # words with a hand gesture of their own
    sizes, dips, last = [], [], -1.0
    for w in speech.words:
        if w.stress is None or w.filler or w.stress - last < BEAT_GAP:
            continue
        apex = int(round(w.stress * BVH_FPS))
        size = loud[max(0, apex - 4): apex + 5].max()
        if size < BEAT_QUIETEST:
            continue
        last = w.stress
        if apex < 30 or apex + 30 > motion.n_frames or gestures[apex - 6: apex + 6].any():
            continue
        # Depth of the stroke below the chord 1/6 s either side: a slow rise into gesture space cancels out.
        dips.append(((forearm[apex - 10] + forearm[apex + 10]) / 2 - forearm[apex]).max())
        sizes.append(size)
    sizes_, dips_ = np.array(sizes), np.array(dips)
    louder = sizes_ >= np.median(sizes_)
    assert len(sizes) >= 8
    assert dips_[louder].mean() > dips_[~louder].mean()


def test_synth_motion_statistics_like_human_motion(corpus: tuple[Path, list[Path]]) -> None:
    out, wavs = corpus
    motions = [read_bvh(out / "Motion" / f"{p.stem}.bvh") for p in wavs]
    template = skeleton_template(motions)
    positions = [feature_positions(motion_features(m), template) for m in motions]
    # GENEA ground truth at 20 FPS: about 100-150 cm/s² and 2000 cm/s³; the same order of magnitude here.
    assert all(40.0 < acceleration(p, 20) < 400.0 for p in positions)
    assert all(500.0 < jerk(p, 20) < 8000.0 for p in positions)


def test_demo_skeleton_rests_with_arms_down() -> None:
    skeleton = demo_skeleton()
    values = np.concatenate([[0.0, 92.0, 0.0], rest_angles().ravel()])[None]
    positions = joint_positions(Motion(skeleton=skeleton, frame_time=1 / 60, values=values))
    names = skeleton.names
    for side in ("Right", "Left"):
        shoulder, hand = positions[0, names.index(f"{side}Arm")], positions[0, names.index(f"{side}Hand")]
        assert shoulder[1] - hand[1] > 40.0  # hand well below the shoulder: not a T-pose


def test_keyframe_track_is_smooth_and_hits_keys() -> None:
    t = np.linspace(0.0, 3.0, 301)
    track = keyframe_track([0.5, 1.0, 2.0], np.array([[0.0], [1.0], [0.25]]), t)[:, 0]
    assert track[t <= 0.5].max() == 0.0 and track[100] == pytest.approx(1.0) and track[-1] == 0.25
    assert np.abs(np.diff(track, n=2)).max() < 5e-3  # no kinks at the keys
    assert minimum_jerk(np.array([0.0, 0.5, 1.0])).tolist() == [0.0, 0.5, 1.0]


def test_synth_command_writes_corpus(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = exporter_main(["synth", str(tmp_path), "--minutes", "0.05", "--seed", "2", "--speech", "builtin"])
    assert code == 0
    assert (tmp_path / "Motion" / "Synth_2_001.bvh").is_file()
    assert "[1/1] Synth_2_001" in capsys.readouterr().out


@pytest.mark.skipif(not HAS_ESPEAK, reason="espeak-ng not installed")
def test_synth_corpus_with_espeak_is_consistent(tmp_path: Path) -> None:
    wavs = synth_corpus(tmp_path, minutes=0.1, seed=1, speech="espeak")
    samples, motion, words = _clip(tmp_path, wavs[0])
    assert abs(len(samples) / SAMPLE_RATE - motion.n_frames / 60.0) <= 1 / 60.0
    assert words and words[-1]["end"] <= len(samples) / SAMPLE_RATE
    again = synth_corpus(tmp_path / "again", minutes=0.1, seed=1, speech="espeak")
    assert again[0].read_bytes() == wavs[0].read_bytes()


def test_the_same_word_brings_the_same_gesture_with_the_same_hand() -> None:
    assert habit("House") == habit("house")  # a habit of the word, not of its spelling in the sentence
    assert habit("you") in {("you", "right"), ("you", "left")}
    assert habit("all") == ("spread", "both") and habit("no") == ("shake", "head")
    plans = [habit(w) for w in VOCABULARY]
    assert len({p[0] for p in plans if p}) == 6  # content words do not all share one gesture
    assert 0.2 < plans.count(None) / len(plans) < 0.4  # and about 30 % get none
    assert {p[1] for p in plans if p} == {"right", "left", "both"}


def test_habits_follow_the_meaning_of_words_the_corpus_never_says() -> None:
    coordinates = np.stack([meaning(w) for w in VOCABULARY])
    np.testing.assert_allclose(coordinates.mean(axis=0), 0.0, atol=1e-6)  # centred on the grammar's words
    np.testing.assert_allclose(coordinates.std(axis=0), 1.0, rtol=1e-6)  # each axis of unit variance
    unseen = ("acoustic environment corpus recording pause microphone umbrella guitar elephant keyboard ocean "
              "triangle whisper enormous tiny journey piano castle thunder").split()
    assert not set(unseen) & set(VOCABULARY)
    plans = [habit(w) for w in unseen]
    assert plans == [habit(w) for w in unseen]
    assert len({p[0] for p in plans if p}) >= 4  # new words get habits of their own, not one default


def test_motion_follows_from_the_speech(long_clip: tuple[Speech, Motion]) -> None:
    """Two motions drawn for the same speech are much closer to each other than to the mean pose.

    A model trained on the corpus can only beat the mean pose by as much as the speech decides the motion:
    if half the motion were chance (which hand, which gesture), no model could come near the truth.
    """
    speech, _ = long_clip
    draws = [gesture_motion(speech, 60.0, np.random.default_rng(seed)) for seed in (1, 2)]
    first, second = (feature_positions(motion_features(m), m) for m in draws)
    spread = rmse(first, np.broadcast_to(first.mean(axis=0), first.shape))
    # Expected error of the best possible predictor (the mean of the two draws' distribution) vs the mean pose.
    assert rmse(first, second) / np.sqrt(2) < 0.6 * spread
    assert rmse(first, second) > 0.1 * spread  # and still not the same motion twice


def test_synth_into_a_folder_that_holds_a_corpus_is_refused(tmp_path: Path) -> None:
    """It once added its clips beside the earlier ones, and `dataset` read both as one corpus."""
    from exporter.errors import ExporterError

    synth_corpus(tmp_path / "corpus", minutes=0.1, seed=3, speech="builtin")
    before = sorted(p.name for p in (tmp_path / "corpus" / "Audio").iterdir())
    with pytest.raises(ExporterError, match="already holds a corpus"):
        synth_corpus(tmp_path / "corpus", minutes=0.1, seed=4, speech="builtin")
    assert sorted(p.name for p in (tmp_path / "corpus" / "Audio").iterdir()) == before
