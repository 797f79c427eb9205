"""Dataset building from a GENEA-layout folder the suite writes itself (the demo corpus)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from app.motion.bvh import Joint, Motion, Skeleton, read_bvh, write_bvh
from exporter.dataset import (
    DEFAULT_TEXT_ENCODER,
    audio_statistics,
    audio_stream,
    build_dataset,
    find_clips,
    grouped_reasons,
    split_by_duration,
)
from exporter.errors import ExporterError
from exporter.synth import synth_corpus

REPO = Path(__file__).resolve().parents[2]
ENCODER = REPO / DEFAULT_TEXT_ENCODER


@pytest.fixture(scope="module")
def corpus(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("corpus")
    synth_corpus(root, minutes=0.5, seed=5, clip_seconds=7.5, speech="builtin")
    # One clip whose audio is 3 s shorter than its motion, one without a transcript.
    stems = sorted(p.stem for p in (root / "Audio").iterdir())
    short, untranscribed = stems[0], stems[1]
    samples, rate = sf.read(root / "Audio" / f"{short}.wav")
    sf.write(root / "Audio" / f"{short}.wav", samples[: len(samples) - 3 * rate], rate)
    (root / "Transcripts" / f"{untranscribed}.json").unlink()
    return root


@pytest.fixture(scope="module")
def features(corpus: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("features")
    build_dataset(corpus, out, ENCODER, seed=0, progress=False)
    return out


def test_find_clips_matches_by_stem_and_notes_missing_transcripts(corpus: Path) -> None:
    clips, skipped, notes = find_clips(corpus)
    assert len(clips) == 4 and not skipped
    assert [n["stem"] for n in notes] == [sorted(c.stem for c in clips)[1]]
    assert all(c.audio.stem == c.motion.stem for c in clips)


def test_build_dataset_skips_clip_with_length_mismatch(corpus: Path, features: Path) -> None:
    document = json.loads((features / "dataset.json").read_text())
    first = sorted(p.stem for p in (corpus / "Audio").iterdir())[0]
    assert [s["stem"] for s in document["skipped"]] == [first]
    assert "more than 1 s" in document["skipped"][0]["reason"]
    assert first not in document["clips"]


def test_build_dataset_streams_are_aligned_at_20_fps(features: Path) -> None:
    document = json.loads((features / "dataset.json").read_text())
    assert document["fps"] == 20 and len(document["clips"]) == 3
    for stem, info in document["clips"].items():
        with np.load(features / "clips" / f"{stem}.npz") as clip:
            lengths = {k: clip[k].shape[0] for k in clip.files}
            assert set(lengths.values()) == {info["frames"]}, lengths
            assert clip["text"].shape[1] == document["text_encoder"]["dim"] == 384
            assert clip["mfcc"].shape[1] == 26 and clip["motion"].shape[1] == 45
            assert clip["motion"].dtype == np.float32
        assert info["frames"] == pytest.approx(7.5 * 20, abs=1)


def test_build_dataset_untranscribed_clip_has_silence_text(corpus: Path, features: Path) -> None:
    untranscribed = sorted(p.stem for p in (corpus / "Audio").iterdir())[1]
    with np.load(features / "clips" / f"{untranscribed}.npz") as clip:
        assert not clip["text"].any()  # the silence vector is zeros
    other = next(s for s in json.loads((features / "dataset.json").read_text())["clips"] if s != untranscribed)
    with np.load(features / "clips" / f"{other}.npz") as clip:
        assert clip["text"].any()


def test_build_dataset_statistics_and_template(features: Path) -> None:
    document = json.loads((features / "dataset.json").read_text())
    stats = document["stats"]
    assert len(stats["motion"]["scale"]) == 45 and len(document["mean_pose"]) == 45
    train = document["splits"]["train"]
    motion = np.concatenate([np.load(features / "clips" / f"{s}.npz")["motion"] for s in train])
    normalised = (motion - np.asarray(stats["motion"]["mean"])) / np.asarray(stats["motion"]["scale"])
    assert np.abs(normalised).max() < 1.0  # inside the generator's tanh range
    template = read_bvh(features / "skeleton.bvh")
    assert template.n_frames == 1 and "RightForeArm" in template.skeleton.names


def test_split_by_duration_follows_paper_proportions() -> None:
    durations = {f"clip{i:03d}": 60.0 + (i % 7) for i in range(100)}
    splits = split_by_duration(durations, seed=1)
    total = sum(durations.values())
    share = {k: sum(durations[s] for s in v) / total for k, v in splits.items()}
    assert share["train"] == pytest.approx(0.84, abs=0.015)
    assert share["validation"] == pytest.approx(0.074, abs=0.015)
    assert share["test"] == pytest.approx(0.086, abs=0.015)
    assert sorted(sum(splits.values(), [])) == sorted(durations)  # every file once
    assert split_by_duration(durations, seed=1) == splits


def test_split_by_duration_small_corpus_has_every_split() -> None:
    splits = split_by_duration({"a": 60.0, "b": 60.0, "c": 60.0, "d": 60.0}, seed=0)
    assert all(len(v) >= 1 for v in splits.values())


def test_audio_stream_concatenates_parts_in_kind_order() -> None:
    clip = {"mfcc": np.ones((5, 26)), "prosody": np.zeros((5, 2)), "mel": np.full((5, 64), 2.0)}
    combined = audio_stream(clip, "mel+prosody")
    assert combined.shape == (5, 66) and (combined[:, :64] == 2).all() and (combined[:, 64:] == 0).all()
    stats = {"mel": {"mean": [1.0] * 64, "std": [2.0] * 64}, "prosody": {"mean": [3.0, 4.0], "std": [5.0, 6.0]}}
    assert audio_statistics(stats, "mel+prosody")["mean"][-2:] == [3.0, 4.0]


@pytest.fixture(scope="module")
def odd_skeletons(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[str]]:
    """Three clips: one as written, one whose rig names a leg joint otherwise, one with hinge elbows."""
    root = tmp_path_factory.mktemp("odd")
    synth_corpus(root, minutes=0.3, seed=6, clip_seconds=6, speech="builtin")
    stems = sorted(p.stem for p in (root / "Motion").iterdir())
    renamed = root / "Motion" / f"{stems[1]}.bvh"
    renamed.write_text(renamed.read_text().replace("JOINT RightUpLeg", "JOINT RightThigh"))
    hinge = root / "Motion" / f"{stems[2]}.bvh"
    motion = read_bvh(hinge)
    elbow = motion.skeleton.index("RightForeArm")
    columns = motion.skeleton.channel_slice(elbow)
    keep = [c for c in range(motion.skeleton.channel_count) if not columns.start <= c < columns.stop - 1]
    joints = [Joint(j.name, j.parent, j.offset, j.channels[-1:] if i == elbow else j.channels, j.end_site)
              for i, j in enumerate(motion.skeleton.joints)]
    hinge.write_text(write_bvh(Motion(Skeleton(joints), motion.frame_time, motion.values[:, keep])))
    return root, stems


def test_build_dataset_uses_a_clip_on_another_rig_and_skips_one_it_cannot_drive(
        odd_skeletons: tuple[Path, list[str]], tmp_path: Path) -> None:
    root, stems = odd_skeletons
    document = build_dataset(root, tmp_path, ENCODER, progress=False)
    assert sorted(document["clips"]) == stems[:2]
    (note,) = [n["note"] for n in document["notes"] if n["stem"] == stems[1]]
    assert "adds RightThigh; lacks RightUpLeg" in note and f"template comes from the clips shaped like {stems[0]}" in note
    (skip,) = document["skipped"]
    assert skip["stem"] == stems[2] and "RightForeArm" in skip["reason"] and "lack rotation channels" in skip["reason"]
    assert read_bvh(tmp_path / "skeleton.bvh").skeleton.names == read_bvh(root / "Motion" / f"{stems[0]}.bvh").skeleton.names


def test_no_usable_clips_names_each_reason_once(odd_skeletons: tuple[Path, list[str]], tmp_path: Path) -> None:
    root, stems = odd_skeletons
    for stem in stems:  # every clip on a rig of other names
        path = root / "Motion" / f"{stem}.bvh"
        path.write_text(path.read_text().replace("Spine1", "Chest"))
    try:
        with pytest.raises(ExporterError) as info:
            build_dataset(root, tmp_path, ENCODER, progress=False)
        message = str(info.value)
        # Two rigs among the three clips (one names a leg joint otherwise): two reasons, every clip named.
        assert message.count("lacks joint(s) Spine1") == 2 and all(stem in message for stem in stems)
    finally:
        for stem in stems:
            path = root / "Motion" / f"{stem}.bvh"
            path.write_text(path.read_text().replace("Chest", "Spine1"))


def test_grouped_reasons_folds_the_clip_name_out_of_the_reason() -> None:
    skipped = [{"stem": s, "reason": f"/data/Motion/{s}.bvh: line 3: bad"} for s in ("a", "b", "c", "d", "e")]
    skipped.append({"stem": "f", "reason": "no audio file"})
    assert grouped_reasons(skipped) == "a, b, c and 2 more: /data/Motion/<clip>.bvh: line 3: bad; f: no audio file"


def test_a_clip_in_metres_joins_a_corpus_in_centimetres_converted(tmp_path: Path) -> None:
    """Blender writes metres by default: the clip is read as metres, noted, and the template is the
    centimetre skeleton (not the mean of 95 cm and 0.95 m hips), with non-ASCII joint names written as UTF-8."""
    root = tmp_path / "corpus"
    synth_corpus(root, minutes=0.25, seed=7, clip_seconds=7.5, speech="builtin")
    stems = sorted(p.stem for p in (root / "Motion").iterdir())
    for stem in stems:  # a rig named in Japanese, as a Japanese tool names it
        path = root / "Motion" / f"{stem}.bvh"
        path.write_text(path.read_text().replace("JOINT LeftToeBase", "JOINT 左つま先"), encoding="utf-8")
    metres = root / "Motion" / f"{stems[1]}.bvh"
    take = read_bvh(metres)
    joints = [Joint(j.name, j.parent, j.offset / 100, j.channels, None if j.end_site is None else j.end_site / 100)
              for j in take.skeleton.joints]
    values = take.values.copy()
    values[:, :3] /= 100  # the root's position channels
    metres.write_text(write_bvh(Motion(Skeleton(joints), take.frame_time, values), decimals=None), encoding="utf-8")
    document = build_dataset(root, tmp_path / "features", ENCODER, progress=False)
    assert sorted(document["clips"]) == stems
    (note,) = [n["note"] for n in document["notes"] if n["stem"] == stems[1]]
    assert note.startswith("its lengths were read as metres")
    template = read_bvh(tmp_path / "features" / "skeleton.bvh")
    first = read_bvh(root / "Motion" / f"{stems[0]}.bvh")
    np.testing.assert_allclose([j.offset for j in template.skeleton.joints], [j.offset for j in first.skeleton.joints])
    assert "左つま先" in template.skeleton.names
    height = template.skeleton.channel_index(0, "Yposition")
    assert template.values[0, height] == pytest.approx(first.values[:, height].mean(), rel=0.1)  # not half of it


def test_a_rebuild_that_fails_leaves_the_earlier_features_as_they_were(corpus: Path, features: Path,
                                                                       tmp_path: Path) -> None:
    """Clips were written in place: an interrupted rebuild left the old dataset.json beside the new corpus's clips."""
    import shutil

    earlier = tmp_path / "features"
    shutil.copytree(features, earlier)
    before = {p.relative_to(earlier): p.read_bytes() for p in earlier.rglob("*") if p.is_file()}
    broken = tmp_path / "broken"
    shutil.copytree(corpus, broken)
    for path in (broken / "Motion").iterdir():  # no clip is usable: the build fails after reading them all
        path.write_text(path.read_text().replace("Spine1", "Chest"))
    with pytest.raises(ExporterError, match="no usable clips"):
        build_dataset(broken, earlier, ENCODER, progress=False)
    assert {p.relative_to(earlier): p.read_bytes() for p in earlier.rglob("*") if p.is_file()} == before
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".partial")]
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep")
    with pytest.raises(ExporterError, match="exists and is no features folder"):
        build_dataset(corpus, tmp_path / "mine", ENCODER, progress=False)
    assert (tmp_path / "mine" / "notes.txt").read_text() == "keep"


