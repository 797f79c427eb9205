"""What `python -m app` checks before it serves: the mistakes of a deployment that would otherwise start "ready"
and fail later, request by request (a data folder it cannot write, a bind address that does not resolve, a
setting's name misspelt and so ignored). Each is a line naming its variable."""

from __future__ import annotations

import difflib
import os
import socket
import tempfile
from collections.abc import Mapping

from app.settings import Settings

PREFIX = "GESTURE_"
CLIENT_VARIABLES = frozenset({"GESTURE_URL", "GESTURE_API_KEY"})  # app.client's, beside the service on a machine


def misspelt_settings(environ: Mapping[str, str]) -> list[str]:
    """Warnings for GESTURE_* variables that are no setting but one letter or two from one (GESTURE_WROKERS).

    Variables far from every setting are left alone, as are the clients' GESTURE_URL and GESTURE_API_KEY.
    """
    known = [PREFIX + name.upper() for name in Settings.model_fields]
    warnings = []
    for name in sorted(environ):
        if name.startswith(PREFIX) and name not in known and name not in CLIENT_VARIABLES:
            close = difflib.get_close_matches(name, known, n=1, cutoff=0.85)
            if close:
                warnings.append(f"{name} is not a setting and is ignored; did you mean {close[0]}?")
    return warnings


def deployment_problems(settings: Settings, *, serving: bool = True) -> list[str]:
    """Lines naming each setting that cannot work here; empty when the service can start."""
    problems = []
    # A model store that is not there is not one of them: the service serves "not ready" with the reason in its
    # log, as for a store whose bundles fail their checks (readiness is the model's state).
    problem = _writable(settings.data_dir)
    if problem:
        problems.append(f"GESTURE_DATA_DIR={str(settings.data_dir)!r}: {problem}; jobs keep their state and results "
                        "there, so give a folder this process can write")
    if serving:
        try:
            socket.getaddrinfo(settings.host, settings.port, type=socket.SOCK_STREAM)
        except (OSError, UnicodeError) as exc:
            problems.append(f"GESTURE_HOST={settings.host[:80]!r}: cannot be bound ({exc}); give an address of this "
                            "machine, like 127.0.0.1, 0.0.0.0 (every IPv4 interface) or ::")
    return problems


def _writable(folder: os.PathLike[str]) -> str | None:
    """Why ``folder`` cannot hold files (created if missing), or None."""
    try:
        os.makedirs(folder, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".write-check-"):
            return None
    except OSError as exc:
        return f"cannot be written ({exc.strerror or exc})"
