"""A native vector environment: N plants stepped per call, their physics in parallel threads.

``gymnasium.make_vec("exo_gym/Sinusoid-v0", num_envs=N, vectorization_mode="vector_entry_point")`` (every
registered id has this entry point) returns an :class:`ExoVectorEnv`: one ``gymnasium.vector.VectorEnv``
that holds N :class:`~exo_gym.env.ExoEnv` and steps each in a thread pool. MuJoCo's ``mj_step`` releases
the GIL, so the physics (about 60 % of a step) of different plants runs on different cores while their
Python (patient, observation, reward) takes turns; no processes, no pickling, no copies of observations
between processes. Each plant is an independent ``ExoEnv`` (its own model, data and random stream), so a
plant's transitions are exactly those of a single env with the same seed (``tests/test_vector.py``).

Autoreset follows Gymnasium 1.x's default (``AutoresetMode.NEXT_STEP``): the step that ends an episode
returns its last observation with ``terminated``/``truncated`` set; the next ``step`` resets that plant
(ignoring its action) and returns the first observation of the new episode with reward 0 and both flags
False. Infos are Gymnasium's vector dicts (each key an array over the plants, with a ``_key`` mask).
"""

from __future__ import annotations

import functools
import os
from concurrent.futures import ThreadPoolExecutor

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from exo_gym.errors import ParameterError


class _Pool:
    """``map(fn)`` over ``range(n)``: in a thread pool of ``threads`` (default one per CPU, at most n), or in
    this thread when that is one."""

    def __init__(self, n: int, threads: int | None):
        if threads is None:
            threads = min(n, os.cpu_count() or 1)
        # [OWN] sanity bounds (here and for num_envs): far beyond what a machine runs, not a limit of the code
        if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or not 1 <= threads <= 256:
            raise ParameterError(f"threads={threads!r} must be an integer in [1, 256]")
        self.n = n
        self._threads = int(threads)
        # threads - 1 workers: the calling thread runs a chunk too
        self._ex = ThreadPoolExecutor(int(threads) - 1) if threads > 1 and n > 1 else None

    def map(self, fn) -> list:
        """``[fn(i) for i in range(n)]``, the indices split into one interleaved chunk per thread (this thread
        runs the first)."""
        out: list = [None] * self.n

        def run(chunk):
            for i in chunk:
                out[i] = fn(i)

        self.run_chunks(run, list(range(self.n)))
        return out

    def run_chunks(self, run, items: list) -> None:
        """``run(chunk)`` for one interleaved chunk of ``items`` per thread; this thread takes the first, so
        that the workers' exceptions surface here."""
        if self._ex is None or len(items) < 2:
            run(items)
            return
        k = min(self._threads, len(items))
        chunks = [items[j::k] for j in range(k)]
        futures = [self._ex.submit(run, c) for c in chunks[1:]]
        try:
            run(chunks[0])
        finally:
            for f in futures:
                f.result()

    def physics(self, envs: list, which: list[int]) -> None:
        """The physics of one control step of ``envs[i]`` for each i in ``which`` (their ``begin_step`` done),
        one chunk of plants per thread: a thread runs only MuJoCo's C code (which releases the GIL) between its
        hand-overs, while the Python of every plant runs before and after, in the calling thread."""

        def run(chunk):
            for i in chunk:
                envs[i].advance()

        self.run_chunks(run, which)

    def close(self) -> None:
        if self._ex is not None:
            self._ex.shutdown(wait=True)
            self._ex = None


