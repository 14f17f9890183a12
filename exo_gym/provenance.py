"""Provenance for every summary: the command, the package versions, the git commit, the date.

Versions come from the installed distributions' metadata (``importlib.metadata``): nothing heavy is imported.
"""

from __future__ import annotations

import datetime as _dt
import platform
import subprocess
import sys
from pathlib import Path

PACKAGES = ("exo_gym", "mujoco", "gymnasium", "numpy", "scipy", "stable-baselines3", "torch", "optuna", "rerun-sdk")


def versions() -> dict[str, str]:
    from importlib import metadata

    out = {"python": platform.python_version()}
    for p in PACKAGES:
        try:
            out[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            continue
    return out


def git_commit() -> str | None:
    """The checkout's commit (``+dirty`` with uncommitted changes), or None outside a git checkout."""
    root = Path(__file__).resolve().parents[1]
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5)
        if head.returncode != 0:
            return None
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"], capture_output=True, text=True, timeout=5
        )
        return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return None


def command_line() -> str:
    """The command as the user typed it (``exo-gym`` and its arguments)."""
    return " ".join(["exo-gym", *sys.argv[1:]]) if Path(sys.argv[0]).name in ("exo-gym", "__main__.py") else " ".join(sys.argv)


def provenance_md(command: str | None = None, **facts) -> list[str]:
    """Markdown lines: command, facts (e.g. seeds, episodes), versions, commit, date (UTC)."""
    lines = ["## Provenance", "", f"- command: `{command or command_line()}`"]
    lines += [f"- {k}: {v}" for k, v in facts.items()]
    lines.append("- versions: " + ", ".join(f"{k} {v}" for k, v in versions().items()))
    lines.append(f"- git commit: {git_commit() or 'none (not a git checkout)'}")
    lines.append(f"- date: {_dt.datetime.now(_dt.UTC).isoformat(timespec='seconds')}")
    return lines + [""]
