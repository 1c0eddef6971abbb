"""``canonnav serve``: run the HTTP planning service (FastAPI + uvicorn, the server extra; no torch).

    canonnav serve [--model DIR] [--host 127.0.0.1] [--port 8000] [--threads N] [--max-concurrency K]
                   [--max-queue Q] [--no-token] [-v]

Settings not given as flags come from CANONNAV_* environment variables (flags win); docs/server.md lists
every one. A model directory that is missing or corrupted, an unavailable execution provider, a setting out
of range or an address that cannot be bound (port in use) exits with status 2 and one ``canonnav: error: ...``
line; a flag out of range is an argparse usage error (the usage, then the error; status 2). Ctrl-C and SIGTERM
shut down gracefully (status 0).
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from canonnav.runtime import CliError
from canonnav.runtime.argtypes import at_least

__all__ = ["build_parser", "run"]

SERVER_HINT = "canonnav serve needs the server extra: pip install '.[server]' from a clone of canonnav-edge"
FLAG_SETTINGS = {"model": "model_dir", "host": "host", "port": "port", "threads": "threads",
                 "max_concurrency": "max_concurrency", "max_queue": "max_queue", "no_token": "allow_no_token"}
"""argparse destination -> Settings field."""
LOG_LEVELS = ("info", "debug")  # -v, -vv


def build_parser(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add ``serve``'s flags to ``parser`` (every flag defaults to None: the setting's environment variable)."""
    if parser.description is None:
        parser.description = __doc__
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument("--model", type=Path, default=None, metavar="DIR",
                        help="model directory (default: the embedded model; CANONNAV_MODEL_DIR)")
    parser.add_argument("--threads", type=at_least(1), default=None, metavar="N",
                        help="onnxruntime intra-op threads per session (CANONNAV_THREADS)")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="-v: log level info (the default; overrides a quieter CANONNAV_LOG_LEVEL), "
                             "-vv: debug")
    parser.add_argument("--host", default=None, help="bind address (default 127.0.0.1; CANONNAV_HOST)")
    parser.add_argument("--port", type=at_least(0), default=None,
                        help="TCP port (default 8000, 0: any free port; CANONNAV_PORT)")
    parser.add_argument("--max-concurrency", dest="max_concurrency", type=at_least(1), default=None, metavar="K",
                        help="plans running at once (default 1; CANONNAV_MAX_CONCURRENCY)")
    parser.add_argument("--max-queue", dest="max_queue", type=at_least(0), default=None, metavar="Q",
                        help="requests waiting for a plan slot before 503 (default 8; CANONNAV_MAX_QUEUE)")
    parser.add_argument("--no-token", dest="no_token", action="store_const", const=True, default=None,
                        help="serve a non-loopback --host without CANONNAV_API_TOKEN (refused otherwise; "
                             "CANONNAV_ALLOW_NO_TOKEN)")
    return parser


def run(args: argparse.Namespace) -> int:
    """Build the Settings (flags over CANONNAV_* variables) and serve until interrupted; the exit status.

    Raises CliError for a missing server extra or a setting out of range; returns 2 for a model that
    cannot be loaded or an address that cannot be bound (``serve`` prints the one line).
    """
    try:
        from pydantic import ValidationError

        from .app import serve
        from .settings import Settings
    except ImportError as exc:
        raise CliError(f"{SERVER_HINT} (missing: {exc.name or exc})") from None
    flags = {field: getattr(args, dest, None) for dest, field in FLAG_SETTINGS.items()}
    if getattr(args, "verbose", 0):
        flags["log_level"] = LOG_LEVELS[min(args.verbose, len(LOG_LEVELS)) - 1]
    try:
        settings = Settings(**{k: v for k, v in flags.items() if v is not None})
    except ValidationError as exc:
        err = exc.errors()[0]
        name = ".".join(str(p) for p in err.get("loc", ())) or "settings"
        got = "" if name == "api_token" else f" (got {err.get('input')!r})"  # never echo a secret
        raise CliError(f"setting {name} (CANONNAV_{name.upper()}): {err.get('msg')}{got}") from None
    logging.basicConfig(format="%(levelname)s %(name)s: %(message)s")  # a no-op under the canonnav front door
    return serve(settings)
