"""Tests for exo_gym.metrics, checked against analytic signals."""

import numpy as np
import pytest

from exo_gym.metrics import (
    actuator_stats,
    effort,
    force_peak_n,
    force_rms_n,
    max_error_deg,
    overshoot_pct,
    rise_time_s,
    rmse_deg,
    settling_time_s,
    steady_state_error_deg,
    step_metrics,
)


# --------------------------------------------------------------------------
# analytic signals
# --------------------------------------------------------------------------
def second_order_step(t, zeta, wn=1.0):
    """Unit step response of an underdamped 2nd-order system (0 < zeta < 1)."""
    wd = wn * np.sqrt(1.0 - zeta**2)
    phi = np.arccos(zeta)
    return 1.0 - np.exp(-zeta * wn * t) / np.sqrt(1.0 - zeta**2) * np.sin(wd * t + phi)


def first_order_step(t, tau):
    return 1.0 - np.exp(-t / tau)


TAU = 0.3
T_FINE = np.linspace(0.0, 5.0, 50001)  # dt = 1e-4 s


# --------------------------------------------------------------------------
# overshoot
# --------------------------------------------------------------------------
@pytest.mark.parametrize("zeta", [0.1, 0.3, 0.5, 0.7, 0.9])
def test_overshoot_second_order_matches_analytic(zeta):
    t = np.linspace(0.0, 30.0, 300001)
    y = second_order_step(t, zeta)
    expected = 100.0 * np.exp(-zeta * np.pi / np.sqrt(1.0 - zeta**2))
    got = overshoot_pct(t, y, 0.0, 1.0)
    assert isinstance(got, float)
    assert got == pytest.approx(expected, rel=1e-6, abs=1e-9)


@pytest.mark.parametrize("zeta", [0.2, 0.6])
def test_overshoot_second_order_downward_and_scaled(zeta):
    t = np.linspace(0.0, 30.0, 300001)
    y0, yf = 2.0, -1.0  # downward step of size 3
    y = y0 + (yf - y0) * second_order_step(t, zeta)
    expected = 100.0 * np.exp(-zeta * np.pi / np.sqrt(1.0 - zeta**2))
    assert overshoot_pct(t, y, y0, yf) == pytest.approx(expected, rel=1e-6)


def test_overshoot_zero_for_first_order_both_directions():
    y = first_order_step(T_FINE, TAU)
    assert overshoot_pct(T_FINE, y, 0.0, 1.0) == 0.0
    assert overshoot_pct(T_FINE, 1.0 - y, 1.0, 0.0) == 0.0


def test_overshoot_ignores_undershoot_below_start():
    # dips the wrong way (below y0) first, never exceeds y_final
    t = np.linspace(0.0, 1.0, 11)
    y = np.array([0.0, -0.5, -0.2, 0.3, 0.6, 0.8, 0.9, 0.95, 1.0, 1.0, 1.0])
    assert overshoot_pct(t, y, 0.0, 1.0) == 0.0


def test_overshoot_zero_step_raises():
    t = np.linspace(0.0, 1.0, 5)
    with pytest.raises(ValueError, match="y_final"):
        overshoot_pct(t, np.zeros(5), 0.5, 0.5)


# --------------------------------------------------------------------------
# rise time
# --------------------------------------------------------------------------
def test_rise_time_first_order():
    y = first_order_step(T_FINE, TAU)
    assert rise_time_s(T_FINE, y, 0.0, 1.0) == pytest.approx(TAU * np.log(9.0), abs=1e-7)


def test_rise_time_first_order_downward_same_value():
    y0, yf = 2.0, -1.0
    y = y0 + (yf - y0) * first_order_step(T_FINE, TAU)
    assert rise_time_s(T_FINE, y, y0, yf) == pytest.approx(TAU * np.log(9.0), abs=1e-7)


def test_rise_time_custom_fractions():
    y = first_order_step(T_FINE, TAU)
    # 5 % -> 95 %: tau * ln(0.95 / 0.05) = tau * ln 19
    got = rise_time_s(T_FINE, y, 0.0, 1.0, lo=0.05, hi=0.95)
    assert got == pytest.approx(TAU * np.log(19.0), abs=1e-7)


