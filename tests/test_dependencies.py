"""The installed web stack is at or above the floors that exclude known vulnerable releases."""

from __future__ import annotations

import re
import tomllib
from importlib.metadata import version
from pathlib import Path

import pytest

FLOORS = {"python-multipart": (0, 0, 30), "starlette": (1, 3, 1), "h11": (0, 16, 0)}
PYPROJECT = Path(__file__).resolve().parents[1] / "pyproject.toml"


def _tuple(text: str) -> tuple[int, ...]:
    return tuple(int(part) for part in re.findall(r"\d+", text)[:3])


@pytest.mark.parametrize(("package", "floor"), FLOORS.items())
def test_dependency_floor_is_declared_and_installed(package: str, floor: tuple[int, ...]) -> None:
    declared = tomllib.loads(PYPROJECT.read_text())["project"]["dependencies"]
    [spec] = [d for d in declared if re.match(rf"{package}\b", d)]
    assert _tuple(spec.split(">=")[1]) >= floor, spec
    assert _tuple(version(package)) >= floor, f"{package} {version(package)} is below {floor}"
