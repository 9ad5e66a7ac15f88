"""The README's commands: every `wmnav-plan` line parses with the current CLI, and the first
set-up command (an episode on the embedded defaults) runs to a successful stop."""

from __future__ import annotations

import json
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from wmnav_plan.cli.main import build_parser

README = Path(__file__).resolve().parents[1] / "README.md"


def bash_blocks(text: str) -> list[list[str]]:
    """The lines of every ```bash block, in order."""
    return [b.strip("\n").splitlines() for b in re.findall(r"```bash\n(.*?)```", text, flags=re.S)]


def wmnav_commands(line: str) -> list[list[str]]:
    """The argument lists after `wmnav-plan` of every command in a shell line (joined by &&,
    trailing comments dropped)."""
    out = []
    words = shlex.split(line, comments=True)
    cmd: list[str] = []
    for w in words + ["&&"]:
        if w in ("&&", "||", ";", "|"):
            if cmd and cmd[0] == "wmnav-plan":
                out.append(cmd[1:])
            cmd = []
        else:
            cmd.append(w)
    return out


def readme_commands() -> list[list[str]]:
    return [c for block in bash_blocks(README.read_text()) for line in block for c in wmnav_commands(line)]


def test_the_readme_has_the_two_set_up_commands_first():
    blocks = bash_blocks(README.read_text())
    assert "pip install -e ." in blocks[0][0] and "wmnav-plan run" in blocks[0][0]
    assert "pip install" in blocks[1][0] and "pytest" in blocks[1][0]


def test_every_readme_command_parses():
    cmds = readme_commands()
    assert len(cmds) >= 20  # the usage, eval and deployment examples
    parser = build_parser()
    for args in cmds:
        try:
            ns = parser.parse_args(args)
        except SystemExit as e:  # argparse exits on an unknown option or a bad value
            pytest.fail(f"README command does not parse: wmnav-plan {' '.join(args)} (exit {e.code})")
        assert ns.command == args[0]


@pytest.mark.slow
def test_the_first_readme_command_reaches_the_goal(tmp_path):
    """The first set-up command, as written (its --out moved to a temporary directory): the
    episode on the embedded defaults ends in a successful stop. The wave-3 regression (the
    README's demo failing) would have been caught here."""
    first = wmnav_commands(bash_blocks(README.read_text())[0][0])[0]
    assert first[0] == "run" and "--out" in first
    args = list(first)
    args[args.index("--out") + 1] = str(tmp_path / "demo")
    proc = subprocess.run([sys.executable, "-m", "wmnav_plan.cli.main", *args], capture_output=True, text=True,
                          timeout=1200)
    assert proc.returncode == 0, proc.stderr[-2000:]
    meta = json.loads((tmp_path / "demo" / "meta.json").read_text())
    m = meta["metrics"]
    assert m["success"] and m["stopped"] and m["distance_to_goal"] < 1.0, m
    assert m["error"] == "" and m["collisions"] == 0, m
    assert "success:" in proc.stdout
