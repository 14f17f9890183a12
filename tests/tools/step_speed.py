"""Time env.step of three ids under two code trees, interleaved (3 rounds; best of 5 x 300 steps each).
usage: python tests/tools/step_speed.py OLD_TREE NEW_TREE"""

import json
import os
import subprocess
import sys

CODE = r"""
import time, json, numpy as np, gymnasium as gym, exo_gym
out = {}
for env_id in ("exo_gym/Sinusoid-v0", "exo_gym/SinusoidJoint-v0", "exo_gym/LinkageOpen-v0"):
    env = gym.make(env_id).unwrapped
    best = 1e9
    for rep in range(5):
        env.reset(seed=0)
        a = np.zeros(env.action_space.shape, dtype=np.float32)
        t = time.perf_counter()
        for _ in range(300):
            env.step(a)
        best = min(best, (time.perf_counter() - t) / 300)
    out[env_id] = best * 1e6
print(json.dumps(out))
"""
trees = {"old": sys.argv[1], "new": sys.argv[2]}
res = {k: [] for k in trees}
for _ in range(3):
    for tag, path in trees.items():
        r = subprocess.run(
            [sys.executable, "-c", CODE],
            capture_output=True,
            text=True,
            cwd=path,
            check=True,
            env={**os.environ, "PYTHONPATH": path},
        )
        res[tag].append(json.loads(r.stdout.strip().splitlines()[-1]))
for env_id in res["old"][0]:
    o, n = (min(r[env_id] for r in res[t]) for t in ("old", "new"))
    print(f"{env_id:28s} old {o:7.1f} us/step  new {n:7.1f} us/step  new/old {n / o:.3f}")
