"""The compiled kernels (issue 13, goal 2): MuJoCo's muscle curves, the active-set QP and the voluntary
patient in one call give what MuJoCo, SciPy and the numpy path give."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from scipy.optimize import lsq_linear

import exo_gym  # noqa: F401
from exo_gym import kernels
from exo_gym.controllers import make_controller
from exo_gym.rollout import rollout
from exo_gym.tasks import Reference

pytestmark = pytest.mark.skipif(not kernels.HAVE_NUMBA, reason="Numba is not installed (the numpy path runs)")


@pytest.mark.smoke
@pytest.mark.parametrize("hand", ["mobl", "parametric"])
def test_muscle_curves_equal_mujocos(hand):
    m = gym.make("exo_gym/Sinusoid-v0", hand=hand).unwrapped.sim.model
    rng = np.random.default_rng(0)
    rows = [
        (a, m.actuator_gainprm[a], m.actuator_biasprm[a])
        for a in range(m.nu)
        if m.actuator_gaintype[a] == mujoco.mjtGain.mjGAIN_MUSCLE
    ]
    auto = rows[0][1].copy()
    auto[2] = -1.0  # force < 0: MuJoCo takes F0 = scale / acc0
    rows.append((rows[0][0], auto, auto))
    for a, gp, bp in rows:
        lr, acc0 = m.actuator_lengthrange[a], m.actuator_acc0[a]
        span = lr[1] - lr[0]
        for _ in range(500):  # lengths well past both ends of the range, shortening and lengthening
            L, V = rng.uniform(lr[0] - 0.5 * span, lr[1] + 0.5 * span), rng.uniform(-3.0, 3.0)
            g, b = kernels.muscle_tension(L, V, lr, acc0, gp, bp)
            assert g == pytest.approx(-mujoco.mju_muscleGain(L, V, lr, acc0, gp[:9]), rel=1e-12, abs=1e-12)
            assert b == pytest.approx(-mujoco.mju_muscleBias(L, lr, acc0, bp[:9]), rel=1e-12, abs=1e-12)


def test_box_qp_is_exact():
    """Random strictly convex box QPs of the patient's size and larger: the solution equals SciPy's bounded
    least squares and meets the KKT conditions (gradient >= 0 at lower bounds, <= 0 at upper, 0 inside)."""
    rng = np.random.default_rng(1)
    for trial in range(300):
        n = int(rng.integers(1, 12))
        A = rng.normal(size=(int(rng.integers(1, 6)), n)) * rng.uniform(0.1, 100.0)
        b = rng.normal(size=A.shape[0]) * rng.uniform(0.1, 100.0)
        lam = 1e-4 * np.mean(A * A) + 1e-12
        H = A.T @ A + lam * np.eye(n)
        f = -A.T @ b
        lo, hi = np.zeros(n), np.full(n, rng.uniform(0.05, 1.0))
        x = np.empty(n)
        assert kernels.box_qp(H, f, lo, hi, x) > 0
        ref = lsq_linear(
            np.vstack([A, np.sqrt(lam) * np.eye(n)]), np.concatenate([b, np.zeros(n)]), bounds=(lo, hi), method="bvls", tol=1e-14
        ).x
        assert np.allclose(x, ref, atol=1e-8 * (1 + np.abs(ref).max())), trial
        g = H @ x + f
        tol = 1e-9 * (1 + np.abs(g).max())
        assert np.all((x > lo) | (g >= -tol)) and np.all((x < hi) | (g <= tol))
        inside = (x > lo + 1e-12) & (x < hi - 1e-12)
        assert np.all(np.abs(g[inside]) <= tol)


def test_box_qp_from_any_active_set_reaches_the_same_optimum_and_hands_back_its_active_set():
    """box_qp_from (CMC's warm start): from a random start set (free, at lo, at hi) the same x as the cold
    box_qp to round-off, and ``state`` comes back as the solution's active set; started from that set it
    takes a single iteration (nothing left to move or release)."""
    rng = np.random.default_rng(2)
    for trial in range(300):
        n = int(rng.integers(1, 17))  # up to CMC's joint-mode size (10 actuators + 6 reserves)
        A = rng.normal(size=(int(rng.integers(1, 8)), n)) * rng.uniform(0.1, 100.0)
        H = A.T @ A + (1e-4 * np.mean(A * A) + 1e-12) * np.eye(n)
        f = rng.normal(size=n) * rng.uniform(0.1, 100.0)
        lo = rng.uniform(-1.0, 0.0, n)
        hi = lo + rng.uniform(0.01, 1.0, n)
        cold = np.empty(n)
        kernels.box_qp(H, f, lo, hi, cold)
        state = rng.integers(-1, 2, n).astype(np.int64)
        warm = np.empty(n)
        assert kernels.box_qp_from(H, f, lo, hi, warm, state) > 0
        assert np.allclose(warm, cold, rtol=0, atol=1e-9 * (1 + np.abs(cold).max())), trial
        want = np.where(np.isclose(warm, lo, rtol=0, atol=1e-12), -1, np.where(np.isclose(warm, hi, rtol=0, atol=1e-12), 1, 0))
        assert np.array_equal(state[want == 0], want[want == 0]), trial  # nothing inside is held at a bound
        assert np.all(state[state != 0] == want[state != 0]), trial  # and what is held sits at that bound
        again = np.empty(n)
        assert kernels.box_qp_from(H, f, lo, hi, again, state) == 1
        assert np.allclose(again, cold, rtol=0, atol=1e-9 * (1 + np.abs(cold).max()))


@pytest.mark.parametrize(
    "kw",
    [
        {"recovery": 0.5},
        {"recovery": 1.0, "spasticity": 2.0, "weakness": 0.3, "hypertonia": 4.0},
        {"recovery": 0.5, "hand": "parametric"},
    ],
    ids=str,
)
@pytest.mark.smoke
def test_compiled_patient_equals_the_numpy_path(kw):
    """Step by step on a recorded rollout (the same state for both): the kernel's excitations equal the numpy
    path's (MuJoCo's actuation stage, DAQP) to 1e-9."""
    env = gym.make("exo_gym/StepHold-v0", **kw)
    p = env.unwrapped.patient
    assert p.compiled
    fast = p.excitation
    worst = [0.0]

    def both(ref, k=None):
        u = fast(ref, k)
        p.compiled = False
        try:
            u_np = fast(ref, k)
        finally:
            p.compiled = True
        worst[0] = max(worst[0], float(np.abs(u - u_np).max()))
        return u

    drive, driven = p.drive, [0]
    ctrl, muscles = env.unwrapped.sim.data.ctrl, env.unwrapped.sim.idx.act_muscle

    def drive_both(k):  # the env's own call: the packed kernel writes ctrl itself
        if not drive(k):
            return False
        driven[0] += 1
        p.compiled = False
        try:
            plan = env.unwrapped._plan  # the env hands the patient its plan's row k
            u_np = fast(Reference(plan[0][k], plan[1][k], plan[2][k]), k)
        finally:
            p.compiled = True
        worst[0] = max(worst[0], float(np.abs(ctrl[muscles] - u_np).max()))
        return True

    if kw.get("spasticity"):  # the env takes excitation (the reflex is added in Python)
        p.excitation = both
    else:  # the env's drive (a patched excitation would switch drive off)
        p.drive = drive_both
    ro = rollout(env, make_controller("pid"))
    assert ro.n == env.unwrapped._n_steps and worst[0] < 1e-9, worst[0]
    assert (driven[0] > 0) is (not kw.get("spasticity")), driven[0]  # spastic patients take excitation (the reflex)


@pytest.mark.parametrize(
    "env_id, kw",
    [
        ("exo_gym/SinusoidJoint-v0", {"recovery": 0.5, "spasticity": 2.0}),
        ("exo_gym/StepHold-v0", {"recovery": 0.0}),
        ("exo_gym/SinusoidJoint-v0", {"recovery": 1.0, "hand": "parametric"}),
    ],
    ids=str,
)
def test_compiled_cmc_equals_numpy_and_daqp(env_id, kw):
    """Step by step on a CMC rollout (the same state for both): the compiled step (affine map, desired
    accelerations with the integral term, bounds, QP, excitations with the reflex correction, predicted
    accelerations, the action) equals the numpy path with DAQP to 1e-9."""
    env = gym.make(env_id, **kw)
    c = make_controller("cmc_oracle")
    act = c.act
    worst = [0.0, 0.0]

    def both(obs, e):
        before = c._ierr.copy()
        a = act(obs, e)
        last = dict(c.last)
        c.compiled = False
        try:
            c._ierr = before  # the integral term advanced once already: replay it
            c._sense = None  # DAQP cold: its warm start stops at its own tolerance on ill-conditioned steps
            a_np = act(obs, e)
        finally:
            c.compiled = True
        # the excitations (the action is their float32 image: one ulp apart at most)
        worst[0] = max(worst[0], float(np.abs(last["excitation"] - c.last["excitation"]).max()))
        assert np.abs(a - a_np).max() <= 1.2e-7
        worst[1] = max(
            worst[1],
            max(float(np.abs(last[k] - c.last[k]).max()) for k in ("activation", "reserve", "a_lo", "a_hi")),
            float(np.abs(last["qacc_pred"] - c.last["qacc_pred"]).max() / (1.0 + np.abs(c.last["qacc_pred"]).max())),
        )
        return a

    compiled_steps = [0]
    fast_step = c._act_compiled

    def counted(e):
        a = fast_step(e)
        compiled_steps[0] += a is not None
        return a

    c._act_compiled, c.act = counted, both
    ro = rollout(env, c)
    assert ro.n == env.unwrapped._n_steps and worst[0] < 1e-9 and worst[1] < 1e-9, worst
    assert compiled_steps[0] > 0.9 * ro.n  # the compiled step ran (not where a joint limit was engaged)


def test_sim_muscle_gains_compiled_equal_mujocos_one_by_one():
    env = gym.make("exo_gym/SinusoidJoint-v0", recovery=0.5).unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(3)
    sim = env.sim
    assert sim.compiled
    for _ in range(30):
        env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        fast = sim.muscle_gains()
        sim.compiled = False
        try:
            ref = sim.muscle_gains()
        finally:
            sim.compiled = True
        np.testing.assert_allclose(fast, ref, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("value, on", [("", True), ("0", True), ("false", True), ("1", False), ("YES", False)])
def test_the_switch(monkeypatch, value, on):
    monkeypatch.setenv(kernels.SWITCH, value)
    assert kernels.enabled() is on
    monkeypatch.delenv(kernels.SWITCH)
    with kernels.numpy_paths():
        assert not kernels.enabled()
    assert kernels.enabled() and kernels.SWITCH not in __import__("os").environ


def test_a_garbled_switch_is_one_clear_error(monkeypatch):
    from exo_gym.errors import ParameterError

    monkeypatch.setenv(kernels.SWITCH, "maybe")
    with pytest.raises(ParameterError, match="EXO_GYM_NO_NUMBA='maybe' must be one of"):
        gym.make("exo_gym/Sinusoid-v0")
