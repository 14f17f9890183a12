"""Validation helpers: every bad input becomes one clear ``ParameterError``.

The message always names the parameter, the offending value and the valid range, so the CLI can print
it on one line and exit with status 2.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence


class ParameterError(ValueError):
    """A user-facing parameter is invalid (name, value and valid range are in the message)."""


class MuJoCoWarning(RuntimeWarning):
    """A warning MuJoCo's C library raised (e.g. an unstable simulation), routed through Python's warnings."""


#: MuJoCo's last warning texts (newest last, at most 16), kept by :func:`route_mujoco_warnings`' handler
MUJOCO_MESSAGES: list[str] = []


def _keep_message(msg: str) -> None:
    """MuJoCo's warning handler: stores the text and returns. It runs inside MuJoCo's C code, so it must never
    raise (a Python warning there, under ``-W error``, would abort the process); the env reports the warning
    from MuJoCo's counters after the step (:func:`report_mujoco_warnings`)."""
    MUJOCO_MESSAGES.append(str(msg))
    del MUJOCO_MESSAGES[:-16]


def route_mujoco_warnings() -> None:
    """Keep MuJoCo's warnings out of stdout and ``./MUJOCO_LOG.TXT`` in the user's working folder (called before
    the first model is built; only if nobody installed a handler of their own): the text is stored, and
    :func:`report_mujoco_warnings` turns MuJoCo's warning counters into Python warnings after a step."""
    import mujoco

    if mujoco.get_mju_user_warning() is None:
        mujoco.set_mju_user_warning(_keep_message)


def report_mujoco_warnings(stats, seen: tuple[int, ...] | None, where: str = "") -> tuple[int, ...]:
    """Python :class:`MuJoCoWarning` for each kind of MuJoCo warning whose counter grew since ``seen`` (the counts
    this returned last time; None: zeros, as after ``mj_resetData``), with MuJoCo's last text; returns the counts
    now. ``stats``: ``data.warning``'s entries, one per ``mjtWarning`` (live views: a caller that keeps them reads
    the counters without rebuilding ``data.warning``, ~100 us). Called outside MuJoCo (after a step), as MuJoCo's
    own ``rollout`` module reads the counters, so ``python -W error`` makes it an exception instead of an abort."""
    import warnings

    import mujoco

    counts = tuple(int(w.number) for w in stats)
    seen = seen or (0,) * len(counts)
    grew = [(i, c - s) for i, (c, s) in enumerate(zip(counts, seen)) if c > s]
    if grew:
        kinds = ", ".join(f"{mujoco.mjtWarning(i).name} x{n}" for i, n in grew)
        last = f": {MUJOCO_MESSAGES[-1]}" if MUJOCO_MESSAGES else ""
        warnings.warn(f"MuJoCo{' at ' + where if where else ''} ({kinds}){last}", MuJoCoWarning, stacklevel=3)
    return counts


def check_range(name: str, value: float, lo: float, hi: float, *, lo_open: bool = False) -> float:
    """Return ``float(value)`` if a finite real number (not a bool, not a string) within [lo, hi] (or (lo, hi]
    when ``lo_open``)."""
    if isinstance(value, (bool, str, bytes)) or isinstance(value, complex):
        raise ParameterError(f"{name}={value!r} is not a number; valid range is {_fmt_range(lo, hi, lo_open)}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name}={value!r} is not a number; valid range is {_fmt_range(lo, hi, lo_open)}") from None
    if not math.isfinite(v) or v > hi or v < lo or (lo_open and v == lo):
        raise ParameterError(f"{name}={value!r} is out of range; valid range is {_fmt_range(lo, hi, lo_open)}")
    return v


def check_int(name: str, value, lo: int) -> int:
    """Return ``int(value)`` if a whole number (not a bool, not a string) >= ``lo``."""
    try:
        ok = not isinstance(value, (bool, str, bytes)) and int(value) == value and value >= lo
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok:
        raise ParameterError(f"{name}={value!r} must be an integer >= {lo}")
    return int(value)


def check_positive(name: str, value: float, *, allow_zero: bool = False) -> float:
    """Return ``float(value)`` if finite and > 0 (>= 0 with ``allow_zero``)."""
    return check_range(name, value, 0.0, math.inf, lo_open=not allow_zero)


def check_choice(name: str, value: str, choices: Iterable[str]) -> str:
    """Return ``value`` if it is one of ``choices``."""
    choices = list(choices)
    if value not in choices:
        raise ParameterError(f"{name}={value!r} is unknown; valid values are {', '.join(map(repr, choices))}")
    return value


def check_vector(name: str, values: Sequence[float], n: int, lo: float, hi: float) -> tuple[float, ...]:
    """Return a tuple of ``n`` floats, each finite and within [lo, hi]."""
    try:
        vals = tuple(float(v) for v in values)
    except (TypeError, ValueError):
        raise ParameterError(f"{name}={values!r} must be {n} numbers in {_fmt_range(lo, hi, False)}") from None
    if len(vals) != n:
        raise ParameterError(f"{name}={values!r} must have exactly {n} values (got {len(vals)})")
    for i, v in enumerate(vals):
        check_range(f"{name}[{i}]", v, lo, hi)
    return vals


def _fmt_range(lo: float, hi: float, lo_open: bool) -> str:
    left = "(" if lo_open else "["
    right = ")" if math.isinf(hi) else "]"
    hi_s = "inf" if math.isinf(hi) else f"{hi:g}"
    return f"{left}{lo:g}, {hi_s}{right}"
