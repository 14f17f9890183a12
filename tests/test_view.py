"""Rerun recordings, read back with Rerun's own reader (`rerun rrd print` / `verify`)."""

from __future__ import annotations

import re
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from conftest import run_cli

RERUN = str(Path(sys.executable).with_name("rerun"))


def _rows_per_entity(rrd: Path) -> dict[str, int]:
    out = subprocess.run([RERUN, "rrd", "print", str(rrd)], capture_output=True, text=True, check=True).stdout
    rows: dict[str, int] = defaultdict(int)
    for m in re.finditer(r"with (\d+) rows .*? - (/\S+) - data columns: \[([^\]]*)\]", out):
        if "Blueprint" in m.group(3) or "ViewContents" in m.group(3):
            continue
        rows[(m.group(2), m.group(3))] += int(m.group(1))
    return rows


def test_view_saves_a_recording_with_the_expected_entities_and_rows(tmp_path):
    rrd = tmp_path / "r.rrd"
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "exo_gym",
            "view",
            "--controller",
            "pid",
            "--controller",
            "none",
            "--recovery",
            "0.15",
            "--save",
            str(rrd),
        ],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 0, p.stderr
    v = subprocess.run([RERUN, "rrd", "verify", str(rrd)], capture_output=True, text=True)
    assert v.returncode == 0, v.stderr
    rows = _rows_per_entity(rrd)
    entities = {e for e, _ in rows}
    for root in ("/pid_r0p15", "/none_r0p15"):  # two rollouts, two entity trees, one timeline
        for j in ("mcp", "pip", "dip"):
            assert rows[(f"{root}/angles/{j}/actual", "Scalars:scalars")] == 400  # one row per control step
            assert rows[(f"{root}/angles/{j}/reference", "Scalars:scalars")] == 400
            assert rows[(f"{root}/jrf/{j}", "Scalars:scalars")] == 400
        for a in ("FDP", "TFD", "TE"):
            assert rows[(f"{root}/tension/{a}", "Scalars:scalars")] == 400
            assert rows[(f"{root}/activation/{a}", "Scalars:scalars")] == 400
            assert rows[(f"{root}/world/tendons/{a}", "LineStrips3D:strips")] == 400
        for b in ("proximal", "middle", "distal", "exo_proximal"):
            assert any(e == f"{root}/world/{b}" and "Transform3D" in c and n == 400 for (e, c), n in rows.items())
            assert f"{root}/world/{b}/geom" in entities  # the capsule, logged once (static)


def test_view_needs_an_output_and_validates_input(tmp_path):
    p = run_cli(["view"])
    assert p.returncode == 2 and "needs an output" in p.stderr
    p = run_cli(["view", "--recovery", "3", "--save", str(tmp_path / "x.rrd")])
    assert p.returncode == 2 and "recovery=3.0" in p.stderr and "Traceback" not in p.stderr
    p = run_cli(["view", "--env", "exo_gym/Nope-v0", "--save", str(tmp_path / "x.rrd")])
    assert p.returncode == 2 and "is unknown" in p.stderr and "Traceback" not in p.stderr


def test_rollouts_sit_side_by_side_in_3d(tmp_path):
    """Each rollout's world is shifted by OFFSET_M along y (a static transform), read back from the .rrd."""
    from exo_gym.viz.rerun_log import OFFSET_M

    rrd = tmp_path / "o.rrd"
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "exo_gym",
            "view",
            "--controller",
            "pid",
            "--controller",
            "none",
            "--recovery",
            "0.15",
            "--env-kwargs",
            "task_kwargs={duration_s: 0.3}",
            "--save",
            str(rrd),
        ],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 0, p.stderr
    out = subprocess.run([RERUN, "rrd", "print", "-vvv", str(rrd)], capture_output=True, text=True, check=True).stdout
    found = {}
    for root in ("/pid_r0p15", "/none_r0p15"):
        blocks = [b.split("Chunk(", 1)[0] for b in out.split(f"- {root}/world - ")[1:]]
        block = next(b for b in blocks if "Translation3D" in b)
        found[root] = [float(x) for x in re.findall(r"\[\[([^\]]+)\]\]", block)[-1].split(",")]
    assert found["/pid_r0p15"] == [0.0, 0.0, 0.0]
    assert found["/none_r0p15"] == [0.0, OFFSET_M, 0.0]


