"""Physics of the model: compilation, moment arms, passive equilibrium, joint reaction forces, limits."""

from __future__ import annotations

import math
from dataclasses import replace

import mujoco
import numpy as np
import pytest

from exo_gym.devices.serial import SerialDevice
from exo_gym.errors import ParameterError
from exo_gym.model.build import build_model
from exo_gym.model.hands.parametric import moment_arm_table
from exo_gym.model.params import (
    ACTUATORS,
    FINGERS,
    JOINTS,
    MUSCLES,
    SPRING_SETS,
    SUBJECT_TABLES_CM,
    ExoParams,
    FingerParams,
    ModelParams,
    resolve_stiffness,
)
from exo_gym.sim import Sim

# The table in exo_gym/model/build.py's docstring (TH1 index, mm, flexion positive).
DOC_TABLE = {
    "FDP": {"mcp": (8.8, 10.1, 11.2), "pip": (8.5, 9.8, 10.9), "dip": (5.7, 6.5, 7.1)},
    "FDS": {"mcp": (10.5, 12.1, 13.4), "pip": (7.2, 8.3, 9.2), "dip": (0.0, 0.0, 0.0)},
    "EDC": {"mcp": (-7.0, -7.0, -7.0), "pip": (-3.5, -3.5, -3.5), "dip": (-2.0, -2.0, -2.0)},
    "EIP": {"mcp": (-6.5, -6.5, -6.5), "pip": (-3.2, -3.2, -3.2), "dip": (-1.8, -1.8, -1.8)},
}
KETCHUM_MM = {("FDP", "mcp"): 10.1, ("FDP", "pip"): 9.8, ("FDP", "dip"): 6.5, ("FDS", "mcp"): 12.1, ("FDS", "pip"): 8.3}


@pytest.fixture(scope="module")
def sim() -> Sim:
    return Sim(build_model(device=SerialDevice()))


@pytest.mark.parametrize("subject", ["TH1", "TH2"])
@pytest.mark.parametrize("stiffness", ["high", "low"])
def test_compiles_for_subjects_and_spring_sets(subject, stiffness):
    bm = build_model(ModelParams(finger=FingerParams(subject=subject)), SerialDevice(stiffness=stiffness))
    m = bm.model
    assert tuple(m.actuator(i).name for i in range(m.nu)) == ACTUATORS
    assert m.nq == 6 and m.nv == 6
    k = [m.tendon_stiffness[m.tendon(f"k{i}").id] for i in range(1, 5)]
    assert k == pytest.approx(SPRING_SETS[stiffness])
    # phalanx lengths from the subject table
    L = [m.body_pos[m.body(b).id][0] for b in ("middle", "distal")]
    assert L == pytest.approx([c[0] / 100 for c in SUBJECT_TABLES_CM[subject]["index"][:2]])


@pytest.mark.parametrize("finger", [f for f in FINGERS if f != "thumb"])
def test_other_fingers_compile_and_scale(finger):
    fp = FingerParams(subject="TH2", finger=finger)
    bm = build_model(ModelParams(finger=fp), SerialDevice())
    tab = moment_arm_table(ModelParams(finger=fp), angles_deg=((45,), (45,), (40,)))
    # moment arms scale with finger length (seed 000 normalisation)
    assert tab["FDP"]["mcp"][0] == pytest.approx(10.1 * fp.scale, rel=0.1)
    assert bm.model.nu == 7


def test_masses_from_geometry_and_density():
    fp = FingerParams()
    bm = build_model(ModelParams(finger=fp))
    m = bm.model
    for seg, (l, r) in zip(("proximal", "middle", "distal"), zip(fp.lengths, fp.radii)):
        assert m.body_mass[m.body(seg).id] == pytest.approx(1160.0 * math.pi * r * r * l)


