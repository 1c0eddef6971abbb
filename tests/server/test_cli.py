"""``canonnav serve``'s two entry points for the front door: ``build_parser(parser)`` and ``run(args)``."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from canonnav.runtime import CliError
from canonnav.server import app, cli
from canonnav.server.settings import Settings


def parse(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="canonnav serve")
    assert cli.build_parser(parser) is parser
    return parser.parse_args(list(argv))


@pytest.fixture
def served(monkeypatch: pytest.MonkeyPatch) -> list[Settings]:
    """Replace uvicorn: record the Settings ``run`` serves with, exit status 0."""
    seen: list[Settings] = []

    def fake_serve(settings: Settings) -> int:
        seen.append(settings)
        return 0

    monkeypatch.setattr(app, "serve", fake_serve)
    return seen


def test_defaults_leave_every_setting_to_the_environment(served: list[Settings],
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    args = parse()
    assert (args.model, args.host, args.port, args.threads, args.max_concurrency, args.max_queue) == (None,) * 6
    monkeypatch.setenv("CANONNAV_PORT", "9100")
    monkeypatch.setenv("CANONNAV_MAX_QUEUE", "3")
    monkeypatch.setenv("CANONNAV_LOG_LEVEL", "warning")
    assert cli.run(args) == 0
    s = served[-1]
    assert (s.port, s.max_queue, s.host, s.log_level, s.model_dir) == (9100, 3, "127.0.0.1", "warning", None)


def test_flags_win_over_the_environment(served: list[Settings], monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CANONNAV_PORT", "9100")
    monkeypatch.setenv("CANONNAV_HOST", "10.0.0.5")
    monkeypatch.setenv("CANONNAV_LOG_LEVEL", "error")
    args = parse("--model", "models/x", "--host", "0.0.0.0", "--port", "0", "--threads", "3",
                 "--max-concurrency", "2", "--max-queue", "0", "-vv")
    assert cli.run(args) == 0
    s = served[-1]
    assert (s.model_dir, s.host, s.port, s.threads) == (Path("models/x"), "0.0.0.0", 0, 3)
    assert (s.max_concurrency, s.max_queue, s.log_level) == (2, 0, "debug")
    cli.run(parse("-v"))
    assert served[-1].log_level == "info"


@pytest.mark.parametrize("argv", [["--port", "-1"], ["--max-concurrency", "0"], ["--threads", "two"],
                                  ["--max-queue", "-3"], ["--no-such-flag"]])
def test_bad_flags_are_usage_errors(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exited:
        parse(*argv)
    assert exited.value.code == 2 and "canonnav serve: error:" in capsys.readouterr().err


def test_a_setting_out_of_range_is_one_cli_error(served: list[Settings], monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CANONNAV_MAX_QUEUE", "-1")
    with pytest.raises(CliError) as caught:
        cli.run(parse())
    message = str(caught.value)
    assert "CANONNAV_MAX_QUEUE" in message and "-1" in message and "\n" not in message
    assert not served
    with pytest.raises(CliError, match="CANONNAV_MAX_CONCURRENCY"):
        cli.run(parse("--max-concurrency", "65"))  # over the limit of 64