class ExoVectorEnv(gym.vector.VectorEnv):
    """N exo_gym plants with the same keyword arguments, stepped in ``threads`` threads (default: one per
    CPU, at most N)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 1, threads: int | None = None, **env_kwargs):
        from exo_gym.env import ExoEnv

        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or not 1 <= num_envs <= 1024:
            raise ParameterError(f"num_envs={num_envs!r} must be an integer in [1, 1024]")
        pool = _Pool(int(num_envs), threads)
        if env_kwargs.pop("max_episode_steps", None) is not None:
            raise ParameterError(
                "max_episode_steps is not taken by exo_gym envs: the task sets the episode length "
                "(e.g. task_kwargs={'duration_s': ...})"
            )
        self.envs = [ExoEnv(**env_kwargs) for _ in range(int(num_envs))]
        self.num_envs = int(num_envs)
        e0 = self.envs[0]
        self.single_observation_space = e0.observation_space
        self.single_action_space = e0.action_space
        self.observation_space = batch_space(e0.observation_space, self.num_envs)
        self.action_space = batch_space(e0.action_space, self.num_envs)
        self.render_mode = None
        self._pool = pool
        self._needs_reset = np.zeros(self.num_envs, dtype=bool)

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        if seed is None or isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [None if seed is None else int(seed) + i for i in range(self.num_envs)]
        elif isinstance(seed, (list, tuple)) and len(seed) == self.num_envs:
            seeds = list(seed)
        else:
            raise ParameterError(f"seed={seed!r} must be None, an integer or a list of {self.num_envs} seeds")
        self._np_random_seed = seeds[0]
        results = [env.reset(seed=sd, options=options) for env, sd in zip(self.envs, seeds)]
        self._needs_reset[:] = False
        infos: dict = {}
        for i, (_, info) in enumerate(results):
            infos = self._add_info(infos, info, i)
        return np.stack([r[0] for r in results]), infos

    def step(self, actions):
        a = np.asarray(actions)
        if a.shape != self.action_space.shape:
            raise ParameterError(f"actions have shape {a.shape}; expected {self.action_space.shape} (num_envs x action)")
        if np.iscomplexobj(a) or a.dtype.kind not in "biuf" or not np.all(np.isfinite(a)):
            # refused before any plant steps, so that the plants stay at the same time
            raise ParameterError(f"actions must be finite real numbers in [-1, 1]; got {a.tolist()!r}")

        envs, resetting = self.envs, self._needs_reset
        results: list = [None] * self.num_envs
        used: list = [None] * self.num_envs
        for i, env in enumerate(envs):
            if resetting[i]:  # NEXT_STEP autoreset: this plant's action is ignored
                obs, info = env.reset()
                results[i] = (obs, 0.0, False, False, info)
        stepping = [i for i in range(self.num_envs) if not resetting[i]]
        for i in stepping:  # Python before the physics, in this thread
            used[i] = envs[i].begin_step(a[i])
        self._pool.physics(envs, stepping)  # every plant's physics, in parallel threads (mj_step releases the GIL)
        for i in stepping:  # Python after the physics
            results[i] = envs[i].end_step(used[i])
        obs = np.stack([r[0] for r in results])
        rew = np.array([r[1] for r in results], dtype=np.float64)
        term = np.array([r[2] for r in results], dtype=bool)
        trunc = np.array([r[3] for r in results], dtype=bool)
        self._needs_reset = term | trunc
        return obs, rew, term, trunc, self._batch_infos([r[4] for r in results])

    def _batch_infos(self, infos: list[dict]) -> dict:
        """Gymnasium's vector infos (each key an array over the plants, with its ``_key`` mask), built one key at a
        time when every plant reports the same keys (Gymnasium's ``_add_info``, one plant and key at a time, cost
        more than a plant's physics); mixed key sets (a plant that autoreset) go through ``_add_info``."""
        keys = infos[0].keys()
        if any(inf.keys() != keys for inf in infos[1:]) or any(
            isinstance(v, (dict, np.ndarray, np.bool_)) for v in infos[0].values()
        ):
            out: dict = {}
            for i, inf in enumerate(infos):
                out = self._add_info(out, inf, i)
            return out
        out = {}
        for k in keys:
            vals = [inf[k] for inf in infos]
            v0 = vals[0]  # (numpy bools and arrays went to _add_info above)
            if isinstance(v0, bool):
                out[k] = np.array(vals, dtype=bool)
            elif isinstance(v0, (int, float, np.number)):
                out[k] = np.array(vals)
            else:  # tuples, arrays, objects: an object array of them, as _add_info makes
                arr = np.empty(self.num_envs, dtype=object)
                for i, v in enumerate(vals):
                    arr[i] = v
                out[k] = arr
            out[f"_{k}"] = np.ones(self.num_envs, dtype=bool)
        return out

    def close_extras(self, **kwargs) -> None:
        self._pool.close()
        for e in self.envs:
            e.close()


@functools.cache
def sb3_vec_env_cls():
    """SB3's ``DummyVecEnv`` as ``exo-gym train`` uses it: the same steps and SB3 autoreset (with
    ``terminal_observation``), taking SB3's env factories and wrappers (``Monitor``, the residual) unchanged,
    with two changes. The infos are handed over as a new list of the envs' own dicts, not deep-copied: an env
    builds a fresh dict every step, so nothing is shared with the next one, and the copy cost 12 % of a
    residual-PPO training step (measured, cProfile). And with ``threads`` > 1 (or
    :func:`threaded_vec_env_cls`) each step's per-env work runs in a thread pool (:class:`ExoVectorEnv`'s idea;
    on the 2-core VM it did not pay, ``exo-gym bench``). Built on first use (SB3 imports torch)."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    class ExoDummyVecEnv(DummyVecEnv):
        def __init__(self, env_fns, threads: int | None = 1):
            pool = _Pool(len(env_fns), threads)  # bad threads refused before any env is made
            super().__init__(env_fns)
            self._pool = pool

        def _one(self, i: int) -> None:
            obs, self.buf_rews[i], terminated, truncated, self.buf_infos[i] = self.envs[i].step(self.actions[i])
            self.buf_dones[i] = terminated or truncated
            self.buf_infos[i]["TimeLimit.truncated"] = truncated and not terminated
            if self.buf_dones[i]:
                self.buf_infos[i]["terminal_observation"] = obs
                obs, self.reset_infos[i] = self.envs[i].reset()
            self._save_obs(i, obs)

        def step_wait(self):
            self._pool.map(self._one)
            return self._obs_from_buf(), np.copy(self.buf_rews), np.copy(self.buf_dones), list(self.buf_infos)

        def close(self) -> None:
            self._pool.close()
            super().close()

    return ExoDummyVecEnv


@functools.cache
def threaded_vec_env_cls():
    """:func:`sb3_vec_env_cls` with one thread per CPU (at most one per env) when none is given."""

    class ThreadedVecEnv(sb3_vec_env_cls()):
        def __init__(self, env_fns, threads: int | None = None):
            super().__init__(env_fns, threads)

    return ThreadedVecEnv
