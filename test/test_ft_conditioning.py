"""F/T input conditioning (ft_conditioning.py): reject non-finite/absurd/misshaped samples (hold the last
good value), tare, first-order low-pass, soft deadband, saturation; and the master controller's robustness
to malformed inputs of every kind (NaN, Inf, huge values, wrong shapes): it never raises and never puts out
a non-finite value."""

from __future__ import annotations

import math
from dataclasses import fields

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lff_master.core.controller import MasterController, MasterInputs, MasterParams, MasterStep
from lff_master.core.ft_conditioning import FTConditioner, FTConditioningError, FTConditioningParams
from lff_master.core.gain_schedule import GainScheduleParams
from lff_master.core.passivity import PASSIVITY_METHODS, PassivityParams

DT = 1e-3
A = np.array


def test_passthrough_by_default() -> None:
    c = FTConditioner(2)
    out, ok = c.update(A([3.0, -4.0]), FTConditioningParams(), DT)
    assert ok
    np.testing.assert_array_equal(out, [3.0, -4.0])


def test_tare_ignores_non_finite_rows_and_removes_the_bias() -> None:
    c = FTConditioner(2)
    bias = c.tare(A([[1.0, 2.0], [3.0, 4.0], [np.nan, 0.0], [np.inf, 1.0]]))
    np.testing.assert_array_equal(bias, [2.0, 3.0])  # mean of the two finite rows
    out, _ = c.update(A([5.0, 5.0]), FTConditioningParams(), DT)
    np.testing.assert_array_equal(out, [3.0, 2.0])


def test_tare_needs_a_finite_sample() -> None:
    with pytest.raises(FTConditioningError):
        FTConditioner(1).tare(A([[np.nan], [np.inf]]))


def test_lowpass_step_response() -> None:
    # 10 Hz at 1 kHz: a = 1 - exp(-2 pi 10 1e-3) = 1 - exp(-0.0628319) = 0.0608986
    # the first sample primes the filter (0), then a unit step: y_k = 1 - (1 - a)^k
    p = FTConditioningParams(lowpass_hz=10.0)
    a = 1.0 - math.exp(-2.0 * math.pi * 10.0 * DT)
    assert a == pytest.approx(0.0608986, rel=1e-5)
    c = FTConditioner(1)
    c.update(A([0.0]), p, DT)
    ys = [c.update(A([1.0]), p, DT)[0][0] for _ in range(3)]
    np.testing.assert_allclose(ys, [1 - (1 - a) ** k for k in (1, 2, 3)], rtol=1e-12)


@pytest.mark.parametrize(
    "raw, expected",
    [(5.0, 3.0), (-5.0, -3.0), (1.5, 0.0), (-2.0, 0.0), (2.5, 0.5)],  # soft deadband 2 N: sign(x) max(|x| - 2, 0)
)
def test_soft_deadband(raw: float, expected: float) -> None:
    out, _ = FTConditioner(1).update(A([raw]), FTConditioningParams(deadband_N=2.0), DT)
    assert out[0] == pytest.approx(expected)


def test_order_bias_lowpass_deadband_saturation() -> None:
    # bias 1, deadband 2, saturation 5: raw 10 -> 9 (tare) -> 9 (first sample primes the filter) -> 7 -> 5
    c = FTConditioner(1)
    c.tare(A([[1.0]]))
    out, _ = c.update(A([10.0]), FTConditioningParams(lowpass_hz=5.0, deadband_N=2.0, saturation_N=5.0), DT)
    assert out[0] == 5.0
    out, _ = c.update(A([-1000.0]), FTConditioningParams(saturation_N=5.0), DT)
    assert out[0] == -5.0  # saturation is symmetric; 1000 N is still accepted (max_abs 1000)


@pytest.mark.parametrize(
    "bad",
    [
        A([np.nan]),
        A([np.inf]),
        A([-np.inf]),
        A([1000.5]),  # beyond max_abs 1000 N: absurd, rejected
        A([1e300]),
        A([1.0, 2.0]),  # wrong shape
        A([]),
        A(1.0),
        A([[1.0]]),
    ],
)
def test_rejected_samples_hold_the_last_good_value(bad) -> None:
    p = FTConditioningParams(lowpass_hz=20.0)
    c = FTConditioner(1)
    c.update(A([0.0]), p, DT)
    good, _ = c.update(A([4.0]), p, DT)
    good = good.copy()
    out, ok = c.update(bad, p, DT)
    assert not ok
    assert c.rejected == 1
    np.testing.assert_array_equal(out, good)
    # the filter state did not see the bad sample: the next good sample continues as if it never came
    ref = FTConditioner(1)
    ref.update(A([0.0]), p, DT)
    ref.update(A([4.0]), p, DT)
    np.testing.assert_array_equal(c.update(A([4.0]), p, DT)[0], ref.update(A([4.0]), p, DT)[0])


@pytest.mark.parametrize(
    "kwargs",
    [{"lowpass_hz": -1.0}, {"deadband_N": float("nan")}, {"saturation_N": 0.0}, {"max_abs_N": float("inf")}],
)
def test_invalid_ft_parameters(kwargs: dict) -> None:
    with pytest.raises(FTConditioningError):
        FTConditioningParams(**kwargs)


@settings(max_examples=60, deadline=None)
@given(
    raw=st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=1, max_size=80),
    lowpass=st.floats(0.0, 200.0),
    deadband=st.floats(0.0, 5.0),
    sat=st.floats(0.1, 200.0),
)
def test_conditioner_output_always_finite_and_saturated(raw, lowpass, deadband, sat) -> None:
    p = FTConditioningParams(lowpass_hz=lowpass, deadband_N=deadband, saturation_N=sat)
    c = FTConditioner(1)
    for r in raw:
        out, ok = c.update(A([r]), p, DT)
        assert np.isfinite(out).all()
        assert abs(out[0]) <= sat
        assert ok == (math.isfinite(r) and abs(r) <= p.max_abs_N)
    assert c.rejected == sum(1 for r in raw if not (math.isfinite(r) and abs(r) <= p.max_abs_N))