def test_moment_arms_equal_finite_differences_of_tendon_length(sim):
    m, d = sim.model, sim.data
    rng = np.random.default_rng(0)
    h = 1e-6
    for _ in range(20):
        q = np.zeros(m.nq)
        for j, (lo, hi) in zip(JOINTS, FingerParams().rom_deg):
            q[m.joint(j).qposadr[0]] = math.radians(rng.uniform(lo + 2, hi - 2))
        for j in ("exo_prox", "exo_mid", "exo_dist"):
            q[m.joint(j).qposadr[0]] = rng.uniform(-0.2, 0.2)
        d.qpos[:] = q
        mujoco.mj_fwdPosition(m, d)
        J = sim.tendon_jacobian()
        fd = np.zeros_like(J)
        for k in range(m.nv):  # hinge joints: qpos index == dof index here
            for s in (1, -1):
                d.qpos[:] = q
                d.qpos[k] += s * h
                mujoco.mj_fwdPosition(m, d)
                fd[:, k] += s * d.ten_length / (2 * h)
        assert np.allclose(J, fd, atol=2e-6), np.abs(J - fd).max()


def test_moment_arms_match_docstring_table_and_literature():
    tab = moment_arm_table()
    for mus, row in DOC_TABLE.items():
        for j, vals in row.items():
            assert tab[mus][j] == pytest.approx(vals, abs=0.15), (mus, j, tab[mus][j])
    # Ketchum 1978: the model's arm at 45 deg (40 deg at the DIP) within 5 %
    mid = moment_arm_table(angles_deg=((45,), (45,), (40,)))
    for (mus, j), ket in KETCHUM_MM.items():
        assert mid[mus][j][0] == pytest.approx(ket, rel=0.05)


def test_moment_arm_signs_and_shapes_over_range_of_motion(sim):
    m, d = sim.model, sim.data
    rng = np.random.default_rng(1)
    for _ in range(200):
        d.qpos[:] = 0
        for j, (lo, hi) in zip(JOINTS, FingerParams().rom_deg):
            d.qpos[m.joint(j).qposadr[0]] = math.radians(rng.uniform(lo, hi))
        mujoco.mj_fwdPosition(m, d)
        R = sim.moment_arms() * 1e3  # (7, 3) mm
        fdp, fds, edc, eip = R[:4]
        assert np.all(fdp > 4) and np.all(fdp < 13)
        assert np.all(fds[:2] > 6) and np.all(fds[:2] < 15) and abs(fds[2]) < 1e-9  # FDS skips the DIP
        assert np.all(edc < 0) and np.all(eip < 0)  # extensors extend
        assert np.all(np.abs(edc) < fdp) and np.all(np.abs(eip) < fdp)  # ... with smaller arms
        assert np.all(R[4:6, 0] > 0) and R[6, 0] < 0  # TFD/TFP flex the MCP, TE extends it


def test_flexor_moment_arms_grow_with_flexion():
    tab = moment_arm_table(angles_deg=((0, 30, 60, 90), (0, 30, 60, 90), (0, 20, 40, 60)))
    for mus in ("FDP", "FDS"):
        for j in ("mcp", "pip"):
            assert np.all(np.diff(tab[mus][j]) > 0), (mus, j, tab[mus][j])


def test_passive_equilibrium_is_finite_and_settles():
    bm = build_model(device=SerialDevice())
    s = Sim(bm)
    s.reset(np.radians([60.0, 20.0, 50.0]))  # start away from rest
    s.set_excitations(np.zeros(s.model.nu))
    traj = []
    for _ in range(1000):
        s.step(10)
        traj.append(s.data.qpos.copy())
    traj = np.array(traj)
    assert np.all(np.isfinite(traj))
    q_end = s.joint_angles()
    assert np.max(np.abs(s.data.qvel)) < 1e-2  # at rest after 10 s (passive time constant damping / k0: 3-4 s)
    for q, (lo, hi) in zip(np.degrees(q_end), FingerParams().rom_deg):
        assert lo - 1 < q < hi + 1
    # settles near the rest posture (springs + gravity), not somewhere arbitrary
    assert np.degrees(q_end) == pytest.approx(FingerParams().rest_deg, abs=8.0)