def test_rise_time_interpolates_between_coarse_samples():
    t = np.arange(11.0)
    y = t.copy()  # ramp 0 -> 10; 10 % at t=1, 90 % at t=9
    assert rise_time_s(t, y, 0.0, 10.0) == pytest.approx(8.0, abs=1e-12)
    # non-uniform samples: linear interpolation still exact on a ramp
    t2 = np.array([0.0, 0.35, 2.0, 7.5, 9.3, 10.0])
    assert rise_time_s(t2, t2 * 2.0, 0.0, 20.0) == pytest.approx(8.0, abs=1e-12)
    # the answer must not simply snap to samples
    t3 = np.array([0.0, 3.0, 6.0, 10.0])
    assert rise_time_s(t3, t3, 0.0, 10.0) == pytest.approx(8.0, abs=1e-12)


def test_rise_time_nan_if_hi_never_reached():
    y = 0.85 * first_order_step(T_FINE, TAU)
    assert np.isnan(rise_time_s(T_FINE, y, 0.0, 1.0))


def test_rise_time_invalid_fractions_raise():
    y = first_order_step(T_FINE, TAU)
    with pytest.raises(ValueError, match="lo"):
        rise_time_s(T_FINE, y, 0.0, 1.0, lo=0.9, hi=0.1)
    with pytest.raises(ValueError, match="hi"):
        rise_time_s(T_FINE, y, 0.0, 1.0, lo=0.1, hi=1.5)
    with pytest.raises(ValueError, match="y_final"):
        rise_time_s(T_FINE, y, 1.0, 1.0)


# --------------------------------------------------------------------------
# settling time
# --------------------------------------------------------------------------
def test_settling_time_first_order():
    y = first_order_step(T_FINE, TAU)
    assert settling_time_s(T_FINE, y, 0.0, 1.0) == pytest.approx(TAU * np.log(50.0), abs=1e-7)
    # 5 % band: tau * ln 20
    assert settling_time_s(T_FINE, y, 0.0, 1.0, band=0.05) == pytest.approx(TAU * np.log(20.0), abs=1e-7)


def test_settling_time_first_order_downward_same_value():
    y0, yf = 2.0, -1.0
    y = y0 + (yf - y0) * first_order_step(T_FINE, TAU)
    assert settling_time_s(T_FINE, y, y0, yf) == pytest.approx(TAU * np.log(50.0), abs=1e-7)


def test_settling_time_interpolates_last_crossing():
    t = np.arange(11.0)
    y = t.copy()  # 2 % of 10 = 0.2 -> enters band at y = 9.8, t = 9.8
    assert settling_time_s(t, y, 0.0, 10.0) == pytest.approx(9.8, abs=1e-12)


def test_settling_time_uses_last_exit_not_first_entry():
    # enters band, leaves it from above (overshoot), then re-enters
    t = np.arange(8.0)
    y = np.array([0.0, 0.5, 0.99, 1.0, 1.10, 1.04, 1.0, 1.0])
    # band 0.02: last outside sample at t=5 (dev +0.04), next dev 0 -> 5.5
    assert settling_time_s(t, y, 0.0, 1.0) == pytest.approx(5.5, abs=1e-12)


@pytest.mark.parametrize("zeta", [0.2, 0.5])
def test_settling_time_second_order_consistent(zeta):
    t = np.linspace(0.0, 60.0, 60001)
    y = second_order_step(t, zeta)
    ts = settling_time_s(t, y, 0.0, 1.0)
    assert np.isfinite(ts)
    after = t > ts + 1e-9
    assert np.all(np.abs(y[after] - 1.0) <= 0.02)
    # the last sample before ts is outside the band
    k = np.flatnonzero(t <= ts)[-1]
    assert abs(y[k] - 1.0) > 0.02
    # loose check against the envelope estimate of the settling time
    envelope = -np.log(0.02 * np.sqrt(1.0 - zeta**2)) / zeta
    assert ts <= envelope + 1e-9
    assert ts > 0.5 * envelope


def test_settling_time_always_in_band_returns_t0():
    t = np.linspace(0.5, 2.0, 16)
    y = np.full(16, 1.01)
    assert settling_time_s(t, y, 0.0, 1.0) == 0.5


def test_settling_time_nan_if_not_settled():
    y = first_order_step(T_FINE[:5000], TAU)  # stops at t = 0.5 s < tau ln 50
    assert np.isnan(settling_time_s(T_FINE[:5000], y, 0.0, 1.0))


def test_settling_time_invalid_band_raises():
    y = first_order_step(T_FINE, TAU)
    with pytest.raises(ValueError, match="band"):
        settling_time_s(T_FINE, y, 0.0, 1.0, band=0.0)
    with pytest.raises(ValueError, match="y_final"):
        settling_time_s(T_FINE, y, 1.0, 1.0)


