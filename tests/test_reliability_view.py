"""Issue 30 (Reliability III) for `exo-gym view`: no server outlives the CLI, and bad outputs are one-line errors.

The server tests run the real CLI in a subprocess (a signal is what only a separate process shows), on free
ports (`--port` / `--web-port`), with a 0.1 s episode; the error cases run in-process (`run_cli`).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import run_cli

SHORT = ["--env-kwargs", "task_kwargs={duration_s: 0.1}"]
HEADLESS_VARS = ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _listening(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


def _children(pid: int) -> list[int]:
    """Processes whose parent is ``pid`` (from /proc, no psutil)."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d.name))
    return out


def _alive(pid: int) -> bool:
    """``pid`` exists and is not a zombie (a zombie holds no ports; PID 1 of a container may never reap it)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _serve(argv: list[str], tmp_path: Path):
    port, web = _free_port(), _free_port()
    while web == port:
        web = _free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "exo_gym", "view", *argv, "--port", str(port), "--web-port", str(web)],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    deadline = time.monotonic() + 12
    while not (_listening(port) and _listening(web)):
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"the server never listened on {port} / {web}:\n{proc.communicate()[0]}")
        time.sleep(0.1)
    return proc, port, web


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("sig", ["SIGTERM", "SIGINT", "SIGHUP", "SIGKILL"])
def test_serve_ends_with_its_parent_on_every_signal(tmp_path, sig):
    proc, port, web = _serve(["--serve", *SHORT], tmp_path)
    kids = _children(proc.pid)
    assert kids, "the server runs as a child process"
    proc.send_signal(getattr(signal, sig))
    try:
        proc.wait(8)
    finally:
        if proc.poll() is None:
            proc.kill()
    deadline = time.monotonic() + 5
    while (_listening(port) or _listening(web) or any(_alive(k) for k in kids)) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _listening(port) and not _listening(web), f"{sig}: a port is still listening"
    assert not [k for k in kids if _alive(k)], f"{sig}: the viewer child outlived the CLI"
    out = proc.stdout.read()
    assert "Traceback" not in out
    if sig != "SIGKILL":
        assert proc.returncode == 128 + getattr(signal, sig), out
        assert f"stopped by {sig}" in out


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_open_serve_serves_a_saved_recording_and_stops_with_the_cli(tmp_path):
    p = run_cli(["view", *SHORT, "--save", str(tmp_path / "a.rrd")])
    assert p.returncode == 0, p.stderr
    proc, port, web = _serve(["--open", "a.rrd", "--serve"], tmp_path)
    kids = _children(proc.pid)
    proc.terminate()
    proc.wait(8)
    deadline = time.monotonic() + 5
    while (_listening(port) or any(_alive(k) for k in kids)) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _listening(port) and not _listening(web) and not [k for k in kids if _alive(k)]


@pytest.fixture
def no_rollout(monkeypatch):
    """Fail if a rollout runs: the errors below must come before any."""

    def boom(*a, **k):
        raise AssertionError("a rollout ran before the output was checked")

    monkeypatch.setattr("exo_gym.rollout.rollout", boom)


@pytest.mark.parametrize("rel", ["afile/x.rrd", "afile/sub/x.rrd"])
def test_save_under_a_regular_file_is_refused_before_the_rollouts(tmp_path, no_rollout, rel):
    (tmp_path / "afile").write_text("")
    p = run_cli(["view", *SHORT, "--save", str(tmp_path / rel)])
    assert p.returncode == 2, p.stderr
    assert "is a file, not a folder" in p.stderr and "save=" in p.stderr and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1


def test_save_into_a_missing_folder_makes_it(tmp_path):
    rrd = tmp_path / "missing" / "sub" / "x.rrd"
    p = run_cli(["view", *SHORT, "--save", str(rrd)])
    assert p.returncode == 0, p.stderr
    assert rrd.read_bytes()[:4] == b"RRF2"


def test_serve_default_recording_under_a_file_is_refused_before_the_rollouts(tmp_path, no_rollout):
    (tmp_path / "runs").mkdir()
    (tmp_path / "runs" / "view").write_text("")  # --serve writes runs/view/latest.rrd
    p = run_cli(["view", *SHORT, "--serve"], cwd=tmp_path)
    assert p.returncode == 2 and "save='runs/view/latest.rrd'" in p.stderr and "is a file" in p.stderr, p.stderr


def test_serve_ports_are_checked_before_the_rollouts(tmp_path, no_rollout):
    p = run_cli(["view", *SHORT, "--serve", "--port", "70000"], cwd=tmp_path)
    assert p.returncode == 2 and "port=70000" in p.stderr, p.stderr
    p = run_cli(["view", *SHORT, "--serve", "--port", "9090", "--web-port", "9090"], cwd=tmp_path)
    assert p.returncode == 2 and "must differ" in p.stderr, p.stderr
    with socket.socket() as busy:  # a port another server holds
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        p = run_cli(["view", *SHORT, "--serve", "--port", str(port), "--web-port", str(_free_port())], cwd=tmp_path)
    assert p.returncode == 2 and f"port={port} cannot be used" in p.stderr and "--port" in p.stderr, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize(
    "flags, words",
    [
        (["--port", "0"], "port=0"),
        (["--port", "-5"], "port=-5"),
        (["--web-port", "0"], "web_port=0"),
        (["--web-port", "65536"], "web_port=65536"),
        (["--web-port", "abc"], "invalid int value"),
    ],
    ids=str,
)
def test_bad_ports_are_one_line_errors_before_the_rollouts(tmp_path, no_rollout, flags, words):
    p = run_cli(["view", *SHORT, "--serve", *flags], cwd=tmp_path)
    assert p.returncode == 2 and words in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr


def test_spawn_finds_the_viewer_beside_the_interpreter_when_not_on_path(tmp_path, monkeypatch):
    import rerun

    got = {}
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    monkeypatch.setenv("DISPLAY", ":99")  # a display is claimed; the viewer itself is not started
    monkeypatch.setattr(rerun, "spawn", lambda **kw: got.update(kw))
    p = run_cli(["view", *SHORT, "--spawn"])
    assert p.returncode == 0, p.stderr
    exe = Path(got["executable_path"])
    assert exe.is_file() and os.access(exe, os.X_OK) and exe.name == "rerun"


def test_spawn_without_any_viewer_says_how_to_install_it(tmp_path, monkeypatch, no_rollout):
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setitem(sys.modules, "rerun_cli", None)  # `import rerun_cli` raises ImportError
    monkeypatch.setattr(sys, "executable", str(tmp_path / "bin" / "python"))
    p = run_cli(["view", *SHORT, "--spawn"])
    assert p.returncode == 2 and "pip install rerun-sdk" in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="a display is always there elsewhere")
def test_open_and_spawn_without_a_display_are_one_line_errors(tmp_path, monkeypatch, no_rollout):
    for v in HEADLESS_VARS:
        monkeypatch.delenv(v, raising=False)
    rrd = tmp_path / "a.rrd"
    rrd.write_bytes(b"RRF2" + bytes(16))  # the header is all --open checks before starting the viewer
    p = run_cli(["view", "--open", str(rrd)])
    assert p.returncode == 2, p.stderr
    assert "needs a display" in p.stderr and "--serve" in p.stderr and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1
    p = run_cli(["view", *SHORT, "--spawn"])
    assert p.returncode == 2 and "needs a display" in p.stderr and "--serve" in p.stderr and "--save" in p.stderr


def test_viewer_exe_falls_back_to_the_one_beside_the_interpreter(tmp_path, monkeypatch):
    from exo_gym.viz.rerun_log import viewer_exe

    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    monkeypatch.setitem(sys.modules, "rerun_cli", None)  # not the bundled binary: the venv's `rerun` entry point
    assert viewer_exe() == str(Path(sys.executable).with_name("rerun"))
