"""Settings as an operator meets them: every one documented in the README's table, a bad value named by its
variable in one line (no traceback), and the model store found from wherever the service is started."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from pydantic import ValidationError

from app.preflight import misspelt_settings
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


def test_a_deployment_that_cannot_work_stops_at_start_naming_each_variable(tmp_path: Path) -> None:
    """Each of these once started "ready" and then failed request by request (a 503 on every job call)."""
    blocked = tmp_path / "file"
    blocked.write_text("")
    env = {**os.environ, "PYTHONPATH": str(REPO), "GESTURE_DATA_DIR": str(blocked / "var"),
           "GESTURE_HOST": "999.1.1.1", "GESTURE_WROKERS": "3"}
    done = subprocess.run([sys.executable, "-m", "app"], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    lines = done.stderr.splitlines()
    assert lines[0] == "warning: GESTURE_WROKERS is not a setting and is ignored; did you mean GESTURE_WORKERS?"
    assert lines[1].startswith(f"GESTURE_DATA_DIR={str(blocked / 'var')!r}: cannot be written")
    assert lines[2].startswith("GESTURE_HOST='999.1.1.1': cannot be bound") and len(lines) == 3


@pytest.mark.parametrize(("name", "value", "fragment"), [
    ("jobs_url", "http://jobs.example", "the job store is sqlite:///PATH or redis://HOST:PORT/DB"),
    ("cors_origins", "https://app.example/", "'https://app.example/' is not an origin"),
    ("cors_origins", "app.example", "'app.example' is not an origin: write scheme://host[:port]"),
])
def test_settings_that_could_never_work_are_refused(name: str, value: str, fragment: str) -> None:
    with pytest.raises(ValidationError, match=re.escape(fragment)):
        Settings(**{name: value})


def test_settings_that_work_are_kept() -> None:
    origins = ["https://app.example", "http://localhost:5173", "http://[::1]:8080", "null", "*"]
    assert Settings(cors_origins=",".join(origins)).cors_origins == origins
    for url in ("redis://cache:6379/0", "rediss://cache:6380/1", "sqlite:///var/jobs.sqlite3"):
        assert Settings(jobs_url=url).jobs_url == url
    assert Settings(jobs_url="").jobs_url is None
    assert misspelt_settings({"GESTURE_URL": "http://x", "GESTURE_API_KEY": "k", "GESTURE_WORKERS": "2"}) == []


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
