"""The README says nothing dead: every ``canonnav`` command in it parses with today's flags, every relative link
points at a file, and the blocks marked ``<!-- readme-test: run -->`` run as written (in a folder that has the
examples)."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
RUN_MARK = "<!-- readme-test: run -->"


def blocks(text: str) -> list[tuple[str, str, bool]]:
    """(language, body, marked to run) of every fenced block."""
    found = []
    for m in re.finditer(r"(?P<mark><!-- readme-test: run -->\n)?```(?P<lang>\w*)[^\n]*\n(?P<body>.*?)```", text,
                         re.S):
        found.append((m["lang"], m["body"], m["mark"] is not None))
    return found


def shell_commands(body: str) -> list[list[str]]:
    """The simple commands of a bash block: continuation lines joined, comments dropped, split at && ; |."""
    joined = re.sub(r"\\\n\s*", " ", body)
    out = []
    for line in joined.splitlines():
        words = shlex.split(line, comments=True)
        command: list[str] = []
        for w in [*words, "&&"]:
            if w in ("&&", ";", "|", "||"):
                if command:
                    out.append(command)
                command = []
            else:
                command.append(w)
    return out


def canonnav_commands() -> list[list[str]]:
    cmds = []
    for lang, body, _ in blocks(README.read_text()):
        if lang in ("bash", "sh", "console"):
            cmds += [c[1:] for c in shell_commands(body) if c and c[0] == "canonnav"]
    return cmds


def test_the_readme_is_short_and_has_the_two_commands() -> None:
    text = README.read_text()
    assert len(text.splitlines()) <= 350
    ci = (ROOT / ".ci" / "run").read_text()
    test_command = 'pip install -e ".[export,server,train,sim,cluster,ros,test]" && python -m pytest -q'
    assert test_command in text and "pip install -q -e \".[export,server,train,sim,cluster,ros,test]\" && python -m " \
                                      "pytest -q" in ci
    assert "pip install . && canonnav plan --image examples/outdoor_path.png" in text


@pytest.mark.parametrize("argv", canonnav_commands(), ids=lambda a: " ".join(a)[:60])
def test_every_canonnav_command_in_the_readme_parses(argv: list[str]) -> None:
    from canonnav.cli.main import COMMANDS
    from canonnav.runtime.argtypes import new_parser

    if argv[:1] in (["--version"], ["--help"]):
        return
    assert argv and argv[0] in COMMANDS, f"no command {argv[:1]}"
    cmd = COMMANDS[argv[0]]
    if cmd.missing():
        pytest.skip(f"the {cmd.extra} extra is not installed")
    parser = cmd.load().build_parser(new_parser(f"canonnav {argv[0]}", cmd.help))
    try:
        parser.parse_args(argv[1:])
    except SystemExit as exc:
        pytest.fail(f"canonnav {' '.join(argv)} does not parse (exit {exc.code})")


def test_every_relative_link_of_the_readme_and_the_docs_exists() -> None:
    for page in [README, *sorted((ROOT / "docs").glob("*.md")), ROOT / "models" / "default" / "README.md"]:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text()):
            if "://" not in target:
                assert (page.parent / target).exists(), f"{page.relative_to(ROOT)} links to a missing {target}"


def test_the_marked_blocks_run(tmp_path: Path) -> None:
    (tmp_path / "examples").symlink_to(ROOT / "examples")
    ran = 0
    for lang, body, marked in blocks(README.read_text()):
        if not marked:
            continue
        if lang == "python":
            proc = subprocess.run([sys.executable, "-c", body], cwd=tmp_path, capture_output=True, text=True,
                                  timeout=300)
        else:
            path = f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"  # this venv's canonnav
            proc = subprocess.run(["bash", "-euo", "pipefail", "-c", body], cwd=tmp_path, capture_output=True,
                                  text=True, timeout=300, env={**os.environ, "PATH": path})
        assert proc.returncode == 0, f"README block failed:\n{body}\n{proc.stderr[-2000:]}"
        ran += 1
    assert ran >= 2  # the Python quick start and the command-line quick start
