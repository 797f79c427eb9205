"""Settings as an operator meets them: every one documented in the README's table, a bad value named by its
variable in one line (no traceback), and the model store found from wherever the service is started."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

from app.settings import DEFAULT_MODEL_STORE, Settings
from tests.api.conftest import REPO


def test_every_setting_is_in_the_readme_table() -> None:
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    table = readme.split("## Settings", 1)[1].split("\n## ", 1)[0]
    documented = set(re.findall(r"`(GESTURE_[A-Z_]+)`", table))
    assert {f"GESTURE_{name.upper()}" for name in Settings.model_fields} - documented == set()


def test_a_bad_value_is_one_line_naming_the_variable(tmp_path: Path) -> None:
    env = {**os.environ, "GESTURE_WORKERS": "0", "GESTURE_PORT": "99999", "GESTURE_LOG_LEVEL": "verbose",
           "PYTHONPATH": str(REPO)}
    done = subprocess.run([sys.executable, "-m", "app"], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert done.stderr.splitlines() == [
        "GESTURE_PORT='99999': Input should be less than or equal to 65535",
        "GESTURE_LOG_LEVEL='verbose': Input should be 'debug', 'info', 'warning' or 'error'",
        "GESTURE_WORKERS='0': Input should be greater than or equal to 1"]
    assert Settings(log_level="WARNING").log_level == "warning"  # as Python's logging spells it


def test_the_checkouts_model_store_is_found_from_any_working_directory(tmp_path: Path) -> None:
    code = "from app.settings import DEFAULT_MODEL_STORE; print(DEFAULT_MODEL_STORE)"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    found = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                           timeout=60)
    assert Path(found.stdout.strip()) == DEFAULT_MODEL_STORE == REPO / "model_store"


def test_an_installed_package_looks_in_the_working_directory(tmp_path: Path, monkeypatch) -> None:  # noqa: ANN001
    """Installed into a venv, the package has no model_store beside it: the one where the service starts counts."""
    from app.settings import _beside_or_here

    monkeypatch.chdir(tmp_path)
    assert _beside_or_here("no-such-folder-beside-the-package") == tmp_path / "no-such-folder-beside-the-package"
