"""`python -m app [serve|worker] [--host H] [--port P] [--model-store DIR]`: serve with uvicorn, or run job workers.

Flags override GESTURE_* settings. `python -m app worker` runs job items only (no HTTP);
`python -m app --write-openapi openapi/openapi.json` writes the OpenAPI document instead of serving.
"""

from __future__ import annotations

import os

# Requests run side by side on threads, each on one core; a BLAS thread pool of its own would busy-wait
# on the other cores (measured: a 10-s request took 120 ms of CPU instead of 48, and ran slower). Set
# before numpy is imported, which is when OpenBLAS reads it; an operator's own value wins.
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m app", description=__doc__.splitlines()[0])
    parser.add_argument("command", nargs="?", choices=["serve", "worker"], default="serve",
                        help="serve (HTTP, with GESTURE_JOB_WORKERS job workers) or worker (job items only)")
    parser.add_argument("--host", help="bind address (GESTURE_HOST, default 127.0.0.1)")
    parser.add_argument("--port", type=int, help="port (GESTURE_PORT, default 8000; 0 = any free port)")
    parser.add_argument("--model-store", type=Path, help="folder of bundles (GESTURE_MODEL_STORE)")
    parser.add_argument("--default-model", help="bundle used when a request names none")
    parser.add_argument("--workers", type=int, help="inference threads (GESTURE_WORKERS)")
    parser.add_argument("--job-workers", type=int, help="job worker threads (GESTURE_JOB_WORKERS)")
    parser.add_argument("--data-dir", type=Path, help="job state and results (GESTURE_DATA_DIR)")
    parser.add_argument("--log-level", help="debug, info, warning, error (GESTURE_LOG_LEVEL)")
    parser.add_argument("--write-openapi", type=Path, metavar="PATH", help="write openapi.json and exit")
    return parser.parse_args(argv)


def openapi_text() -> str:
    """The OpenAPI document as committed (stable key order, trailing newline)."""
    from app.main import create_app
    from app.settings import Settings

    return json.dumps(create_app(Settings()).openapi(), indent=2, ensure_ascii=False) + "\n"


def main(argv: list[str] | None = None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    if args.write_openapi:
        args.write_openapi.parent.mkdir(parents=True, exist_ok=True)
        args.write_openapi.write_text(openapi_text(), encoding="utf-8")
        return 0

    import uvicorn

    # The event loop shares the GIL with the inference threads; a short switch interval lets it answer
    # health checks and move bytes within a fraction of a millisecond of wanting to, instead of up to
    # 5 ms per turn (under load, liveness p99 fell from 100-120 ms at 0.5 ms to 80-90 ms at 0.1 ms).
    sys.setswitchinterval(0.0001)

    from app.api.logs import configure_logging
    from app.http_protocol import timed_http
    from app.main import create_app
    from app.settings import Settings
    from pydantic import ValidationError

    flags = {"host": args.host, "port": args.port, "model_store": args.model_store,
             "default_model": args.default_model, "workers": args.workers, "log_level": args.log_level,
             "job_workers": args.job_workers, "data_dir": args.data_dir}
    overrides: dict[str, Any] = {k: v for k, v in flags.items() if v is not None}
    try:
        settings = Settings(**overrides)
    except ValidationError as exc:  # one line per bad value, named by its variable (a flag sets the same)
        for error in exc.errors():
            name = "GESTURE_" + "_".join(str(part) for part in error["loc"][:1]).upper()
            print(f"{name}={str(error.get('input'))[:80]!r}: {error['msg']}", file=sys.stderr)
        return 2
    from app.preflight import deployment_problems, misspelt_settings

    for warning in misspelt_settings(os.environ):
        print(f"warning: {warning}", file=sys.stderr)
    problems = deployment_problems(settings, serving=args.command == "serve")
    for problem in problems:
        print(problem, file=sys.stderr)
    if problems:
        return 2
    log_config = configure_logging(settings.log_level)
    if args.command == "worker":
        from app.worker import run_worker

        return run_worker(settings)
    uvicorn.run(
        create_app(settings),
        host=settings.host,
        port=settings.port,
        log_config=log_config,
        # SIGTERM: stop accepting, let in-flight requests (streams included) finish for up to this long.
        timeout_graceful_shutdown=int(settings.shutdown_grace_seconds),
        timeout_keep_alive=max(1, round(settings.keep_alive_seconds)),
        http=timed_http(settings.header_timeout_seconds),  # closes connections whose headers never finish
        proxy_headers=False,
        server_header=False,
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
