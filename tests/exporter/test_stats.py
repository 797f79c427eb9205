"""exporter stats: corpus motion statistics with the evaluation's own metrics."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from exporter.metrics import acceleration, jerk, speed
from exporter.stats import HUMAN, corpus_statistics
from exporter.synth import synth_corpus
from exporter.synth.speech import espeak_path


def test_speed_acceleration_and_jerk_of_a_known_motion() -> None:
    """A point on a circle of radius r at ω rad/s: speed rω, acceleration rω², jerk rω³."""
    fps, r, w = 200.0, 10.0, 2.0
    t = np.arange(2000) / fps
    p = np.stack([r * np.cos(w * t), r * np.sin(w * t), 0 * t], axis=-1)[:, None, :]
    assert speed(p, fps) == pytest.approx(r * w, rel=1e-3)
    assert acceleration(p, fps) == pytest.approx(r * w**2, rel=1e-3)
    assert jerk(p, fps) == pytest.approx(r * w**3, rel=1e-2)


def test_the_demo_corpus_moves_like_conversational_motion(tmp_path: Path) -> None:
    """The corpus the default bundle is trained on (espeak-ng speech, as .ci/run installs it)."""
    if espeak_path() is None:
        pytest.skip("espeak-ng is not installed (apt-get install espeak-ng); the corpus is made with it")
    synth_corpus(tmp_path / "corpus", minutes=2, seed=3, speech="espeak")
    table = corpus_statistics(tmp_path / "corpus")
    assert table["clips"] == 2
    for name, (low, high) in HUMAN.items():  # a little slack: two minutes of one seed
        assert 0.9 * low <= table[name]["mean"] <= 1.1 * high, (name, table[name])


def test_a_motion_file_it_cannot_use_is_an_error_naming_the_file_not_a_traceback(tmp_path: Path,
                                                                                capsys: pytest.CaptureFixture[str]) -> None:
    from exporter.__main__ import main

    one_frame = tmp_path / "one_frame.bvh"
    one_frame.write_text("HIERARCHY\nROOT Hips\n{\n\tOFFSET 0 0 0\n\tCHANNELS 3 Zrotation Xrotation Yrotation\n}\n"
                         "MOTION\nFrames: 1\nFrame Time: 0.05\n0 0 0\n")
    assert main(["stats", str(one_frame)]) == 2
    error = capsys.readouterr().err
    assert error.startswith(f"error: {one_frame}: ") and "Traceback" not in error