# --------------------------------------------------------------------------
# step_metrics
# --------------------------------------------------------------------------
def test_step_metrics_per_joint():
    t = np.linspace(0.0, 30.0, 300001)
    zeta = 0.4
    q0 = np.array([0.1, 1.2, 0.3])
    qf = np.array([0.9, 0.2, 0.3])  # up, down, zero step
    q = np.empty((t.size, 3))
    q[:, 0] = q0[0] + (qf[0] - q0[0]) * first_order_step(t, TAU)
    q[:, 1] = q0[1] + (qf[1] - q0[1]) * second_order_step(t, zeta)
    q[:, 2] = 0.3 + 0.01 * np.sin(t)
    m = step_metrics(t, q, qf, q0)
    assert set(m) >= {"overshoot_pct", "rise_time_s", "settling_time_s"}
    for key in ("overshoot_pct", "rise_time_s", "settling_time_s"):
        assert m[key].shape == (3,)
        assert np.isnan(m[key][2])
    assert m["overshoot_pct"][0] == 0.0
    assert m["rise_time_s"][0] == pytest.approx(TAU * np.log(9.0), abs=1e-6)
    assert m["settling_time_s"][0] == pytest.approx(TAU * np.log(50.0), abs=1e-6)
    expected_os = 100.0 * np.exp(-zeta * np.pi / np.sqrt(1.0 - zeta**2))
    assert m["overshoot_pct"][1] == pytest.approx(expected_os, rel=1e-6)
    assert m["rise_time_s"][1] == pytest.approx(rise_time_s(t, q[:, 1], q0[1], qf[1]))
    assert m["settling_time_s"][1] == pytest.approx(settling_time_s(t, q[:, 1], q0[1], qf[1]))


def test_step_metrics_shape_errors():
    t = np.linspace(0.0, 1.0, 11)
    q = np.zeros((11, 2))
    with pytest.raises(ValueError, match="q0"):
        step_metrics(t, q, np.ones(2), np.zeros(3))
    with pytest.raises(ValueError, match="q_ref_final"):
        step_metrics(t, q, np.ones(3), np.zeros(2))
    with pytest.raises(ValueError, match="t"):
        step_metrics(t[:-1], q, np.ones(2), np.zeros(2))


# --------------------------------------------------------------------------
# tracking error
# --------------------------------------------------------------------------
def test_rmse_and_max_error_sinusoid_whole_periods():
    w = 2.0 * np.pi * 1.5
    period = 2.0 * np.pi / w
    t = np.linspace(0.0, 4 * period, 4 * 400, endpoint=False)
    amps = np.array([0.2, 0.05])
    q_ref = np.column_stack([np.cos(t), 0.3 * t])
    q = q_ref + amps * np.sin(w * t)[:, None]
    np.testing.assert_allclose(rmse_deg(q, q_ref), np.degrees(amps / np.sqrt(2.0)), rtol=1e-12)
    np.testing.assert_allclose(max_error_deg(q, q_ref), np.degrees(amps), rtol=1e-12)
    # symmetric in its arguments
    np.testing.assert_allclose(rmse_deg(q_ref, q), rmse_deg(q, q_ref))


def test_rmse_constant_offset_and_constant_reference():
    q = np.full((50, 2), 0.1) + np.array([0.0, -0.2])
    ref = np.array([0.0, 0.0])
    np.testing.assert_allclose(rmse_deg(q, ref), np.degrees([0.1, 0.1]), rtol=1e-12)
    np.testing.assert_allclose(max_error_deg(q, ref), np.degrees([0.1, 0.1]), rtol=1e-12)
    # one radian is ~57.3 degrees (degrees out, not radians)
    assert rmse_deg(np.ones((3, 1)), np.zeros((3, 1)))[0] == pytest.approx(180.0 / np.pi)


def test_max_error_picks_largest_absolute_value():
    q = np.array([[0.0, 0.1], [-0.3, 0.2], [0.1, -0.25]])
    np.testing.assert_allclose(max_error_deg(q, np.zeros_like(q)), np.degrees([0.3, 0.25]))


