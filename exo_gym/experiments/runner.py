"""One function run many times, in parallel: a local spawn process pool or Ray tasks.

Both ``exo-gym sweep`` (:mod:`exo_gym.experiments.sweep`: its cells) and ``exo-gym optimize-design``
(:mod:`exo_gym.experiments.optimize_design`: its candidate designs) run their work through :class:`Runner`:

* ``backend="pool"``: a ``ProcessPoolExecutor`` with the ``spawn`` start method (a fresh interpreter per worker:
  no forked MuJoCo or thread state), ``workers`` processes (default: one per core, ``os.cpu_count()``); each
  worker is ended when the main process dies, however it dies (:func:`die_with_parent`).
  With ``workers=1`` there is nothing to run in parallel: the calls run in this process, one at a time, each when
  its result is first asked for (no interpreter to start, no model to rebuild in it; an exception or Ctrl-C comes
  from the call itself), so whatever finished before an interruption has been handed back already.
* ``backend="ray"``: Ray tasks of one CPU each, on a local Ray started here (sized to ``workers`` when given;
  shut down again by :meth:`Runner.close`) or on the cluster at ``address``; a Ray already initialised is used
  as it is.
"""

from __future__ import annotations

import os
import pickle

from exo_gym.errors import ParameterError

BACKENDS = ("pool", "ray")


class _Deferred:
    """A call run in this process when its value is first asked for (:class:`Runner` with one worker)."""

    __slots__ = ("fn", "args", "state", "value")

    def __init__(self, fn, args):
        self.fn, self.args, self.state, self.value = fn, args, "pending", None

    def get(self):
        if self.state == "cancelled":
            raise RuntimeError("the call was cancelled before it ran")
        if self.state == "pending":
            try:  # the arguments through pickle, as a pool's worker gets them: a call cannot change the caller's objects
                self.value, self.state = self.fn(*pickle.loads(pickle.dumps(self.args))), "done"
            except Exception as e:  # kept, and raised to whoever asks (as a pool's future does)
                self.value, self.state = e, "failed"
        if self.state == "failed":
            raise self.value
        return self.value


def die_with_parent(parent: int) -> None:
    """Pool-worker initializer: the worker gets SIGTERM when the main process dies, however it dies (a
    SIGKILL runs no clean-up), so no orphan keeps running work or holding the terminal's pipes (Linux
    ``prctl(PR_SET_PDEATHSIG)``; elsewhere a no-op). A parent already gone by now ends the worker at once."""
    import signal

    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, int(signal.SIGTERM), 0, 0, 0)  # 1 = PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        return
    if os.getppid() != parent:
        os._exit(1)


class Runner:
    """Runs ``fn`` (a module-level function: it is pickled to the workers) on ``backend``; :meth:`submit` returns
    a future (a ``concurrent.futures.Future`` or a Ray object ref), :meth:`result` its value (or its exception)."""

    def __init__(self, fn, backend: str, workers: int | None = None, address: str | None = None):
        if backend not in BACKENDS:
            raise ParameterError(f"backend={backend!r} is unknown; valid values are {', '.join(map(repr, BACKENDS))}")
        self.fn = fn
        self.backend = backend
        #: the pool's size (Ray's local size only when ``workers`` is given)
        self.workers = workers or os.cpu_count() or 1
        self._ray_started = False
        #: one worker, pool backend: the calls run here, in order (:class:`_Deferred`)
        self.inline = backend == "pool" and self.workers == 1
        if self.inline:
            self.ex = None
        elif backend == "pool":
            self.ex = self._make_pool()
        else:
            try:
                import ray
            except ImportError:
                raise ParameterError("backend='ray' needs Ray: pip install 'ray>=2.9'") from None
            if not ray.is_initialized():
                ray.init(
                    address=address,
                    num_cpus=None if address or workers is None else workers,
                    include_dashboard=False,
                    log_to_driver=False,
                    ignore_reinit_error=True,
                )
                self._ray_started = True
            self._remote = ray.remote(num_cpus=1)(fn)

    def _make_pool(self):
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        return ProcessPoolExecutor(
            max_workers=self.workers, mp_context=mp.get_context("spawn"), initializer=die_with_parent, initargs=(os.getpid(),)
        )

    def submit(self, *args):
        """``fn(*args)`` queued. A pool broken by a worker that died (its future reports it) is replaced by a
        fresh one for this and later calls."""
        if self.inline:
            return _Deferred(self.fn, args)
        if self.backend == "pool":
            from concurrent.futures.process import BrokenProcessPool

            try:
                return self.ex.submit(self.fn, *args)
            except BrokenProcessPool:
                self.ex.shutdown(wait=False, cancel_futures=True)
                self.ex = self._make_pool()
                return self.ex.submit(self.fn, *args)
        return self._remote.remote(*args)

    def result(self, fut):
        """The value of a finished ``fut``; raises what the call raised (or why its worker died)."""
        if self.inline:
            return fut.get()
        if self.backend == "pool":
            return fut.result()
        import ray

        return ray.get(fut)

    def first_done(self, futs: list):
        """The first of ``futs`` to finish (waits for one)."""
        if self.inline:  # the first in line, run now
            fut = futs[0]
            try:
                fut.get()
            except Exception:  # noqa: S110 - result() raises it again to the caller
                pass
            return fut
        if self.backend == "pool":
            from concurrent.futures import FIRST_COMPLETED, wait

            done, _ = wait(futs, return_when=FIRST_COMPLETED)
            return next(iter(done))
        import ray

        ready, _ = ray.wait(futs, num_returns=1)
        return ready[0]

    def as_completed(self, futs: list):
        """``futs`` in the order they finish."""
        if self.inline:
            for f in futs:
                if f.state != "cancelled":
                    yield self.first_done([f])
            return
        if self.backend == "pool":
            from concurrent.futures import as_completed

            yield from as_completed(futs)
            return
        import ray

        pending = list(futs)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            yield ready[0]

    def cancel(self, futs: list) -> None:
        """Cancel those of ``futs`` that have not started (pool; Ray's tasks end with :meth:`close`)."""
        if self.inline:
            for f in futs:
                if f.state == "pending":
                    f.state = "cancelled"
            return
        if self.backend == "pool":
            for f in futs:
                f.cancel()

    def close(self, wait: bool = False) -> None:
        """The pool shut down: with ``wait``, after the calls submitted have run (a ``with`` block's exit);
        without, at once, cancelling those not started. A Ray started here is shut down."""
        if self.inline:
            return
        if self.backend == "pool":
            self.ex.shutdown(wait=wait, cancel_futures=not wait)
        elif self._ray_started:
            import ray

            ray.shutdown()