def _can_render() -> str | None:
    """None if MuJoCo can render headless here (MUJOCO_GL=egl, in a fresh process), else the reason."""
    code = (
        "import mujoco; m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom size=\"0.1\"/></worldbody></mujoco>');"
        "r = mujoco.Renderer(m, 16, 16); r.update_scene(mujoco.MjData(m)); r.render()"
    )
    p = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env={**__import__("os").environ, "MUJOCO_GL": "egl"}
    )
    return None if p.returncode == 0 else (p.stderr.strip().splitlines() or ["?"])[-1]


def test_view_writes_a_playable_side_by_side_video(tmp_path):
    import pytest

    why = _can_render()
    if why:  # pragma: no cover - machines without an EGL GL stack
        pytest.skip(f"no headless OpenGL here: {why}")
    import imageio.v2 as imageio

    from exo_gym.viz.video import TILE_H, TILE_W

    mp4 = tmp_path / "v.mp4"
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "exo_gym",
            "view",
            "--controller",
            "pid",
            "--controller",
            "none",
            "--recovery",
            "0.15",
            "--env-kwargs",
            "task_kwargs={duration_s: 0.6}",
            "--video",
            str(mp4),
            "--fps",
            "25",
        ],
        capture_output=True,
        text=True,
        env={**__import__("os").environ, "MUJOCO_GL": "egl"},
    )
    assert p.returncode == 0, p.stderr
    r = imageio.get_reader(str(mp4))
    meta = r.get_meta_data()
    frames = [f for f in r]
    assert len(frames) == 15 and meta["fps"] == 25 and abs(meta["duration"] - 0.6) < 0.05  # 60 steps, one frame per 4
    assert frames[0].shape == (TILE_H, 2 * TILE_W, 3)
    left, right = frames[-1][:, :TILE_W].astype(float), frames[-1][:, TILE_W:].astype(float)
    assert left.std() > 5 and right.std() > 5  # both tiles rendered a scene
    assert np.abs(left - right).mean() > 0.1  # and they differ: PID moves the finger, the passive device does not
    bad = run_cli(["view", "--video", str(tmp_path / "x.mp4"), "--fps", "30"])
    assert bad.returncode == 2 and "fps=30" in bad.stderr and not (tmp_path / "x.mp4").exists()
    bad = run_cli(["view", "--video", str(tmp_path / "x.avi")])
    assert bad.returncode == 2 and ".mp4" in bad.stderr


def test_tendon_strips_gathered_at_once_equal_step_by_step():
    """The Rerun tendon strips come from one index array over all steps: per step, exactly that step's path
    points of that tendon, also where a wrap comes and goes (EDC's point count changes on StepHold-v0)."""
    import gymnasium as gym
    import numpy as np

    from exo_gym.controllers import make_controller
    from exo_gym.rollout import rollout
    from exo_gym.viz.rerun_log import Capture, _all_strips

    env = gym.make("exo_gym/StepHold-v0", recovery=0.0)
    cap = Capture.for_sim(env.unwrapped.sim)
    rollout(env, make_controller("cmc"), seed=0, on_step=cap)
    m = env.unwrapped.sim.model
    counts = set()
    tids = [m.tendon(name).id for name in cap.tendon_names]
    together = _all_strips(cap, tids)  # all tendons in one gather, as log_rollout builds them
    for name, tid, strips in zip(cap.tendon_names, tids, together):
        got = strips.to_pylist()
        assert got == _all_strips(cap, [tid])[0].to_pylist()  # the same as gathered alone
        want = [p[int(a[tid]) : int(a[tid]) + int(n[tid])] for p, a, n in cap.paths]
        assert len(got) == len(want) == len(cap.paths)
        assert all(np.array_equal(np.asarray(g, dtype=np.float32).reshape(-1, 3), w) for g, w in zip(got, want)), name
        if name == "EDC":
            counts = {len(w) for w in want}
    assert len(counts) > 1  # the varying case is exercised