def test_steady_state_error_final_window():
    t = np.arange(201) * 0.01  # 0 .. 2 s
    q_ref = np.zeros((201, 2))
    q = np.empty((201, 2))
    q[:, 0] = np.where(t < 1.5 - 1e-6, 0.5, 0.02)
    q[:, 1] = np.where(t < 1.5 - 1e-6, 0.5, -0.04)  # sign ignored
    np.testing.assert_allclose(steady_state_error_deg(t, q, q_ref, window_s=0.5), np.degrees([0.02, 0.04]), rtol=1e-12)
    # window larger than the record: mean over everything
    full = steady_state_error_deg(t, q, q_ref, window_s=10.0)
    np.testing.assert_allclose(full, np.degrees(np.mean(np.abs(q), axis=0)), rtol=1e-12)
    # the default window is 0.5 s
    np.testing.assert_allclose(steady_state_error_deg(t, q, q_ref), np.degrees([0.02, 0.04]))


def test_steady_state_error_of_first_order_response():
    t = T_FINE
    q = np.column_stack([first_order_step(t, TAU)])
    q_ref = np.ones((t.size, 1))
    # analytic mean of exp(-t/tau) over [4.5, 5]
    expected = TAU * (np.exp(-4.5 / TAU) - np.exp(-5.0 / TAU)) / 0.5
    got = steady_state_error_deg(t, q, q_ref, window_s=0.5)
    assert got[0] == pytest.approx(np.degrees(expected), rel=1e-3)


def test_tracking_error_input_validation():
    q = np.zeros((10, 2))
    with pytest.raises(ValueError, match="q_ref"):
        rmse_deg(q, np.zeros((10, 3)))
    with pytest.raises(ValueError, match="q_ref"):
        max_error_deg(q, np.zeros((9, 2)))
    with pytest.raises(ValueError, match="q"):
        rmse_deg(np.zeros(10), np.zeros(10))
    with pytest.raises(ValueError, match="empty"):
        rmse_deg(np.zeros((0, 2)), np.zeros((0, 2)))
    bad = q.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="finite"):
        rmse_deg(bad, q)
    bad[3, 1] = np.inf
    with pytest.raises(ValueError, match="q_ref"):
        max_error_deg(q, bad)
    t = np.linspace(0.0, 1.0, 10)
    with pytest.raises(ValueError, match="window_s"):
        steady_state_error_deg(t, q, q, window_s=0.0)
    with pytest.raises(ValueError, match="t"):
        steady_state_error_deg(t[:-1], q, q)


# --------------------------------------------------------------------------
# generic time / signal validation
# --------------------------------------------------------------------------
@pytest.mark.parametrize("fn", [overshoot_pct, rise_time_s, settling_time_s])
def test_step_functions_validate_inputs(fn):
    t = np.linspace(0.0, 1.0, 5)
    y = np.linspace(0.0, 1.0, 5)
    with pytest.raises(ValueError, match="increasing"):
        fn(np.array([0.0, 0.1, 0.1, 0.2, 0.3]), y, 0.0, 1.0)
    with pytest.raises(ValueError, match="increasing"):
        fn(t[::-1], y, 0.0, 1.0)
    with pytest.raises(ValueError, match="t"):
        fn(t[:4], y, 0.0, 1.0)
    with pytest.raises(ValueError, match="y"):
        fn(t, np.array([0.0, np.nan, 0.5, 1.0, 1.0]), 0.0, 1.0)
    with pytest.raises(ValueError, match="empty"):
        fn(np.array([]), np.array([]), 0.0, 1.0)
    with pytest.raises(ValueError, match="y"):
        fn(t, np.zeros((5, 2)), 0.0, 1.0)
    with pytest.raises(ValueError, match="y0"):
        fn(t, y, np.array([0.0, 1.0]), 1.0)
    with pytest.raises(ValueError, match="y_final"):
        fn(t, y, 0.0, np.inf)


# --------------------------------------------------------------------------
# forces
# --------------------------------------------------------------------------
def test_force_constant_vectors():
    f = np.zeros((20, 2, 3))
    f[:, 0] = [3.0, 4.0, 0.0]  # |f| = 5
    f[:, 1] = [0.0, -1.0, 2.0]  # |f| = sqrt 5
    np.testing.assert_allclose(force_peak_n(f), [5.0, np.sqrt(5.0)], rtol=1e-12)
    np.testing.assert_allclose(force_rms_n(f), [5.0, np.sqrt(5.0)], rtol=1e-12)


