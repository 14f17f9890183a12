"""The one runner of sweeps and design studies (exo_gym/experiments/runner.py): with one worker it runs the calls in
this process, lazily and in order, with a pool's semantics (pickled arguments, exceptions at result(), cancel)."""

import math

import pytest

from exo_gym.errors import ParameterError
from exo_gym.experiments.runner import Runner


def _append_one(items):
    items.append(1)
    return len(items)


def _fail(x):
    raise ValueError(f"bad {x}")


def test_one_worker_runs_inline_in_order_and_lazily():
    calls = []

    def fn(x):  # a closure: a spawn pool could not even pickle it
        calls.append(x)
        return x * x

    r = Runner(fn, "pool", workers=1)
    assert r.inline and r.ex is None
    futs = [r.submit(x) for x in range(4)]
    assert calls == []  # nothing runs before its result is asked for
    got = []
    for f in r.as_completed(futs):
        got.append(r.result(f))
        if len(got) == 2:
            r.cancel(futs)  # e.g. Ctrl-C: the rest never run
            break
    assert got == [0, 1] and calls == [0, 1]
    assert list(r.as_completed(futs)) == futs[:2]  # the cancelled ones are not handed out
    with pytest.raises(RuntimeError, match="cancelled"):
        r.result(futs[3])
    r.close(wait=True)


def test_inline_calls_get_copies_and_raise_at_result():
    r = Runner(_append_one, "pool", workers=1)
    mine = [0]
    f = r.submit(mine)
    assert r.result(f) == 2 and mine == [0]  # the call's list was a copy, as a worker's would be
    assert r.result(f) == 2  # computed once
    bad = Runner(_fail, "pool", workers=1)
    g = bad.submit(3)
    assert bad.first_done([g]) is g  # finished (failed), not raised here ...
    with pytest.raises(ValueError, match="bad 3"):
        bad.result(g)  # ... but at result(), as a pool's future


def test_two_workers_are_a_real_pool():
    r = Runner(math.factorial, "pool", workers=2)
    try:
        assert not r.inline and r.ex is not None
        futs = [r.submit(n) for n in (3, 4, 5)]
        assert sorted(r.result(f) for f in r.as_completed(futs)) == [6, 24, 120]
    finally:
        r.close(wait=True)


def test_unknown_backend_is_refused_by_name():
    with pytest.raises(ParameterError, match="backend='threads' is unknown"):
        Runner(math.sqrt, "threads")
