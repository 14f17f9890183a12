"""The on-disk cache of the isolated MoBL finger: a cached build is the first build bit for bit, entries are keyed by
what they depend on, and a cache that cannot be written or is switched off changes nothing but the time."""

import os

import mujoco
import numpy as np
import pytest

from exo_gym.model import diskcache
from exo_gym.model.hands import mobl


def _compiled(spec: mujoco.MjSpec) -> mujoco.MjModel:
    return spec.copy().compile()


def _same_model(m1: mujoco.MjModel, m2: mujoco.MjModel) -> None:
    """Every numeric array of the two compiled models equal, bit for bit."""
    n = 0
    for name in dir(m1):
        a = getattr(m1, name, None)
        if name.startswith("_") or not isinstance(a, np.ndarray) or a.dtype.kind not in "fiub":
            continue
        np.testing.assert_array_equal(a, getattr(m2, name), err_msg=name)
        n += 1
    assert n > 100  # body_pos, geom_quat, actuator_acc0, tendon_lengthspring, ...


def _clear_memo():
    mobl._isolated.cache_clear()
    mobl._myohand_facts.cache_clear()


@pytest.mark.smoke
def test_cached_build_is_the_first_build_bit_for_bit(tmp_path, monkeypatch):
    monkeypatch.setenv(diskcache.CACHE_ENV, str(tmp_path))
    _clear_memo()
    try:
        first = _compiled(mobl._isolated("index", "extrinsic"))  # derives and stores
        files = sorted(p.name for p in tmp_path.iterdir())
        assert any(f.startswith("mobl-finger-") and f.endswith(".json") for f in files), files
        _clear_memo()
        second = _compiled(mobl._isolated("index", "extrinsic"))  # read back
        _same_model(first, second)
        # and both are the in-memory isolation itself: the values the text rounds are restored at full precision
        _same_model(_compiled(mobl._isolate("index", "extrinsic")), second)
    finally:
        _clear_memo()


def test_entries_are_keyed_by_what_they_depend_on():
    k = mobl._cache_key(finger="index", muscles="all")
    assert k["mujoco"] == mujoco.__version__ and "myo_sim" in k and "source" in k
    d = diskcache.key_digest("mobl-finger", k)
    assert d == diskcache.key_digest("mobl-finger", dict(reversed(list(k.items()))))  # order does not count
    for change in ({"finger": "ring"}, {"muscles": "extrinsic"}, {"mujoco": "0.0.0"}, {"source": "x"}):
        assert diskcache.key_digest("mobl-finger", {**k, **change}) != d, change


def test_off_and_unwritable_caches_still_compute(tmp_path, monkeypatch):
    calls = []

    def compute():
        calls.append(1)
        return "value"

    monkeypatch.setenv(diskcache.CACHE_ENV, "off")
    assert diskcache.cache_dir() is None
    assert diskcache.cached_text("t", {"a": 1}, compute) == "value"
    assert diskcache.cached_text("t", {"a": 1}, compute) == "value"
    assert len(calls) == 2  # nothing stored

    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv(diskcache.CACHE_ENV, str(blocker / "sub"))
    assert diskcache.cached_text("t", {"a": 1}, compute) == "value"

    monkeypatch.setenv(diskcache.CACHE_ENV, str(tmp_path / "c"))
    assert diskcache.cached_json("j", {"a": 1}, lambda: {"x": [1, 2.5]}) == {"x": [1, 2.5]}
    assert diskcache.cached_json("j", {"a": 1}, lambda: pytest.fail("recomputed")) == {"x": [1, 2.5]}
    assert not [p for p in (tmp_path / "c").iterdir() if p.suffix == ".tmp"]  # no partial file left


def test_default_folder_follows_xdg(monkeypatch, tmp_path):
    monkeypatch.delenv(diskcache.CACHE_ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert diskcache.cache_dir() == tmp_path / "exo_gym"
    monkeypatch.setenv(diskcache.CACHE_ENV, os.fspath(tmp_path / "mine"))
    assert diskcache.cache_dir() == tmp_path / "mine"