def test_force_sinusoidal_vectors_whole_periods():
    w = 2.0 * np.pi * 2.0
    t = np.linspace(0.0, 3.0, 3 * 2 * 100, endpoint=False)  # 6 whole periods
    direction = np.array([1.0, 2.0, -2.0]) / 3.0
    amps = np.array([4.0, 0.5])
    f = amps[None, :, None] * np.sin(w * t)[:, None, None] * direction[None, None, :]
    np.testing.assert_allclose(force_peak_n(f), amps, rtol=1e-12)
    np.testing.assert_allclose(force_rms_n(f), amps / np.sqrt(2.0), rtol=1e-12)
    # scalar (T, K) input, signed: same answers
    mags = amps[None, :] * np.sin(w * t)[:, None]
    np.testing.assert_allclose(force_peak_n(mags), amps, rtol=1e-12)
    np.testing.assert_allclose(force_rms_n(mags), amps / np.sqrt(2.0), rtol=1e-12)


def test_force_rms_differs_from_mean_and_peak():
    f = np.array([[0.0], [0.0], [0.0], [2.0]])  # (T, K) magnitudes
    assert force_peak_n(f)[0] == pytest.approx(2.0)
    assert force_rms_n(f)[0] == pytest.approx(1.0)  # sqrt(4 / 4)


def test_force_input_validation():
    with pytest.raises(ValueError, match="f"):
        force_peak_n(np.zeros((10, 2, 2)))
    with pytest.raises(ValueError, match="f"):
        force_rms_n(np.zeros(10))
    with pytest.raises(ValueError, match="empty"):
        force_peak_n(np.zeros((0, 2, 3)))
    bad = np.zeros((4, 1, 3))
    bad[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        force_rms_n(bad)


# --------------------------------------------------------------------------
# actuators / effort
# --------------------------------------------------------------------------
def test_actuator_stats_constants_and_peak():
    force = np.tile([10.0, 2.5, 0.0], (30, 1))
    force[7, 1] = 6.0  # one spike on actuator 1
    exc = np.tile([0.5, 0.2, 0.0], (30, 1))
    s = actuator_stats(force, exc)
    assert set(s) == {"force_mean_n", "force_peak_n", "excitation_mean"}
    np.testing.assert_allclose(s["force_mean_n"], [10.0, 2.5 + 3.5 / 30, 0.0], rtol=1e-12)
    np.testing.assert_allclose(s["force_peak_n"], [10.0, 6.0, 0.0], rtol=1e-12)
    np.testing.assert_allclose(s["excitation_mean"], [0.5, 0.2, 0.0], rtol=1e-12)
    for v in s.values():
        assert v.shape == (3,)


def test_actuator_stats_validation():
    with pytest.raises(ValueError, match="excitation"):
        actuator_stats(np.zeros((5, 2)), np.zeros((5, 3)))
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        actuator_stats(np.zeros((5, 2)), np.full((5, 2), 1.2))
    with pytest.raises(ValueError, match="excitation"):
        actuator_stats(np.zeros((5, 2)), np.full((5, 2), -0.1))
    with pytest.raises(ValueError, match="force_n"):
        actuator_stats(np.zeros(5), np.zeros(5))
    with pytest.raises(ValueError, match="force_n"):
        actuator_stats(np.full((5, 2), np.nan), np.zeros((5, 2)))


def test_effort_constants_and_alternating():
    u = np.tile([0.5, 0.2, 1.0], (40, 1))
    assert effort(u, 0.002) == pytest.approx(0.25 + 0.04 + 1.0, rel=1e-12)
    # the result does not depend on dt for a fixed sample sequence
    assert effort(u, 0.1) == pytest.approx(effort(u, 0.002), rel=1e-12)
    alt = np.tile([[0.0], [1.0]], (25, 1))  # half the time at 1
    assert effort(alt, 0.01) == pytest.approx(0.5, rel=1e-12)
    assert effort(alt[:, 0], 0.01) == pytest.approx(0.5, rel=1e-12)  # 1-D input
    assert isinstance(effort(u, 0.01), float)


def test_effort_validation():
    u = np.zeros((10, 2))
    with pytest.raises(ValueError, match="dt"):
        effort(u, 0.0)
    with pytest.raises(ValueError, match="dt"):
        effort(u, np.nan)
    with pytest.raises(ValueError, match="excitation"):
        effort(np.zeros((0, 2)), 0.01)
    with pytest.raises(ValueError, match="excitation"):
        effort(np.zeros((4, 2, 2)), 0.01)