# ================================================================ malformed inputs into MasterController
N = 1
FLOAT_FIELDS = [f.name for f in fields(MasterStep) if f.name not in ("f_h_accepted", "pc_active", "x_measured")]
NASTY = [np.nan, np.inf, -np.inf, 1e300, -1e308, 1e200, 1e-320]


def _good(n: int = N) -> dict:
    return dict(f_h_raw=np.full(n, 5.0), v_m=np.full(n, 0.1), f_c_received=np.full(n, 2.0),
                f_e_received=np.full(n, 3.0), e_in_slave_received=np.full(n, 0.01))


def _params(method: str = "tdpa") -> MasterParams:
    return MasterParams(schedule=GainScheduleParams(kind="logistic"), passivity=PassivityParams(method=method))


def _check_step(s: MasterStep, n: int = N) -> None:
    for name in FLOAT_FIELDS:
        value = np.asarray(getattr(s, name))
        assert value.shape == (n,), f"{name} has shape {value.shape}"
        assert np.isfinite(value).all(), f"{name} = {value}"
    assert np.asarray(s.pc_active).shape == (n,)


@pytest.mark.parametrize(
    "field, value",
    [
        ("f_h_raw", A([np.nan])),
        ("v_m", A([np.nan])),
        ("v_m", A([1e200])),  # finite but absurd: V^2 overflows
        ("v_m", A([1.0, 2.0])),
        ("f_c_received", A([np.nan])),
        ("f_c_received", A([np.inf])),
        ("f_c_received", A([1.0, 2.0])),  # wrong shape: broadcast into the controller's state
        ("f_c_received", A([])),
        ("f_c_received", None),
        ("f_e_received", A([np.nan])),
        ("f_e_received", A([1.0, 2.0])),
        ("f_e_received", np.zeros((2, 1))),
        ("f_e_received", 5.0),  # a scalar instead of a vector
        ("e_in_slave_received", A([np.nan])),
        ("e_in_slave_received", A([1e308])),
        ("fade", np.nan),
        ("slave_fade", np.nan),
        ("slave_fade", np.inf),
        ("alpha_scale", np.nan),
        ("extra_damping_Ns_m", np.nan),
        ("extra_damping_Ns_m", np.inf),
    ],
)
def test_malformed_input_cases(field, value) -> None:
    ctl = MasterController(N, DT)
    ctl.step(_params(), MasterInputs(**_good()))
    kw = dict(_good(), **{field: value})
    if field == "extra_damping_Ns_m":
        kw["v_m"] = np.zeros(N)  # inf damping * 0 velocity
    with np.errstate(all="ignore"):  # warnings from unselected np.where branches are not the question
        s = ctl.step(_params(), MasterInputs(**kw))
        _check_step(s)
        # and the controller is not corrupted: a good tick afterwards is fine too
        _check_step(ctl.step(_params(), MasterInputs(**_good())))


def _vector(n: int):
    finite = st.floats(-1e3, 1e3)
    element = st.one_of(finite, finite, st.sampled_from(NASTY))
    return st.one_of(
        st.lists(element, min_size=n, max_size=n).map(np.array),  # right shape, maybe nasty values
        st.lists(finite, min_size=0, max_size=n + 2).map(np.array),  # wrong length (sometimes right)
        st.just(np.zeros((2, n))),
        st.sampled_from(NASTY + [0.0, 1.0]),  # a scalar
        st.none(),
    )


SCALAR = st.one_of(st.floats(-2.0, 2.0), st.sampled_from(NASTY + [-1.0]))
DAMPING = st.one_of(st.floats(0.0, 1e3), st.sampled_from(NASTY + [-5.0]))


def _inputs(n: int):
    return st.builds(
        MasterInputs,
        f_h_raw=st.one_of(st.none(), _vector(n)),
        v_m=_vector(n),
        f_c_received=_vector(n),
        f_e_received=_vector(n),
        e_in_slave_received=_vector(n),
        fade=SCALAR,
        slave_fade=SCALAR,
        alpha_scale=SCALAR,
        extra_damping_Ns_m=DAMPING,
    )


@settings(max_examples=300, deadline=None)
@given(
    data=st.data(),
    n=st.sampled_from([1, 6]),
    method=st.sampled_from(PASSIVITY_METHODS),
    channel_tdpa=st.booleans(),
)
def test_malformed_inputs_never_raise_nor_produce_non_finite_outputs(data, n, method, channel_tdpa) -> None:
    params = MasterParams(
        schedule=GainScheduleParams(kind=data.draw(st.sampled_from(["none", "constant", "linear", "logistic"]))),
        passivity=PassivityParams(method=method, v_floor_m_s=1e-4, gamma_max_Ns_m=1e4),
        channel_tdpa=channel_tdpa,
    )
    ctl = MasterController(n, DT)
    seq = data.draw(st.lists(_inputs(n), min_size=1, max_size=12))
    for inputs in seq:
        with np.errstate(all="ignore"):  # warnings are not the question here; raising and non-finite are
            s = ctl.step(params, inputs)
        _check_step(s, n)
        assert (np.abs(s.force_command) <= params.force_limit_N).all()
    with np.errstate(all="ignore"):
        _check_step(ctl.step(params, MasterInputs(**_good(n))), n)
