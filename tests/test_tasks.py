"""Reference trajectories: analytic derivatives, seed relations, ranges, validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from exo_gym.errors import ParameterError
from exo_gym.tasks import OpenClose, Sinusoid, StepHold, make_task


@pytest.mark.parametrize("task", [Sinusoid(), OpenClose(), OpenClose(gesture="open"), OpenClose(gesture="close")])
def test_derivatives_are_analytic(task):
    t = np.linspace(0.01, task.duration_s - 0.01, 997)
    h = 1e-6
    r, rp, rm = task.reference(t), task.reference(t + h), task.reference(t - h)
    assert np.allclose((rp.q - rm.q) / (2 * h), r.qd, atol=1e-5)
    assert np.allclose((rp.qd - rm.qd) / (2 * h), r.qdd, atol=1e-3)


def test_sinusoid_follows_seed_000_eq1():
    s = Sinusoid()
    t = np.linspace(0, s.duration_s, 401)
    r = s.reference(t)
    w = 2 * math.pi * s.freq_hz
    assert np.allclose(r.q[:, 0], math.radians(30) + math.radians(25) * np.sin(w * t))
    assert np.allclose(r.q[:, 2], 2.0 / 3.0 * r.q[:, 1])  # DIP = 2/3 PIP
    # inside the range of motion
    assert np.degrees(r.q[:, 1]).min() >= 0 and np.degrees(r.q[:, 1]).max() <= 110


def test_sinusoid_outside_rom_is_rejected():
    with pytest.raises(ParameterError, match="range of motion"):
        Sinusoid(amplitude_deg=(25, 60), offset_deg=(30, 40))


def test_open_close_opens_in_2_5_s():
    oc = OpenClose()
    r = oc.reference(np.array([0.0, 2.5, oc.duration_s]))
    assert np.degrees(r.q[0]) == pytest.approx(oc.closed_deg)
    assert np.degrees(r.q[1]) == pytest.approx(oc.open_deg)
    assert np.degrees(r.q[2]) == pytest.approx(oc.closed_deg)
    assert np.allclose(oc.reference(np.array([0.0, 2.5])).qd, 0.0)


def test_step_hold_is_a_step():
    st = StepHold()
    r = st.reference(np.array([0.0, st.t_step - 1e-6, st.t_step, st.duration_s]))
    assert np.degrees(r.q[1]) == pytest.approx(st.start_deg)
    assert np.degrees(r.q[2]) == pytest.approx(st.target_deg)
    assert np.all(r.qd == 0) and st.is_step


def test_unknown_task():
    with pytest.raises(ParameterError, match="task='wave'.*valid values"):
        make_task("wave")