def test_joint_reaction_force_sensor_matches_statics():
    """At rest: sensor force on the child's subtree = -(weight + tendon pull), computed independently."""
    bm = build_model(device=SerialDevice())
    s = Sim(bm)
    s.reset()
    u = np.zeros(7)
    u[:4] = (0.05, 0.03, 0.02, 0.02)
    s.set_excitations(u)
    s.step(3000)
    assert np.max(np.abs(s.data.qvel)) < 1e-3
    m = s.model
    g = np.array([0, 0, -9.81])
    child = [m.jnt_bodyid[m.joint(j).id] for j in JOINTS]
    F = s.joint_reaction_forces()
    Ft = s.tendon_forces_on_subtrees()
    for k, c in enumerate(child):
        mass = m.body_subtreemass[c]
        expected = -(mass * g + Ft[k])  # joint force balances gravity and tendon pull on the subtree
        assert F[k] == pytest.approx(expected, abs=2e-3 + 1e-3 * np.linalg.norm(expected))
    # muscle pull compresses the joints: JRF much larger than the finger's weight
    assert np.linalg.norm(F[0]) > 10 * m.body_subtreemass[child[0]] * 9.81


def test_joint_limit_reaction_rises_steeply():
    bm = build_model(ModelParams(gravity=False))
    m = bm.model
    jid = m.joint("dip").id
    hi = m.jnt_range[jid, 1]
    pen = []
    torques = (0.02, 0.05, 0.1, 0.2, 0.4)
    for tau in torques:
        d = mujoco.MjData(m)
        d.qpos[:] = bm.rest_qpos
        for _ in range(3000):
            d.qfrc_applied[m.jnt_dofadr[jid]] = tau
            mujoco.mj_step(m, d)
        assert np.all(np.isfinite(d.qpos))
        pen.append(d.qpos[m.jnt_qposadr[jid]] - hi)
    pen = np.degrees(pen)
    assert np.all(np.diff(pen) > 0)
    assert pen[-1] < 6.0  # 0.4 N m holds within a few degrees past the limit
    # stiffening: the incremental stiffness d(tau)/d(angle) grows with penetration
    k = np.diff(torques) / np.diff(pen)
    assert k[-1] > 2 * k[0]


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(subject="TH3"), "subject"),
        (dict(finger="pinky"), "finger"),
        (dict(stiffness=(0.1, 0.05, -0.02)), "stiffness[2]"),
        (dict(damping=(0.1, float("nan"), 0.02)), "damping[1]"),
    ],
)
def test_bad_finger_params(kwargs, name):
    with pytest.raises(ParameterError, match=re_escape(name)):
        FingerParams(**kwargs)


def re_escape(s: str) -> str:
    import re

    return re.escape(s)


@pytest.mark.parametrize("bad", [(1.0, 2.0, 3.0), (1, 2, 3, -4), (1, 2, float("inf"), 4), "medium"])
def test_bad_spring_stiffness(bad):
    with pytest.raises(ParameterError, match="stiffness"):
        resolve_stiffness(bad)


def test_exo_tension_limit_from_servo():
    exo = ExoParams()
    # Savox SH-0254: 3.9 kg cm at 6 V over a 10 mm pulley
    assert exo.max_tension_n == pytest.approx(3.9 * 9.80665 / 100 / 0.010)
    bm = build_model(device=SerialDevice())
    s = Sim(bm)
    assert s.max_force_n[4:] == pytest.approx([exo.max_tension_n] * 3)
    assert s.max_force_n[:4] == pytest.approx([197.3, 162.5, 48.8, 47.3])


def test_muscles_follow_moment_arm_params():
    ms = ModelParams().muscles
    assert tuple(x.name for x in ms) == MUSCLES
    with pytest.raises(ParameterError):
        ModelParams(muscles=ms[:3])
    with pytest.raises(ParameterError, match="FDP.max_force_n"):
        replace(ms[0], max_force_n=-1.0)