def _chunks(rrd: Path) -> dict:
    """(entity, column, static) -> (Arrow type, values, field metadata) of every data column in a recording."""
    import pyarrow as pa
    from rerun.chunk import RrdReader

    out = {}
    for ch in RrdReader(str(rrd)).stream().to_chunks():
        if not ch.entity_path.startswith("/r"):
            continue
        rb = ch.to_record_batch()
        for f in rb.schema:
            if f.name.startswith("rerun.controls"):  # row ids: fresh in every recording
                continue
            col = rb.column(f.name)
            col = col.cast(pa.int64()) if pa.types.is_duration(col.type) else col
            out[(ch.entity_path, f.name, ch.is_static)] = (str(col.type), col.to_pylist(), dict(f.metadata or {}))
    return out


def test_one_record_batch_makes_the_chunks_rerun_s_archetype_api_makes(tmp_path):
    """The rollout's columns go to Rerun as one record batch (rerun_log._Columns): the same entities, types,
    values, times and component metadata as one send_columns / log per entity (Rerun's own API)."""
    import rerun as rr

    from exo_gym.viz.rerun_log import _Columns, _fixed, _rgba

    rng = np.random.default_rng(0)
    t = np.arange(50) * 0.01  # times that are not whole nanoseconds in binary: both must truncate alike
    pos, quat, y = rng.normal(size=(50, 3)).astype(np.float32), rng.normal(size=(50, 4)).astype(np.float32), rng.normal(size=50)
    strips = [rng.normal(size=(int(rng.integers(2, 6)), 3)).astype(np.float32) for _ in range(50)]  # one strip per step

    def api(rec):
        tc = rr.TimeColumn("time", duration=t)
        rr.send_columns("/r/body", indexes=[tc], columns=rr.Transform3D.columns(translation=pos, quaternion=quat), recording=rec)
        rr.send_columns("/r/angle", indexes=[tc], columns=rr.Scalars.columns(scalars=y), recording=rec)
        rr.send_columns(
            "/r/tendon", indexes=[tc], columns=rr.LineStrips3D.columns(strips=strips).partition([1] * 50), recording=rec
        )
        rec.log("/r/tendon", rr.LineStrips3D.from_fields(colors=[(200, 40, 40)], radii=[0.0005]), static=True)

    def batch(rec):
        import pyarrow as pa

        cols, style = _Columns(t), _Columns(None)
        cols.add("/r/body", "Transform3D", "translation", _fixed(pos, 3))
        cols.add("/r/body", "Transform3D", "quaternion", _fixed(quat, 4))
        cols.add("/r/angle", "Scalars", "scalars", pa.array(y))
        offsets = np.concatenate([[0], np.cumsum([len(p) for p in strips])]).astype(np.int32)
        points = _fixed(np.concatenate(strips), 3)
        cols.add(
            "/r/tendon",
            "LineStrips3D",
            "strips",
            pa.ListArray.from_arrays(pa.array(offsets), points, type=pa.list_(pa.field("item", points.type, nullable=False))),
        )
        style.add("/r/tendon", "LineStrips3D", "colors", pa.array([_rgba((200, 40, 40))], type=pa.uint32()))
        style.add("/r/tendon", "LineStrips3D", "radii", pa.array([0.0005], type=pa.float32()))
        style.send(rec)
        cols.send(rec)

    got = {}
    for name, fn in (("api", api), ("batch", batch)):
        rec = rr.RecordingStream("exo_gym_test")
        rec.save(str(tmp_path / f"{name}.rrd"))
        fn(rec)
        rec.flush()
        del rec
        got[name] = _chunks(tmp_path / f"{name}.rrd")
    assert len(got["api"]) >= 7
    assert got["batch"] == got["api"]
