"""Gain schedules alpha(F_e) (paper Sec. 3.1, Fig. 8, eq. 3) against hand-computed values.

eq. 3: alpha(F_e) = alpha_max / (1 + exp(k (|F_e| - F_e0)))
       d alpha / d|F_e| = -k alpha_max s (1 - s),  s = 1 / (1 + exp(k (|F_e| - F_e0)))
Fig. 8 left: alpha = alpha_max * clip(1 - |F_e| / F_e_max, 0, 1).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lff_master.core.gain_schedule import SCHEDULES, GainScheduleParams, ScheduleError, evaluate_alpha

PAPER = GainScheduleParams(kind="logistic", alpha_max=1.4, k_per_N=1.0, f_e0_N=10.0)


def _alpha(params: GainScheduleParams, f_e: float) -> tuple[float, float]:
    a, d = evaluate_alpha(params, np.array([f_e]))
    assert a.shape == (1,) and d.shape == (1,)
    return float(a[0]), float(d[0])


# --------------------------------------------------------------------------------------------- logistic
@pytest.mark.parametrize(
    "alpha_max, k, f_e0, f_e, expected",
    [
        # F_e = F_e0: exp(0) = 1 -> alpha_max / 2 = 0.7 (the paper: alpha_max is twice the gain at F_e0)
        (1.4, 1.0, 10.0, 10.0, 0.7),
        # |F_e| is used: F_e = -F_e0 gives the same midpoint value
        (1.4, 1.0, 10.0, -10.0, 0.7),
        # F_e = 0: 1.4 / (1 + e^-10) = 1.4 / 1.0000453999 = 1.39993644298
        (1.4, 1.0, 10.0, 0.0, 1.3999364429838166),
        # F_e = 20: 1.4 / (1 + e^10) = 1.4 / 22027.4657948 = 6.35570161834e-5
        (1.4, 1.0, 10.0, 20.0, 6.355701618340814e-05),
        # F_e = F_e0 + ln 3 / k: exp(u) = 3 -> alpha_max / 4 = 0.35
        (1.4, 1.0, 10.0, 10.0 + math.log(3.0), 0.35),
        # k = 0.5, F_e0 = 4, F_e = 6: u = 1 -> 1.4 / (1 + e) = 1.4 / 3.718281828 = 0.37651798992
        (1.4, 0.5, 4.0, 6.0, 0.3765179899179932),
        # F_e0 = 0 (allowed): alpha(0) = alpha_max / 2
        (2.0, 3.0, 0.0, 0.0, 1.0),
        # huge force: exp argument clipped at 700 -> 1.4 / (1 + e^700) ~ 1.4e-304, i.e. 0 to any tolerance
        (1.4, 1.0, 10.0, 1e9, 0.0),
        # huge negative force: |F_e| is huge too
        (1.4, 1.0, 10.0, -1e9, 0.0),
    ],
)
def test_logistic_values(alpha_max: float, k: float, f_e0: float, f_e: float, expected: float) -> None:
    params = GainScheduleParams(kind="logistic", alpha_max=alpha_max, k_per_N=k, f_e0_N=f_e0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow in exp for huge forces
        alpha, _ = _alpha(params, f_e)
    assert alpha == pytest.approx(expected, rel=1e-12, abs=1e-300)


def test_logistic_large_steep_limit_is_alpha_max_at_rest() -> None:
    # k (|0| - F_e0) = -700 clipped: 1.4 / (1 + e^-700) = 1.4 to double precision
    params = GainScheduleParams(kind="logistic", alpha_max=1.4, k_per_N=100.0, f_e0_N=500.0)
    assert _alpha(params, 0.0)[0] == 1.4


@pytest.mark.parametrize(
    "f_e, expected_derivative",
    [
        # at the midpoint s = 1/2: d alpha/dF_e = -k alpha_max / 4 = -0.35 (sign of F_e for negative forces)
        (10.0, -0.35),
        (-10.0, 0.35),
        # F_e = 5: s = 1/(1+e^-5) = 0.99330714908, -1.4 s (1-s) = -0.00930727934
        (5.0, -0.009307279339106045),
        # F_e = 0: per-axis derivative uses sign(0) = 0 (the kink of |F_e|)
        (0.0, 0.0),
    ],
)
def test_logistic_derivative_hand(f_e: float, expected_derivative: float) -> None:
    assert _alpha(PAPER, f_e)[1] == pytest.approx(expected_derivative, rel=1e-10)


@pytest.mark.parametrize("f_e", [-25.0, -10.0, -3.3, 0.7, 5.0, 9.0, 10.0, 11.5, 14.0, 30.0])
@pytest.mark.parametrize("k", [0.2, 1.0, 3.0])
def test_logistic_derivative_matches_finite_difference(f_e: float, k: float) -> None:
    params = GainScheduleParams(kind="logistic", alpha_max=1.4, k_per_N=k, f_e0_N=10.0)
    h = 1e-6
    # central difference of alpha(F_e): error O(h^2 alpha''') ~ 1e-12
    fd = (_alpha(params, f_e + h)[0] - _alpha(params, f_e - h)[0]) / (2.0 * h)
    assert _alpha(params, f_e)[1] == pytest.approx(fd, rel=1e-6, abs=1e-9)


# ----------------------------------------------------------------------------------------------- linear
LINEAR = GainScheduleParams(kind="linear", alpha_max=1.4, f_e_max_N=30.0)


@pytest.mark.parametrize(
    "f_e, expected_alpha, expected_derivative",
    [
        (0.0, 1.4, 0.0),  # F_e = 0: alpha_max; derivative sign(0) * ... = 0
        (15.0, 0.7, -1.4 / 30.0),  # halfway: 1.4 (1 - 15/30) = 0.7, slope -alpha_max / F_e_max = -0.046667
        (-15.0, 0.7, 1.4 / 30.0),  # |F_e|: same value, slope mirrored
        (3.0, 1.26, -1.4 / 30.0),  # 1.4 (1 - 0.1) = 1.26
        (30.0, 0.0, 0.0),  # F_e_max: reaches 0 (ratio = 1 is outside the sloped part)
        (45.0, 0.0, 0.0),  # clipped at 0 beyond F_e_max, flat
        (-1e6, 0.0, 0.0),  # clipped
    ],
)
def test_linear_schedule_with_clipping(f_e: float, expected_alpha: float, expected_derivative: float) -> None:
    alpha, dalpha = _alpha(LINEAR, f_e)
    assert alpha == pytest.approx(expected_alpha, rel=1e-12, abs=1e-15)
    assert dalpha == pytest.approx(expected_derivative, rel=1e-12, abs=1e-15)


@pytest.mark.parametrize("f_e", [-29.0, -12.0, -0.5, 0.5, 7.0, 29.0])
def test_linear_derivative_matches_finite_difference(f_e: float) -> None:
    h = 1e-6
    fd = (_alpha(LINEAR, f_e + h)[0] - _alpha(LINEAR, f_e - h)[0]) / (2.0 * h)
    assert _alpha(LINEAR, f_e)[1] == pytest.approx(fd, rel=1e-6)


# --------------------------------------------------------------------------------------- none, constant
@pytest.mark.parametrize(
    "kind, alpha_max, f_e, expected",
    [
        ("none", 1.4, 0.0, 0.0),
        ("none", 1.4, 50.0, 0.0),
        ("constant", 1.4, 0.0, 1.4),
        ("constant", 1.4, 50.0, 1.4),  # constant alpha ignores the contact force (Fig. 7)
        ("constant", 0.0, 5.0, 0.0),
        ("logistic", 0.0, 0.0, 0.0),  # alpha_max = 0 disables every schedule
        ("linear", 0.0, 0.0, 0.0),
    ],
)
def test_none_and_constant(kind: str, alpha_max: float, f_e: float, expected: float) -> None:
    params = GainScheduleParams(kind=kind, alpha_max=alpha_max)  # type: ignore[arg-type]
    alpha, dalpha = _alpha(params, f_e)
    assert alpha == expected
    assert dalpha == 0.0


# ---------------------------------------------------------------------------------- per axis vs norm
def test_six_dof_per_axis_vs_norm() -> None:
    f_e = np.array([3.0, 4.0, 0.0, 100.0, 0.0, 0.0])  # translational norm |(3, 4, 0)| = 5; a 100 N m torque
    per_axis, d_per_axis = evaluate_alpha(PAPER, f_e)
    on_norm, d_on_norm = evaluate_alpha(GainScheduleParams(alpha_max=1.4, k_per_N=1.0, f_e0_N=10.0, on_norm=True), f_e)
    # per axis: alpha(3) = 1.39872452833, alpha(4) = 1.39653832758, alpha(0) = 1.39993644298,
    # alpha(100) = 1.4 / (1 + e^90) ~ 1.7e-39, alpha(0) twice more
    np.testing.assert_allclose(
        per_axis,
        [1.3987245283278391, 1.3965383275807115, 1.3999364429838166, 0.0, 1.3999364429838166, 1.3999364429838166],
        rtol=1e-12,
        atol=1e-30,
    )
    # on the norm: every axis (torques included) gets alpha(5) = 1.4 / (1 + e^-5) = 1.39063000871
    np.testing.assert_allclose(on_norm, np.full(6, 1.3906300087060013), rtol=1e-12)
    # d alpha/dF_i = (d alpha/d|F|) F_i / |F| for the translational axes, 0 for torques:
    # d alpha/d|F| at 5 = -0.00930727934; x: * 3/5, y: * 4/5, z: * 0
    g = -0.009307279339106045
    np.testing.assert_allclose(d_on_norm, [g * 0.6, g * 0.8, 0.0, 0.0, 0.0, 0.0], rtol=1e-10, atol=1e-18)
    # per axis: the rotational axis 3 has its own (vanishing) slope; axis 0 at 3 N: -1.4 s (1 - s)
    assert d_per_axis[0] == pytest.approx(-0.0012743096521704977, rel=1e-10)


def test_norm_mode_derivative_matches_finite_difference_off_axis() -> None:
    params = GainScheduleParams(alpha_max=1.4, k_per_N=1.0, f_e0_N=10.0, on_norm=True)
    f0 = np.array([6.0, -7.0, 2.0, 0.3, 0.0, -1.0])
    _, d = evaluate_alpha(params, f0)
    h = 1e-6
    for i in range(6):
        e = np.zeros(6)
        e[i] = h
        # alpha on axis i as a function of F_i (all axes share the norm's alpha)
        fd = (evaluate_alpha(params, f0 + e)[0][i] - evaluate_alpha(params, f0 - e)[0][i]) / (2 * h)
        assert d[i] == pytest.approx(fd, rel=1e-6, abs=1e-10)


def test_norm_mode_at_zero_force() -> None:
    params = GainScheduleParams(alpha_max=1.4, on_norm=True)
    alpha, d = evaluate_alpha(params, np.zeros(6))
    np.testing.assert_allclose(alpha, 1.3999364429838166, rtol=1e-12)
    np.testing.assert_array_equal(d, np.zeros(6))  # guarded 0/0


def test_norm_mode_ignores_torques() -> None:
    params = GainScheduleParams(alpha_max=1.4, on_norm=True)
    a1, _ = evaluate_alpha(params, np.array([1.0, 2.0, 2.0, 0.0, 0.0, 0.0]))
    a2, _ = evaluate_alpha(params, np.array([1.0, 2.0, 2.0, 50.0, -80.0, 9.0]))
    np.testing.assert_array_equal(a1, a2)
    # |(1, 2, 2)| = 3 -> alpha(3) on all axes
    np.testing.assert_allclose(a1, 1.3987245283278391, rtol=1e-12)


def test_batches_broadcast() -> None:
    f = np.array([[0.0, 10.0, 20.0], [10.0, 10.0, 10.0]])
    alpha, d = evaluate_alpha(PAPER, f)
    assert alpha.shape == d.shape == (2, 3)
    np.testing.assert_allclose(alpha[1], 0.7)
    np.testing.assert_allclose(alpha[0], [1.3999364429838166, 0.7, 6.355701618340814e-05], rtol=1e-12)


@settings(max_examples=60, deadline=None)
@given(
    # |f| < 1.5e-154 underflows f*f in the norm (derivative 0 instead of the slope): physically irrelevant,
    # excluded here; 0 itself is included
    f=st.one_of(st.just(0.0), st.floats(-1e4, 1e4).filter(lambda x: abs(x) > 1e-150)),
    kind=st.sampled_from(["linear", "logistic"]),
    alpha_max=st.floats(0.0, 10.0),
)
def test_one_dof_norm_equals_per_axis_and_bounds(f: float, kind: str, alpha_max: float) -> None:
    per = GainScheduleParams(kind=kind, alpha_max=alpha_max)  # type: ignore[arg-type]
    norm = GainScheduleParams(kind=kind, alpha_max=alpha_max, on_norm=True)  # type: ignore[arg-type]
    a1, d1 = evaluate_alpha(per, np.array([f]))
    a2, d2 = evaluate_alpha(norm, np.array([f]))
    np.testing.assert_allclose(a1, a2, rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(d1, d2, rtol=1e-9, atol=1e-300)
    # 0 <= alpha <= alpha_max; the gain only falls with |F_e| (d alpha/d|F_e| <= 0)
    assert 0.0 <= a1[0] <= alpha_max
    assert d1[0] * np.sign(f) <= 0.0


# ------------------------------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    "kwargs",
    [
        {"kind": "cubic"},
        {"alpha_max": -0.1},
        {"alpha_max": float("inf")},
        {"alpha_max": float("nan")},
        {"k_per_N": 0.0},
        {"k_per_N": float("nan")},
        {"f_e0_N": -1.0},
        {"f_e_max_N": 0.0},
        {"f_e_max_N": float("inf")},
    ],
)
def test_invalid_parameters_raise(kwargs: dict) -> None:
    with pytest.raises(ScheduleError):
        GainScheduleParams(**kwargs)


def test_schedule_names() -> None:
    assert SCHEDULES == ("none", "constant", "linear", "logistic")
    for kind in SCHEDULES:
        GainScheduleParams(kind=kind)  # type: ignore[arg-type]
