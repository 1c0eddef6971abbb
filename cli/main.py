"""``canonnav <command> ...``: one front door for the subcommands every package contributes.

Each command is a ``module[:object]`` with ``build_parser(parser)`` and ``run(args) -> int``; it is imported
only when it runs, after checking that its extra's packages are installed, so a lean install (numpy +
onnxruntime + OpenCV) answers ``canonnav export`` with one line naming the extra, not a traceback.

User errors (bad camera values, unreadable files, a broken model directory, a missing extra) exit with
status 2 and one ``canonnav: error: ...`` line on stderr. Warnings (an untrained model, a camera below the
model's height range) are logged once per command as ``canonnav: warning: ...`` (``canonnav plan``'s summary
lists its own instead).

``--help`` is plain text: the descriptions are the ``Command`` entries' own, never a docstring (which may hold
reStructuredText), and no parser takes abbreviated options (``--pitch`` is not ``--pitch-deg``).
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import logging
import sys
import warnings
from dataclasses import dataclass

from canonnav.runtime import CliError, InputError, ModelError, __version__
from canonnav.runtime.argtypes import new_parser

__all__ = ["COMMANDS", "Command", "export_main", "main"]

PROG = "canonnav"
log = logging.getLogger("canonnav")

_EXPORT = ("torch", "onnx", "onnxscript", "transformers", "peft", "safetensors")
_TRAIN = ("torch", "transformers", "peft", "safetensors", "scipy", "tqdm")
_SIM = ("mujoco", "matplotlib", "scipy", "tqdm")
_SERVER = ("fastapi", "fastapi_offline", "uvicorn", "pydantic", "pydantic_settings", "prometheus_client", "multipart",
           "httpx")


def _installed(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


@dataclass(frozen=True)
class Command:
    """A subcommand: where it lives, the extra that installs what it needs, and its help.

    Args:
        target: ``module`` or ``module:object``; the object (or module) has ``build_parser`` and ``run``.
        help: the line ``canonnav --help`` shows.
        extra: the optional dependency group it needs (None: the base install).
        needs: top-level modules that extra provides, checked before the command is imported.
        description: plain text atop ``canonnav <command> --help`` (default: ``help``).
    """

    target: str
    help: str
    extra: str | None = None
    needs: tuple[str, ...] = ()
    description: str | None = None

    def missing(self) -> list[str]:
        """The modules of ``needs`` that are not installed (or cannot be found)."""
        return [name for name in self.needs if not _installed(name)]

    def load(self):  # -> an object with build_parser(parser) and run(args)
        module_name, _, attr = self.target.partition(":")
        module = importlib.import_module(module_name)
        return getattr(module, attr) if attr else module


PLAN_HELP = """Plan a path from one image and its camera, and print a short summary.

The camera comes from --camera FILE.json (as in examples/) and/or flags, which override the file; give the
intrinsics as --fx --fy --cx --cy or as --hfov DEG. --json prints the whole plan as JSON instead of the
summary (--json OUT writes it to a file); --viz OUT.png draws your frame with the plan projected back into
it, beside the canonical view the model plans in.

examples:
  canonnav plan --image examples/outdoor_path.png --camera examples/outdoor_path.json --viz plan.png
  canonnav plan --image frame.png --hfov 80 --pitch-deg 12 --height 0.6 --goal 8 0.5 --json plan.json"""
SERVE_HELP = """Run the HTTP planning service (FastAPI + uvicorn, the server extra; no torch).

