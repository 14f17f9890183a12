"""Rerun recordings, read back with Rerun's own reader (`rerun rrd print` / `verify`)."""

from __future__ import annotations

import re
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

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
    p = subprocess.run([sys.executable, "-m", "exo_gym", "view", "--controller", "pid", "--controller", "none",
                        "--recovery", "0.15", "--save", str(rrd)], capture_output=True, text=True)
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
    p = subprocess.run([sys.executable, "-m", "exo_gym", "view"], capture_output=True, text=True)
    assert p.returncode == 2 and "needs an output" in p.stderr
    p = subprocess.run([sys.executable, "-m", "exo_gym", "view", "--recovery", "3", "--save", str(tmp_path / "x.rrd")],
                       capture_output=True, text=True)
    assert p.returncode == 2 and "recovery=3.0" in p.stderr and "Traceback" not in p.stderr
    p = subprocess.run([sys.executable, "-m", "exo_gym", "view", "--env", "exo_gym/Nope-v0", "--save", str(tmp_path / "x.rrd")],
                       capture_output=True, text=True)
    assert p.returncode == 2 and "is unknown" in p.stderr and "Traceback" not in p.stderr
