"""Physics that survives what an exploring agent does, and outcomes that do not depend on the past (issue 16,
items 10-13): bang-bang actions, episode-to-episode determinism, CMC chatter, the physiological envelope."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import exo_gym  # noqa: F401
from exo_gym.controllers import make_controller
from exo_gym.env import ENVELOPE_MARGIN_DEG, ENVELOPE_SPEED_RAD_S
from exo_gym.rollout import rollout


def bang_bang(env_id: str, episodes: int, seed: int = 0, **kw) -> list[tuple[int, int, int]]:
    """Episodes of random +/-1 actions, each held for a random 1-20 control steps; the unstable ones as
    (episode, switching period, step)."""
    env = gym.make(env_id, **kw).unwrapped
    rng = np.random.default_rng(seed)
    bad = []
    for ep in range(episodes):
        env.reset(seed=ep)
        period = int(rng.integers(1, 21))
        k = 0
        while True:
            if k % period == 0:
                a = rng.choice([-1.0, 1.0], size=env.action_space.shape)
            *_, trunc, info = env.step(a)
            k += 1
            if info["unstable"]:
                bad.append((ep, period, k))
                break
            if trunc:
                break
    return bad


def test_bang_bang_no_longer_rattles_the_distal_exo_link_apart():
    """The first two of these episodes blew up before the exo pivots were damped (6 of the first 20): the
    distal link rattled between its stops under a full TE pull (``ExoParams.pivot_damping``)."""
    assert bang_bang("exo_gym/OpenClose-v0", 2) == []


@pytest.mark.slow
@pytest.mark.parametrize("env_id", ["exo_gym/Sinusoid-v0", "exo_gym/OpenClose-v0", "exo_gym/StepHold-v0"])
@pytest.mark.parametrize("kw", [{}, {"recovery": 1.0}, {"hypertonia": 16.0}, {"stiffness": "low"}], ids=str)
def test_bang_bang_campaign(env_id, kw):
    assert bang_bang(env_id, 6, seed=1, **kw) == []


def test_same_seed_same_trajectory_whatever_ran_before():
    """The patient's QP warm start carried over from the previous episode (a 1e-12 difference that the
    chaotic bang-bang dynamics amplified): reset now clears it."""
    env = gym.make("exo_gym/OpenClose-v0").unwrapped

    def run(action_seed: int) -> np.ndarray:
        rng = np.random.default_rng(action_seed)
        env.reset(seed=0)
        out = []
        for k in range(150):
            if k % 5 == 0:
                a = rng.choice([-1.0, 1.0], size=3)
            out.append(env.step(a)[0])
        return np.array(out)

    first = run(1)
    run(2)
    assert np.array_equal(run(1), first)


def test_cmc_does_not_chatter_and_settles_on_the_step_target():
    """At recovery 0 on StepHold-v0 CMC alternated TFD and TE every step (MCP reaction slope changed sign in
    224 of 298 steps) against the lightly damped exo link, and settled 2.1 deg short of the MCP target."""
    ro = rollout(gym.make("exo_gym/StepHold-v0", recovery=0.0), make_controller("cmc_oracle"))
    f = np.linalg.norm(ro.jrf[:, 0], axis=1)
    df = np.diff(f)
    sign_changes = int(np.sum(np.sign(df[1:]) != np.sign(df[:-1])))
    assert sign_changes < 40, sign_changes
    assert abs(math.degrees(ro.q[-1, 0] - ro.q_ref[-1, 0])) < 1.0


def test_physiological_envelope():
    env = gym.make("exo_gym/Sinusoid-v0").unwrapped
    rng = env.sim.model.jnt_range[[env.sim.model.dof_jntid[j] for j in env.sim.idx.dof_fin]]
    inside = [float(np.mean(r)) for r in rng] + [0.0, 0.0, 0.0]
    assert not env.outside_envelope(inside)
    m = math.radians(ENVELOPE_MARGIN_DEG)
    for j in range(3):
        for x, out in ((rng[j, 1] + 0.9 * m, False), (rng[j, 1] + 1.1 * m, True), (rng[j, 0] - 1.1 * m, True)):
            s = list(inside)
            s[j] = float(x)
            assert env.outside_envelope(s) is out, (j, x)
        s = list(inside)
        s[3 + j] = -1.01 * ENVELOPE_SPEED_RAD_S
        assert env.outside_envelope(s)
    # a normal episode stays inside, and the rollout reports it
    ro = rollout(gym.make("exo_gym/StepHold-v0", recovery=0.85), make_controller("pid"))
    assert not ro.outside_envelope and not ro.unstable


def test_bad_render_mode_through_gymnasium_make_is_refused_by_name():
    """gymnasium.make used to handle render_mode itself and fail with AttributeError on render_mode=1."""
    from exo_gym.errors import ParameterError

    for rm in (1, "human", 2.5):
        with pytest.raises(ParameterError, match="render_mode="):
            gym.make("exo_gym/Sinusoid-v0", render_mode=rm)
