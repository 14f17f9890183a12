"""Tables printed in the docs reproduce: a code block preceded by ``<!-- reproduce: exo-gym ARGS -->`` is what
``exo-gym ARGS`` prints (every line of the block, in order, in the command's output). The command runs in-process
with ``--out`` sent to a temporary folder. Slow: each block reruns its command (the demo's table: ~1 min)."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from conftest import run_cli

ROOT = Path(__file__).resolve().parents[1]
MARK = re.compile(r"<!-- reproduce: (?P<cmd>exo-gym [^>]*?) -->\s*\n```[^\n]*\n(?P<block>.*?)\n```", re.S)


def marked_blocks() -> list[tuple[str, str, str]]:
    """(file, command, block) of every marked block in README.md and docs/."""
    out = []
    for p in [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]:
        for m in MARK.finditer(p.read_text()):
            out.append((p.relative_to(ROOT).as_posix(), m["cmd"], m["block"]))
    return out


BLOCKS = marked_blocks()


def test_the_headline_table_is_marked():
    """The README's demo table is one of them (so this check cannot silently cover nothing)."""
    assert any(f == "README.md" and cmd.startswith("exo-gym evaluate") for f, cmd, _ in BLOCKS), BLOCKS


def _argv(cmd: str, out: Path) -> list[str]:
    argv = shlex.split(cmd)[1:]
    if "--out" in argv:
        argv[argv.index("--out") + 1] = str(out)
    else:
        argv += ["--out", str(out)]
    return argv + (["--no-progress"] if argv[0] in ("evaluate", "sweep", "experiment") else [])


@pytest.mark.slow
@pytest.mark.parametrize("where,cmd,block", BLOCKS, ids=[f"{f}:{c}" for f, c, _ in BLOCKS])
def test_a_printed_table_is_what_its_command_prints(where, cmd, block, tmp_path):
    r = run_cli(_argv(cmd, tmp_path / "out"), cwd=ROOT)
    assert r.returncode == 0, r.stderr
    printed = [ln.rstrip() for ln in r.stdout.splitlines()]
    it = iter(printed)
    for line in block.splitlines():  # each line of the block, in order (the output may hold more)
        want = line.rstrip()
        assert any(got == want for got in it), f"{where}: `{cmd}` no longer prints\n{want}\n--- it printed:\n{r.stdout}"
