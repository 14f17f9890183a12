"""The settings every environment has, validated in one place (one error per bad value, naming it and its valid
range): the physics step and control period, the impairment, the recovery range, the reference preview, the
render size. What depends on the device is checked by the device (:mod:`exo_gym.devices`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from exo_gym.errors import ParameterError, check_choice, check_range, check_vector
from exo_gym.impairment import Impairment
from exo_gym.model.params import MAX_TIMESTEP_S, MIN_TIMESTEP_S
from exo_gym.patient import PATIENTS

#: the control modes: the device's actuators (the patient drives the muscles), or every actuator (seed 000)
CONTROL_MODES = ("device", "joint")


@dataclass(frozen=True)
class CommonSettings:
    """The validated settings of an environment that do not depend on its device."""

    timestep: float
    control_dt: float
    n_substeps: int
    impairment: Impairment
    recovery_range: tuple[float, float] | None
    preview_s: tuple[float, ...]


#: the largest control period
MAX_CONTROL_DT_S = 0.1


def check_control_dt(control_dt) -> float:
    """``control_dt`` checked on its own, before the default physics step is derived from it: a bad one is an
    error naming control_dt and its valid range, not the derived timestep the user did not give."""
    return check_range("control_dt", control_dt, MIN_TIMESTEP_S, MAX_CONTROL_DT_S)


def common_settings(
    *,
    recovery,
    recovery_range,
    weakness,
    hypertonia,
    spasticity,
    patient,
    control_dt,
    timestep,
    preview_s,
    task_kwargs,
    render_mode,
    render_modes,
    width,
    height,
) -> CommonSettings:
    """Validate the keyword arguments every environment has (one error per bad value, naming it and its
    valid range)."""
    check_choice("patient", patient, PATIENTS)
    timestep = check_range("timestep", timestep, MIN_TIMESTEP_S, MAX_TIMESTEP_S)  # the device may allow less (ExoEnv)
    control_dt = check_range("control_dt", control_dt, timestep, MAX_CONTROL_DT_S)
    n_sub = round(control_dt / timestep)
    if abs(n_sub * timestep - control_dt) > 1e-9:
        raise ParameterError(f"control_dt={control_dt!r} must be a multiple of timestep={timestep!r}")
    rr = None
    if recovery_range is not None:
        rr = check_vector("recovery_range", recovery_range, 2, 0.0, 1.0)
        check_range("recovery_range[1]", rr[1], rr[0], 1.0)
        rr = (rr[0], rr[1])
    impairment = Impairment(
        recovery=check_range("recovery", recovery, 0.0, 1.0),
        weakness=check_range("weakness", weakness, 0.0, 0.99),
        hypertonia=check_range("hypertonia", hypertonia, 1.0, 50.0),
        spasticity=check_range("spasticity", spasticity, 0.0, 20.0),
    )
    if render_mode is not None:
        check_choice("render_mode", render_mode, render_modes)
    for name, v in (("width", width), ("height", height)):
        ok = isinstance(v, (int, np.integer)) and not isinstance(v, bool) or (isinstance(v, float) and v.is_integer())
        if not ok or not 16 <= v <= 4096:
            raise ParameterError(f"{name}={v!r} must be an integer pixel count in [16, 4096]")
    if task_kwargs is not None and not isinstance(task_kwargs, dict):
        raise ParameterError(f"task_kwargs={task_kwargs!r} must be a dict of task parameters")
    if np.ndim(preview_s) != 1:
        raise ParameterError(f"preview_s={preview_s!r} must be a sequence of look-ahead times in [0, 2] s")
    pv = check_vector("preview_s", preview_s, len(preview_s), 0.0, 2.0)
    for i, p in enumerate(pv):
        if abs(round(p / control_dt) * control_dt - p) > 1e-9:
            raise ParameterError(f"preview_s[{i}]={p!r} must be a multiple of control_dt={control_dt!r}")
    return CommonSettings(timestep, control_dt, n_sub, impairment, rr, pv)
