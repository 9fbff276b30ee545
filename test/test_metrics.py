"""Run metrics (lff_bringup.offline.metrics) on synthetic signals with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lff_bringup.offline.metrics import (
    MetricParams,
    contact_mask,
    hf_rms,
    max_drawdown,
    perceived_port_dissipation,
    power_port_dissipation,
    summarize,
)

A = np.array


@pytest.mark.parametrize(
    "steps, expected",
    [
        # cumsum 0, 1, -2, 0, -1: the peak 1 falls to -2 -> 3
        ([1.0, -3.0, 2.0, -1.0], 3.0),
        # cumsum 0, 2, 1, 0, 5, 1: two drawdowns, 2 (2 -> 0) and 4 (5 -> 1): the largest is 4
        ([2.0, -1.0, -1.0, 5.0, -4.0], 4.0),
        ([0.5, 0.5, 0.0, 1.0], 0.0),  # never decreases
        ([-1.0], 1.0),  # a drop below the start counts from 0
        ([], 0.0),
        ([-1e-13, 1e-13], 1e-13),
    ],
)
def test_max_drawdown(steps, expected) -> None:
    assert max_drawdown(A(steps, float)) == pytest.approx(expected, rel=1e-12, abs=1e-300)


def test_hf_rms_known_answers() -> None:
    dt, window = 1e-3, 0.05  # n = 50 samples
    n = 50
    # constant: the moving average equals the signal
    assert hf_rms(np.full(1000, 3.0), dt, window) == pytest.approx(0.0, abs=1e-12)
    # a sine with a period of exactly the window: its moving average is 0, so the RMS is A / sqrt(2);
    # N = 50 m + 49 samples gives exactly m full periods of centred samples
    m = 10
    k = np.arange(n * m + n - 1)
    x = 5.0 * np.sin(2.0 * np.pi * k / n)
    assert hf_rms(x, dt, window) == pytest.approx(5.0 / math.sqrt(2.0), rel=1e-9)
    # a slow 0.5 Hz trajectory on top changes almost nothing (the window removes it)
    slow = 0.3 * np.sin(2.0 * np.pi * 0.5 * k * dt)
    assert hf_rms(x + slow, dt, window) == pytest.approx(5.0 / math.sqrt(2.0), rel=1e-3)
    # too short for one window: 0
    assert hf_rms(x[:n], dt, window) == 0.0


@pytest.mark.parametrize(
    "hold_s, expected_true",
    [
        (0.05, list(range(15, 26))),  # 0.05 s / 0.01 s = 5 samples each side of index 20
        (0.0, [20]),  # no dilation
        (0.02, list(range(18, 23))),
    ],
)
def test_contact_mask_dilation(hold_s, expected_true) -> None:
    f_e = np.zeros(50)
    f_e[20] = -2.0  # |F_e| is what counts
    f_e[40] = 1.0  # exactly the threshold is not contact
    mask = contact_mask(f_e, 0.01, MetricParams(contact_threshold_N=1.0, contact_hold_s=hold_s))
    assert np.flatnonzero(mask).tolist() == expected_true


def test_contact_mask_clips_at_the_edges() -> None:
    f_e = np.zeros(10)
    f_e[0] = f_e[9] = 5.0
    mask = contact_mask(f_e, 0.01, MetricParams(contact_hold_s=0.03))
    assert np.flatnonzero(mask).tolist() == [0, 1, 2, 3, 6, 7, 8, 9]


def test_port_dissipation_formulas() -> None:
    # perceived (eq. 7-8): alpha = 1 (M~/M = 1/2), alpha_dot = -10, M = 4, B = 2, gamma = 6, V = 0.5,
    # F_mu = 1 N, dt = 1 ms. dM~/dt = -4 (-10) / 4 = 10.
    # d = [1/2 (2 + 6) 0.25 + 1/2 * 1 * 0.5 - 1/2 * 10 * 0.25] 1e-3 = (1 + 0.25 - 1.25) 1e-3 = 0
    d = perceived_port_dissipation(A([0.5]), A([1.0]), A([-10.0]), A([6.0]), 4.0, 2.0, A([1.0]), 1e-3)
    assert d[0] == pytest.approx(0.0, abs=1e-15)
    d = perceived_port_dissipation(A([0.5]), A([1.0]), A([-10.0]), A([0.0]), 4.0, 2.0, A([1.0]), 1e-3)
    assert d[0] == pytest.approx(-0.75e-3)  # without gamma: (0.25 + 0.25 - 1.25) 1e-3
    # power (eq. 10 after the PC): ((F_h - F~_m) V + gamma V^2) dt = ((5 - 15) 0.2 + 50 * 0.04) 1e-3 = 0
    p = power_port_dissipation(A([5.0, 5.0]), A([15.0, 15.0]), A([0.2, 0.2]), A([50.0, 0.0]), 1e-3)
    np.testing.assert_allclose(p, [0.0, -2e-3], atol=1e-15)


# --------------------------------------------------------------------------------------------- summarize
DT = 1e-3
T = np.arange(2000) * DT


def _signals():
    f_e = np.where(np.arange(2000) >= 1000, 10.0, 0.0)
    # free: F_h = 1 N (error -1); contact: F_h = 8 N (error 2)
    f_h = np.where(f_e > 0.0, 8.0, 1.0)
    x = np.full(2000, 0.1)
    gamma = np.zeros(2000)
    gamma[:500] = 3.0
    return f_e, f_h, x, gamma


def _summary(**kw):
    f_e, f_h, x, gamma = _signals()
    base = dict(t=T, f_h=f_h, f_e=f_e, x_m=x, x_s=x, gamma=gamma, violation_perceived_J=0.1,
                violation_power_J=0.2, method="tdpa")
    base.update(kw)
    return summarize(**base)


def test_summarize_with_trajectory_phases() -> None:
    phase = np.arange(2000) >= 1000
    s = _summary(phase_contact=phase)
    assert s["rmse_free_N"] == pytest.approx(1.0)
    assert s["rmse_contact_N"] == pytest.approx(2.0)
    assert s["nrmse_free"] == pytest.approx(1.0 / 20.0)  # f_ref 20 N
    assert s["nrmse_contact"] == pytest.approx(2.0 / 20.0)
    assert s["peak_fe_N"] == 10.0 and s["peak_fh_N"] == 8.0
    assert s["stable"] is True
    assert s["contact_onsets"] == 1 and s["contact_episodes"] == 1
    assert s["pc_active_fraction"] == pytest.approx(0.25)
    assert s["contact_fraction"] == pytest.approx(0.5)
    assert s["phase_source"] == "trajectory"
    assert s["passivity_violation_J"] == 0.2  # tdpa: the power port


def test_summarize_with_force_threshold_phases() -> None:
    s = _summary()
    # the contact mask starts 50 samples (0.05 s) before the force does: 950 free samples with error -1;
    # contact: 50 samples with error -1 and 1000 with error 2 -> sqrt((50 + 4000) / 1050) = 1.96396
    assert s["rmse_free_N"] == pytest.approx(1.0)
    assert s["rmse_contact_N"] == pytest.approx(1.9639610121239315)
    assert s["contact_fraction"] == pytest.approx(1050 / 2000)
    assert s["phase_source"] == "force_threshold"


@pytest.mark.parametrize(
    "method, expected",
    [("model_based", 0.1), ("tdpa", 0.2), ("none", 0.2), ("full", 0.2)],
)
def test_summarize_violation_by_method(method, expected) -> None:
    assert _summary(method=method)["passivity_violation_J"] == expected


def test_summarize_instability_criteria() -> None:
    f_e, f_h, x, _ = _signals()
    # drifting past the position bound (1 m)
    assert _summary(x_m=np.linspace(0.0, 1.5, 2000))["stable"] is False
    # a non-finite signal
    bad = f_h.copy()
    bad[123] = np.nan
    assert _summary(f_h=bad)["stable"] is False
    # a chattering contact: F_e on for 10 ms, off for 10 ms -> 50 onsets in one dilated episode (> 3 x 1)
    chatter = f_e.copy()
    chatter[1000:] = np.where((np.arange(1000) // 10) % 2 == 0, 10.0, 0.0)
    s = _summary(f_e=chatter)
    assert s["contact_episodes"] == 1 and s["contact_onsets"] == 50
    assert s["stable"] is False
    # a sustained 20 Hz coupling-force oscillation of 5 N amplitude: RMS 3.54 N > 2 N
    f_c = 5.0 * np.sin(2.0 * np.pi * 20.0 * T)
    s = _summary(f_c=f_c)
    assert s["hf_coupling_force_rms_N"] == pytest.approx(5.0 / math.sqrt(2.0), rel=0.02)
    assert s["stable"] is False
    assert _summary(f_c=np.full(2000, 7.0))["stable"] is True  # a constant force is no oscillation
