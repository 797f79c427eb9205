"""One error vocabulary: library code never raises SystemExit, and each problem code has one title."""

from __future__ import annotations

import inspect
import re
from pathlib import Path

import app.errors as errors
from app.api.problems import HTTP_TITLES

REPO = Path(__file__).resolve().parents[1]


def test_no_system_exit_outside_the_command_line_entry_points() -> None:
    offenders = []
    for path in [*REPO.glob("app/**/*.py"), *REPO.glob("exporter/**/*.py")]:
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
            if re.search(r"raise SystemExit\b", line) and "raise SystemExit(main())" not in line:
                offenders.append(f"{path.relative_to(REPO)}:{number}")
    assert offenders == []


def test_each_problem_code_has_one_title() -> None:
    classes = [c for _, c in inspect.getmembers(errors, inspect.isclass) if issubclass(c, errors.GestureError)]
    titles: dict[str, set[str]] = {}
    for cls in classes:
        titles.setdefault(cls.code, set()).add(cls.title)
    for code, title in HTTP_TITLES.values():
        titles.setdefault(code, set()).add(title)
    assert {code: t for code, t in titles.items() if len(t) > 1} == {}
    codes = [c.code for c in classes if c is not errors.GestureError]
    assert len(codes) == len(set(codes)), "two error classes share a code"