def test_a_word_at_the_end_of_a_takes_audio_is_left_out_not_the_take(tmp_path: Path) -> None:
    """Aligners and the GENEA 2020 transcripts put a last word at exactly the recording's end."""
    import json

    from exporter.dataset import training_words

    path = tmp_path / "take.json"
    path.write_text(json.dumps([{"word": "so", "start": 0.2, "end": 0.5}, {"word": "then", "start": 1.5, "end": 2.3},
                                {"word": "bye", "start": 2.3, "end": 2.5}]))
    words, note = training_words(path, 2.0)
    assert [(w.word, w.start, w.end) for w in words] == [("so", 0.2, 0.5), ("then", 1.5, 2.0)]
    assert note == "1 word(s) at or after the end of its audio (2.00 s) were left out"
    assert training_words(path, 3.0)[1] is None


def test_find_clips_says_what_it_did_not_pair(tmp_path: Path) -> None:
    """A transcript's suffix in capitals, two transcripts of a take, a transcript of no take and names that
    differ only in case: each said, none silently ignored."""
    from exporter.dataset import find_clips

    for folder, names in (("Audio", ["a.wav", "Take01.wav", "c.WAV"]), ("Motion", ["a.bvh", "take01.bvh", "c.BVH"]),
                          ("Transcripts", ["a.JSON", "c.json", "c.tsv", "typo.json"])):
        (tmp_path / folder).mkdir()
        for name in names:
            (tmp_path / folder / name).write_text("")
    clips, skipped, notes = find_clips(tmp_path)
    assert [(c.stem, c.transcript.name if c.transcript else None) for c in clips] == [("a", "a.JSON"), ("c", "c.json")]
    assert {s["stem"]: s["reason"] for s in skipped} == {
        "Take01": "no motion file ('take01' differs only in case: names are matched exactly)",
        "take01": "no audio file ('Take01' differs only in case: names are matched exactly)",
        "typo": "only a transcript (typo.json): no audio or motion file of this name"}
    assert {"stem": "c", "note": "two transcripts: c.json was read, c.tsv was not"} in notes
