"""The deployable cmc's sensitivity to its nominal recovery estimate (docs/cmc.md): finger RMSE [deg] (mean of MCP,
PIP, DIP) on Sinusoid-v0, seed 0, the nominal patient, for each (true recovery, recovery_estimate), with the
reserve-free oracle (seed 000's CMC on the plant, r_max = 0) and the passive device beside it.

    .venv/bin/python tests/tools/recovery_estimate.py
"""

import gymnasium as gym
import numpy as np

import exo_gym  # noqa: F401
from exo_gym.controllers import make_controller
from exo_gym.controllers.cmc_deployable import DeployableCMC
from exo_gym.controllers.cmc_qp import CMCController
from exo_gym.rollout import rollout

TRUE = (0.0, 0.15, 0.5, 0.85)
ESTIMATES = (0.0, 0.15, 0.5, 0.85)


def rmse(ro) -> float:
    return float(np.degrees(np.sqrt(np.mean((ro.q - ro.q_ref) ** 2, axis=0))).mean())


print("true r | " + " ".join(f"est {e:<4}" for e in ESTIMATES) + " | oracle, no reserves | passive")
for r in TRUE:
    env = gym.make("exo_gym/Sinusoid-v0", recovery=r)
    cells = [rmse(rollout(env, DeployableCMC(recovery_estimate=e), seed=0, interaction=False)) for e in ESTIMATES]
    state = gym.make("exo_gym/Sinusoid-v0", recovery=r, observation="state")
    oracle = rmse(rollout(state, CMCController(r_max_fin=0.0, r_max_exo=0.0), seed=0, interaction=False))
    none = rmse(rollout(env, make_controller("none", env), seed=0, interaction=False))
    print(f"{r:6.2f} | " + " ".join(f"{c:8.2f}" for c in cells) + f" | {oracle:19.2f} | {none:7.2f}")