Settings not given as flags come from CANONNAV_* environment variables (flags win); docs/server.md lists
every one. A model that cannot be loaded, a setting out of range or an address that cannot be bound exits
with status 2 and one error line; Ctrl-C and SIGTERM shut down gracefully."""

COMMANDS: dict[str, Command] = {
    "plan": Command("canonnav.runtime.cli:plan", "plan a path from one image and print a summary (--json: all of it)",
                    description=PLAN_HELP),
    "info": Command("canonnav.runtime.cli:info", "print the model manifest summary as JSON"),
    "bench": Command("canonnav.runtime.cli:bench", "per-stage latency percentiles over repeated plans",
                     description="Per-stage latency percentiles over repeated plans, on --image with its camera "
                                 "(flags as for plan)\nor on a synthetic 640x480 frame."),
    "serve": Command("canonnav.server.cli", "run the HTTP planning service", "server", _SERVER,
                     description=SERVE_HELP),
    "export": Command("canonnav.export.cli", "export a model directory (torch)", "export", _EXPORT),
    "optimize": Command("canonnav.export.optimize", "add the fused sampler graph / INT8 to a model directory, "
                        "gated against fp32", "export", _EXPORT),
    "fuse": Command("canonnav.export.fused", "add planner.onnx, the whole plan in one ONNX graph (for other "
                    "languages), to a model directory", "export", _EXPORT),
    "export-bench": Command("canonnav.export.bench", "onnxruntime vs torch eager plan latency, side by side",
                            "export", _EXPORT),
    "train": Command("canonnav.training.cli", "train a network on a canonnav dataset", "train", _TRAIN),
    "refit-traversability": Command("canonnav.training.refit", "retrain a model's traversability head on the "
                                    "paths it judges (candidates, probes)", "train", _TRAIN),
    # Data tools of the training package that need no torch: the sim extra (or the train extra) has them.
    "labels": Command("canonnav.training.labels_cli", "compute pseudo-labels of a dataset", "sim",
                      ("scipy", "tqdm")),
    "validate": Command("canonnav.training.validate", "report every bad sample of a dataset"),
    "labels-picture": Command("canonnav.training.picture", "draw a sample's pseudo-labels", "sim", ("scipy",)),
    "evaluate": Command("canonnav.training.evaluate", "open-loop accuracy of a model on a dataset", "sim",
                        ("tqdm",)),
    "replay": Command("canonnav.ros.replay", "plan on a recorded ROS bag (ROS 1 or 2, no ROS install) and write "
                      "the plans as a bag and a video", "ros", ("rosbags", "scipy", "tqdm")),
    "sim": Command("canonnav.sim.cli", "simulator: generate demonstrations, closed-loop benchmark", "sim", _SIM),
}


def extra_hint(command: str, extra: str, missing: list[str]) -> str:
    """The one line a missing extra gets."""
    return (f"{PROG} {command} needs the {extra} extra (missing: {', '.join(missing)}): "
            f"pip install '.[{extra}]' from a clone of canonnav-edge")


def _top_parser() -> argparse.ArgumentParser:
    parser = new_parser(PROG, "canonnav <command> ...: plan paths from one camera image with a CanonNav model, "
                              "and the tools\naround it (each command's --help says more).")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, cmd in COMMANDS.items():
        sub.add_parser(name, help=cmd.help + (f" (the {cmd.extra} extra)" if cmd.extra else ""), add_help=False,
                       allow_abbrev=False)
    return parser


class _CliFormatter(logging.Formatter):
    """``canonnav: warning: ...`` for warnings and errors; ``INFO canonnav.x: ...`` below."""

    def format(self, record: logging.LogRecord) -> str:
        if record.levelno >= logging.WARNING:
            return f"{PROG}: {record.levelname.lower()}: {record.getMessage()}"
        return f"{record.levelname} {record.name}: {record.getMessage()}"


def _log_warning(message, category, filename, lineno, file=None, line=None) -> None:  # noqa: ANN001
    """``warnings.showwarning`` for the CLI: a warning is a log record, not a source-path line."""
    origin = getattr(category, "__module__", "")
    name = "canonnav" if origin.startswith("canonnav") else "py.warnings"
    text = str(message) if name == "canonnav" else f"{category.__name__}: {message} ({filename}:{lineno})"
    logging.getLogger(name).warning(text)


def _setup_logging(level: int) -> None:
    """One stderr handler; the project's loggers at ``level``, everyone else's at WARNING."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_CliFormatter())
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(logging.WARNING)
    log.setLevel(level)
    warnings.showwarning = _log_warning


def _run(name: str, argv: list[str]) -> int:
    cmd = COMMANDS[name]
    missing = cmd.missing()
    if missing:
        raise CliError(extra_hint(name, cmd.extra or "base", missing))
    try:
        target = cmd.load()
    except ImportError as exc:  # installed but broken, or an import the extra's list does not name
        raise CliError(extra_hint(name, cmd.extra or "base", [exc.name or str(exc)])) from None
    parser = target.build_parser(new_parser(f"{PROG} {name}", cmd.description or cmd.help))
    args = parser.parse_args(argv)
    verbose = getattr(args, "verbose", 0)
    # plan / info / bench print JSON or a table (-v: info, -vv: debug); the extras' commands log progress.
    base = logging.WARNING if cmd.extra is None else logging.INFO
    _setup_logging(min(base, (logging.WARNING, logging.INFO, logging.DEBUG)[min(verbose, 2)]))
    return int(target.run(args))


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``canonnav`` console script; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        if not argv or argv[0] not in COMMANDS:
            _top_parser().parse_args(argv)  # --help, --version, or a usage error naming the choices
            return 2
        return _run(argv[0], argv[1:])
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2, message already printed)
        return exc.code if isinstance(exc.code, int) else 2
    except (CliError, InputError, ValueError, ModelError, OSError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2


def export_main(argv: list[str] | None = None) -> int:
    """The ``canonnav-export`` console script: ``canonnav export ...``, or ``canonnav export-bench ...`` for
    ``canonnav-export bench ...``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    return main(["export-bench", *argv[1:]] if argv[:1] == ["bench"] else ["export", *argv])


if __name__ == "__main__":
    sys.exit(main())
