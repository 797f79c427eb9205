"""docs/robot_figures.py draws the retargeting figures the README shows, and they are committed."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
plt = pytest.importorskip("matplotlib.pyplot")


def test_the_figure_script_draws_one_picture_per_robot(tmp_path: Path) -> None:
    done = subprocess.run([sys.executable, str(REPO / "docs" / "robot_figures.py"), "--out", str(tmp_path / "new")],
                          capture_output=True, text=True, cwd=REPO, env={"PYTHONPATH": str(REPO), "PATH": ""})
    assert done.returncode == 0, done.stderr
    for robot in ("nao", "pepper"):
        image = plt.imread(tmp_path / "new" / f"robot-{robot}.png")  # a folder it made
        assert image.shape[0] > 300 and image.shape[1] > 600
        assert image[..., :3].std() > 0.05  # lines drawn, not a blank canvas
        assert (REPO / "docs" / f"robot-{robot}.png").is_file()  # the README's copy
