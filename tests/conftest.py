"""Shared test helpers.

``run_cli(argv)`` runs ``exo-gym`` in this process (``exo_gym.cli.main``) with its standard streams captured and
returns what ``subprocess.run(..., capture_output=True, text=True)`` would (``returncode``, ``stdout``,
``stderr``): a usage or file error costs milliseconds instead of a new interpreter, the MuJoCo build and the
kernels' load (~2-3 s each). An exception that escapes ``main`` propagates and fails the test, as a traceback on
stderr would. Tests of what only a separate process shows (a kill, Ctrl-C, what ``import`` loads, the
``python -m exo_gym`` entry itself) keep ``subprocess``.
"""

from __future__ import annotations

import contextlib
import io
import os
from dataclasses import dataclass

import pytest

# MuJoCo picks its OpenGL backend when it is first imported, and test modules import mujoco before exo_gym (whose
# import sets EGL on a machine without a display): choose it here, before any test module is imported.
if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")


@dataclass
class CliResult:
    returncode: int
    stdout: str
    stderr: str


def run_cli(argv, cwd=None) -> CliResult:
    """``exo-gym *argv`` in-process (argv as strings); ``cwd``: the working folder for the call."""
    from exo_gym.cli import main

    out, err = io.StringIO(), io.StringIO()
    here = os.getcwd()
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                rc = main([str(a) for a in argv])
            except SystemExit as e:  # argparse's usage errors
                rc = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    finally:
        os.chdir(here)
    return CliResult(int(rc or 0), out.getvalue(), err.getvalue())


@pytest.fixture
def cli():
    """:func:`run_cli` as a fixture."""
    return run_cli
