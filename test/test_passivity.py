"""Gain-port passivity controllers (paper Sec. 4, eq. 4, 5, 9, 10, 11) and the master controller tick
(controller.py) against hand-computed values, plus hypothesis properties of the passivated ports.

eq. 4  P_active = alpha F_h V_m
eq. 5  gamma = alpha F_h / V_m                                  (full dissipation, when P_active > 0)
eq. 9  gamma >= -M alpha_dot / (2 (1 + alpha)) - B              (model based, clipped at 0)
eq. 10 P_obs = F_h V_m - F~_m V_m
eq. 11 gamma = -P_obs / V_m^2 if P_obs < 0 else 0               (power-based TDPA; + debt carry here)
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lff_bringup.offline.metrics import max_drawdown, perceived_port_dissipation
from lff_master.core.controller import MasterController, MasterInputs, MasterParamError, MasterParams
from lff_master.core.device_sim import HapticDeviceParams
from lff_master.core.gain_schedule import GainScheduleParams
from lff_master.core.passivity import (
    PASSIVITY_METHODS,
    GainPortState,
    PassivityError,
    PassivityParams,
    full_dissipation_gamma,
    gain_port_step,
    model_based_gamma,
)

DT = 1e-3
A = np.array  # short for 1-DoF vectors


def _step(params: PassivityParams, state: GainPortState, *, f_h, v, f_m, alpha=0.0, alpha_dot=0.0, dt=DT):
    return gain_port_step(
        params, state, f_h=A([f_h], float), v_m=A([v], float), f_m=A([f_m], float),
        alpha=A([alpha], float), alpha_dot=A([alpha_dot], float), dt=dt,
    )


# ------------------------------------------------------------------------------------ eq. 4 / eq. 5
@pytest.mark.parametrize(
    "alpha, f_h, v, v_floor, expected",
    [
        # P_active = 1.4 * 10 * 0.5 = 7 W; gamma = 7 / 0.25 = 28 N s/m = alpha F_h / V_m; 28 * 0.25 = 7 W
        (1.4, 10.0, 0.5, 1e-3, 28.0),
        # pulling while moving back: P_active = 1.4 * (-10) * (-0.5) = 7 W > 0, same gamma
        (1.4, -10.0, -0.5, 1e-3, 28.0),
        # human force against the motion: P_active = 1.4 * 10 * (-0.5) = -7 W < 0 -> no damping
        (1.4, 10.0, -0.5, 1e-3, 0.0),
        # alpha = 0: nothing to dissipate
        (0.0, 10.0, 0.5, 1e-3, 0.0),
        # V = 0: P_active = 0 -> 0 (no division by zero)
        (1.4, 10.0, 0.0, 1e-3, 0.0),
        # below the velocity floor: 1.4 * 10 * 1e-4 / (1e-3)^2 = 1.4e-3 / 1e-6 = 1400 (not 1.4e5)
        (1.4, 10.0, 1e-4, 1e-3, 1400.0),
    ],
)
def test_full_dissipation_eq5(alpha: float, f_h: float, v: float, v_floor: float, expected: float) -> None:
    gamma = full_dissipation_gamma(A([alpha]), A([f_h]), A([v]), v_floor)
    assert gamma[0] == pytest.approx(expected, rel=1e-12)
    if abs(v) >= v_floor and expected > 0.0:
        # it dissipates exactly the active power of eq. 4
        assert gamma[0] * v * v == pytest.approx(alpha * f_h * v, rel=1e-12)


def test_full_method_through_gain_port_step() -> None:
    state = GainPortState(1)
    r = _step(PassivityParams(method="full"), state, f_h=10.0, v=0.5, f_m=0.0, alpha=1.4)
    assert r.gamma[0] == pytest.approx(28.0)
    # P_obs (eq. 10) = (10 - 0) * 0.5 = 5 W; e_obs = (5 + 28 * 0.25) * 1e-3 = 0.012 J
    assert r.p_obs[0] == pytest.approx(5.0)
    assert r.e_obs_J[0] == pytest.approx(0.012)
    assert r.debt_J[0] == 0.0  # only TDPA keeps a debt
    assert bool(r.active[0])


# ----------------------------------------------------------------------------------------------- eq. 9
@pytest.mark.parametrize(
    "alpha, alpha_dot, mass, damping, expected",
    [
        # alpha decreasing -> damping: -4 (-10) / (2 * 2) - 2 = 10 - 2 = 8
        (1.0, -10.0, 4.0, 2.0, 8.0),
        # -4 (-50) / (2 * 1.4) - 2 = 71.4285714 - 2 = 69.4285714
        (0.4, -50.0, 4.0, 2.0, 69.42857142857143),
        # slow decrease: 4 / 4 - 2 = -1 -> clipped at 0 (the device's own damping suffices)
        (1.0, -1.0, 4.0, 2.0, 0.0),
        # exactly at the boundary: 4 * 2 / (2 * 2) - 2 = 0
        (1.0, -2.0, 4.0, 2.0, 0.0),
        # alpha increasing: the term is negative -> 0 (the apparent inertia grows: passive)
        (1.0, 10.0, 4.0, 2.0, 0.0),
        # constant alpha: 0
        (1.4, 0.0, 4.0, 2.0, 0.0),
        # no device damping: -1 (-3) / (2 * 1.5) = 1
        (0.5, -3.0, 1.0, 0.0, 1.0),
    ],
)
def test_model_based_eq9(alpha: float, alpha_dot: float, mass: float, damping: float, expected: float) -> None:
    assert model_based_gamma(A([alpha]), A([alpha_dot]), mass, damping)[0] == pytest.approx(expected, rel=1e-12, abs=1e-15)


def test_model_based_gamma_makes_eq8_hold_with_equality() -> None:
    # eq. 8 (with M~ = M / (1 + alpha), dM~/dt = -M alpha_dot / (1 + alpha)^2):
    #   (M~/M)(B + gamma) - 1/2 dM~/dt >= 0. With gamma from eq. 9 (unclipped) it is exactly 0:
    #   alpha = 1, alpha_dot = -10, M = 4, B = 2 -> gamma = 8; (1/2)(2 + 8) - 1/2 * (4 * 10 / 4) = 5 - 5 = 0
    alpha, alpha_dot, mass, damping = 1.0, -10.0, 4.0, 2.0
    gamma = model_based_gamma(A([alpha]), A([alpha_dot]), mass, damping)[0]
    ratio = 1.0 / (1.0 + alpha)
    dm_tilde = -mass * alpha_dot * ratio**2
    assert ratio * (damping + gamma) - 0.5 * dm_tilde == pytest.approx(0.0, abs=1e-12)


def test_model_based_sign_alpha_decreasing_gives_damping() -> None:
    state = GainPortState(1)
    p = PassivityParams(method="model_based", model_mass_kg=4.0, model_damping_Ns_m=0.0)
    down = _step(p, state, f_h=0.0, v=0.1, f_m=0.0, alpha=1.0, alpha_dot=-1.0)
    up = _step(p, state, f_h=0.0, v=0.1, f_m=0.0, alpha=1.0, alpha_dot=+1.0)
    # down: 4 * 1 / (2 * 2) = 1 N s/m; up: 0
    assert down.gamma[0] == pytest.approx(1.0)
    assert up.gamma[0] == 0.0


def test_unpassivated_decreasing_gain_is_active_and_eq9_repairs_it() -> None:
    # Fig. 12 vs Fig. 13 in one tick: alpha = 1, alpha_dot = -100 /s, V = 1 m/s, M = 4 kg, B = 0, no friction.
    # M~/M = 1/2, dM~/dt = -4 (-100) / 4 = 100 kg/s.
    # none:  d = (1/2)(0 + 0) V^2 - 1/2 * 100 * V^2 = -50 W -> -0.05 J in 1 ms (the port creates energy)
    # eq. 9: gamma = 4 * 100 / (2 * 2) = 100 -> d = (1/2) 100 - 50 = 0
    v, alpha, alpha_dot = A([1.0]), A([1.0]), A([-100.0])
    zero = A([0.0])
    d_none = perceived_port_dissipation(v, alpha, alpha_dot, zero, 4.0, 0.0, zero, DT)
    assert d_none[0] == pytest.approx(-0.05)
    gamma = model_based_gamma(alpha, alpha_dot, 4.0, 0.0)
    assert gamma[0] == pytest.approx(100.0)
    d_mb = perceived_port_dissipation(v, alpha, alpha_dot, gamma, 4.0, 0.0, zero, DT)
    assert d_mb[0] == pytest.approx(0.0, abs=1e-15)


def test_model_based_with_wrong_model_can_violate() -> None:
    # the paper's argument for TDPA: the model-based PC needs M and B. Model M = 1 kg for a 4 kg device:
    # gamma = 1 * 100 / 4 = 25 -> d = (1/2) 25 - 50 = -37.5 W -> -0.0375 J per ms: the port is active
    v, alpha, alpha_dot, zero = A([1.0]), A([1.0]), A([-100.0]), A([0.0])
    gamma = model_based_gamma(alpha, alpha_dot, 1.0, 0.0)
    d = perceived_port_dissipation(v, alpha, alpha_dot, gamma, 4.0, 0.0, zero, DT)
    assert d[0] == pytest.approx(-0.0375)


# -------------------------------------------------------------------------------------- eq. 10 / 11
TDPA_BIG = PassivityParams(method="tdpa", v_floor_m_s=1e-3, gamma_max_Ns_m=1e12)


@pytest.mark.parametrize(
    "f_h, f_m, v, p_obs, gamma",
    [
        # P_obs = (5 - 15) 0.2 = -2 W; gamma = 2 / 0.04 = 50 N s/m
        (5.0, 15.0, 0.2, -2.0, 50.0),
        # P_obs = (5 - 15)(-0.2) = +2 W: passive, gamma = 0
        (5.0, 15.0, -0.2, 2.0, 0.0),
        # P_obs = (-3 - 1) 0.5 = -2 W; gamma = 2 / 0.25 = 8
        (-3.0, 1.0, 0.5, -2.0, 8.0),
        # P_obs = 0 (F_h = F~_m): nothing to do
        (7.0, 7.0, 0.3, 0.0, 0.0),
        # V = 0: P_obs = 0 whatever the forces
        (7.0, -70.0, 0.0, 0.0, 0.0),
    ],
)
def test_tdpa_eq10_eq11(f_h: float, f_m: float, v: float, p_obs: float, gamma: float) -> None:
    state = GainPortState(1)
    r = _step(TDPA_BIG, state, f_h=f_h, v=v, f_m=f_m)
    assert r.p_obs[0] == pytest.approx(p_obs, rel=1e-12)
    assert r.gamma[0] == pytest.approx(gamma, rel=1e-12)
    # after the PC the tick's observed energy is max(P_obs dt, 0): exactly 0 when the PC acts
    assert r.e_obs_J[0] == pytest.approx(max(p_obs, 0.0) * DT, abs=1e-15)
    assert r.debt_J[0] == pytest.approx(0.0, abs=1e-15)


def test_gamma_cap_and_debt_carry() -> None:
    p = replace(TDPA_BIG, gamma_max_Ns_m=10.0)
    state = GainPortState(1)
    # tick 1: needs 2 W * 1 ms = 2e-3 J, i.e. gamma 50; the cap gives 10: dissipates 10 * 0.04 * 1e-3 = 4e-4 J
    r = _step(p, state, f_h=5.0, v=0.2, f_m=15.0)
    assert r.gamma[0] == 10.0
    assert r.debt_J[0] == pytest.approx(1.6e-3)
    assert r.e_obs_J[0] == pytest.approx(-1.6e-3)  # observed energy = -debt
    # tick 2: P_obs = 0, still capped: pays 4e-4 J more -> debt 1.2e-3 J
    r = _step(p, state, f_h=1.0, v=0.2, f_m=1.0)
    assert r.gamma[0] == 10.0
    assert r.debt_J[0] == pytest.approx(1.2e-3)
    # tick 3: cap lifted: gamma = 1.2e-3 / (0.04 * 1e-3) = 30 pays the whole debt
    r = _step(TDPA_BIG, state, f_h=1.0, v=0.2, f_m=1.0)
    assert r.gamma[0] == pytest.approx(30.0)
    assert r.debt_J[0] == pytest.approx(0.0, abs=1e-15)
    assert r.e_obs_J[0] == pytest.approx(0.0, abs=1e-15)


def test_velocity_floor_leaves_debt() -> None:
    state = GainPortState(1)
    # V = 1e-4 < floor 1e-3: P_obs = (0 - 10) 1e-4 = -1e-3 W -> 1e-6 J to dissipate
    # gamma = 1e-6 / ((1e-3)^2 * 1e-3) = 1000 (guarded; unguarded it would be 1e5)
    # dissipated 1000 * 1e-8 * 1e-3 = 1e-8 J -> debt 1e-6 - 1e-8 = 9.9e-7 J
    r = _step(TDPA_BIG, state, f_h=0.0, v=1e-4, f_m=10.0)
    assert r.gamma[0] == pytest.approx(1000.0)
    assert r.debt_J[0] == pytest.approx(9.9e-7)
    # at V = 0 nothing can be dissipated: the debt stays, the observed energy does not move
    r = _step(TDPA_BIG, state, f_h=3.0, v=0.0, f_m=10.0)
    assert r.debt_J[0] == pytest.approx(9.9e-7)
    assert r.e_obs_J[0] == pytest.approx(-9.9e-7)
    # as soon as the device moves (V = 0.1, P_obs = 0) it is paid: gamma = 9.9e-7 / (0.01 * 1e-3) = 0.099
    r = _step(TDPA_BIG, state, f_h=1.0, v=0.1, f_m=1.0)
    assert r.gamma[0] == pytest.approx(0.099)
    assert r.debt_J[0] == pytest.approx(0.0, abs=1e-18)


def test_passive_tick_pays_debt_and_surplus_is_not_banked() -> None:
    p = replace(TDPA_BIG, gamma_max_Ns_m=0.0)  # gamma_max 0: the PC is off, everything becomes debt
    state = GainPortState(1)
    r = _step(p, state, f_h=0.0, v=0.1, f_m=10.0)  # P_obs = -1 W -> debt 1e-3 J
    assert r.debt_J[0] == pytest.approx(1e-3)
    # a passive tick: P_obs = (60 - 10) 0.1 = 5 W -> 5e-3 J > debt: the debt is paid by the port itself
    r = _step(TDPA_BIG, state, f_h=60.0, v=0.1, f_m=10.0)
    assert r.gamma[0] == 0.0
    assert r.debt_J[0] == 0.0
    assert r.e_obs_J[0] == pytest.approx(4e-3)  # -1e-3 + 5e-3
    # power based: the 4e-3 J surplus is not spent; the next active tick is damped fully:
    # P_obs = (5 - 15) 0.2 = -2 W -> gamma = 50 (not 0 as an energy-based TDPA would give)
    r = _step(TDPA_BIG, state, f_h=5.0, v=0.2, f_m=15.0)
    assert r.gamma[0] == pytest.approx(50.0)


def test_method_none_observes_but_never_damps() -> None:
    state = GainPortState(1)
    r = _step(PassivityParams(method="none"), state, f_h=5.0, v=0.2, f_m=15.0, alpha=1.4, alpha_dot=-100.0)
    assert r.gamma[0] == 0.0 and not bool(r.active[0])
    assert r.p_obs[0] == pytest.approx(-2.0)
    assert r.e_obs_J[0] == pytest.approx(-2e-3)  # the observer shows the activity


# ------------------------------------------------------------------------------ passive force filter
def test_gamma_release_filter_hand() -> None:
    p = replace(TDPA_BIG, gamma_release_s=0.01)
    state = GainPortState(1)
    r = _step(p, state, f_h=5.0, v=0.2, f_m=15.0)  # required 50: rises at once
    assert r.gamma[0] == pytest.approx(50.0)
    r = _step(p, state, f_h=15.0, v=0.2, f_m=5.0)  # required 0: decays, 50 exp(-1e-3 / 1e-2) = 45.2418709
    assert r.gamma[0] == pytest.approx(45.241870901797974)
    # the extra damping is dissipation: P_obs = 2 W plus 45.24 * 0.04 = 1.8097 W
    assert r.e_obs_J[0] == pytest.approx((2.0 + 45.241870901797974 * 0.04) * DT)
    r = _step(p, state, f_h=5.0, v=0.1, f_m=25.0)  # required: 2 / 0.01 = 200 > 45.24 exp(-0.1): takes 200
    assert r.gamma[0] == pytest.approx(200.0)


def test_reset_clears_debt_energy_and_gamma() -> None:
    state = GainPortState(2)
    gain_port_step(
        replace(TDPA_BIG, gamma_max_Ns_m=0.0), state, f_h=A([0.0, 1.0]), v_m=A([0.1, 0.2]), f_m=A([10.0, 3.0]),
        alpha=A([0.0, 0.0]), alpha_dot=A([0.0, 0.0]), dt=DT,
    )
    assert np.all(state.debt_J > 0.0) and np.all(state.e_obs_J < 0.0)
    state.reset()
    for arr in (state.debt_J, state.e_obs_J, state.gamma):
        np.testing.assert_array_equal(arr, np.zeros(2))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"method": "magic"},
        {"model_mass_kg": 0.0},
        {"model_mass_kg": float("nan")},
        {"model_damping_Ns_m": -1.0},
        {"v_floor_m_s": 0.0},
        {"gamma_max_Ns_m": -1.0},
        {"gamma_max_Ns_m": float("inf")},
        {"gamma_release_s": -0.1},
    ],
)
def test_invalid_passivity_parameters(kwargs: dict) -> None:
    with pytest.raises(PassivityError):
        PassivityParams(**kwargs)


# ------------------------------------------------------------------------- hypothesis: TDPA gain port
FORCE = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)
V_FLOOR = 1e-3
# velocities at or above the floor, or exactly 0 (the regime where the PC can always do its job)
V_OK = st.one_of(st.just(0.0), st.floats(V_FLOOR, 10.0), st.floats(-10.0, -V_FLOOR))
# any velocity, including tiny ones below the floor
V_ANY = st.one_of(V_OK, st.floats(-V_FLOOR, V_FLOOR), st.sampled_from([1e-12, -1e-9, 5e-7, -1e-300]))
DTS = st.sampled_from([1e-4, 5e-4, 1e-3, 2e-3])
PROP = settings(max_examples=250, deadline=None)


@PROP
@given(
    seq=st.lists(st.tuples(FORCE, FORCE, V_OK), min_size=1, max_size=60),
    dt=DTS,
    release=st.sampled_from([0.0, 0.005, 0.05]),
)
def test_tdpa_energy_never_negative_when_cap_does_not_bind(seq, dt, release) -> None:
    params = PassivityParams(method="tdpa", v_floor_m_s=V_FLOOR, gamma_max_Ns_m=1e15, gamma_release_s=release)
    state = GainPortState(1)
    e = 0.0
    for f_h, f_m, v in seq:
        r = _step(params, state, f_h=f_h, v=v, f_m=f_m, dt=dt)
        g = float(r.gamma[0])
        assert g >= 0.0  # never adds energy
        assert g < 1e15  # the cap did not bind (the premise of this property)
        e += (float(r.p_obs[0]) + g * v * v) * dt  # sum((P_obs + gamma V^2) dt), computed independently
        assert e >= -1e-9
        assert float(r.e_obs_J[0]) == pytest.approx(e, rel=1e-9, abs=1e-12)
        # in this regime every debt can be paid at once
        assert float(r.debt_J[0]) <= 1e-12


@PROP
@given(
    seq=st.lists(st.tuples(FORCE, FORCE, V_ANY), min_size=1, max_size=60),
    dt=DTS,
    gamma_max=st.one_of(st.just(0.0), st.floats(0.0, 500.0), st.just(1e15)),
    release=st.sampled_from([0.0, 0.005, 0.05]),
)
def test_tdpa_energy_bounded_by_reported_debt(seq, dt, gamma_max, release) -> None:
    params = PassivityParams(method="tdpa", v_floor_m_s=V_FLOOR, gamma_max_Ns_m=gamma_max, gamma_release_s=release)
    state = GainPortState(1)
    e = 0.0
    for f_h, f_m, v in seq:
        debt_before = float(state.debt_J[0])
        p_obs = (f_h - f_m) * v
        need = max(0.0, debt_before - p_obs * dt)  # energy to dissipate this tick (eq. 11 + debt)
        r = _step(params, state, f_h=f_h, v=v, f_m=f_m, dt=dt)
        g, debt = float(r.gamma[0]), float(r.debt_J[0])
        assert 0.0 <= g <= gamma_max
        assert debt >= 0.0
        e += (p_obs + g * v * v) * dt
        # the observed energy never falls below minus the debt the controller reports
        assert e >= -debt - 1e-9
        # the debt is 0 whenever it could be paid this tick (velocity at the floor, cap not binding)
        if abs(v) >= V_FLOOR and need / (v * v * dt) <= gamma_max * (1.0 - 1e-12):
            assert debt <= 1e-12 + 1e-12 * need
        # the release filter never gives less damping than required (up to the cap)
        required = need / (max(v * v, V_FLOOR**2) * dt)
        assert g >= min(required, gamma_max) * (1.0 - 1e-12)


@PROP
@given(
    seq=st.lists(
        st.tuples(FORCE, FORCE, V_ANY, st.floats(0.0, 10.0), st.floats(-1e4, 1e4)), min_size=1, max_size=40
    ),
    method=st.sampled_from(PASSIVITY_METHODS),
    gamma_max=st.floats(0.0, 1e6),
    release=st.sampled_from([0.0, 0.01]),
)
def test_gamma_nonnegative_and_capped_for_every_method(seq, method, gamma_max, release) -> None:
    params = PassivityParams(method=method, gamma_max_Ns_m=gamma_max, gamma_release_s=release)
    state = GainPortState(1)
    for f_h, f_m, v, alpha, alpha_dot in seq:
        r = _step(params, state, f_h=f_h, v=v, f_m=f_m, alpha=alpha, alpha_dot=alpha_dot)
        g = float(r.gamma[0])
        assert math.isfinite(g) and 0.0 <= g <= gamma_max
        assert g * v * v >= 0.0  # the PC's power is dissipated, never supplied
        assert bool(r.active[0]) == (g > 0.0)


# --------------------------------------------------------------- hypothesis: model-based, exact model
@PROP
@given(
    alphas=st.lists(st.floats(0.0, 10.0), min_size=2, max_size=60),
    vs=st.lists(st.one_of(st.just(0.0), st.floats(-2.0, 2.0)), min_size=60, max_size=60),
    mass=st.floats(0.1, 10.0),
    damping=st.floats(0.0, 10.0),
    coulomb=st.floats(0.0, 5.0),
    dt=DTS,
    release=st.sampled_from([0.0, 0.01]),
)
def test_model_based_exact_model_keeps_perceived_port_passive(alphas, vs, mass, damping, coulomb, dt, release) -> None:
    device = HapticDeviceParams(mass_kg=mass, damping_Ns_m=damping, coulomb_N=coulomb)
    params = PassivityParams(
        method="model_based", model_mass_kg=mass, model_damping_Ns_m=damping, gamma_max_Ns_m=1e12,
        gamma_release_s=release,
    )
    state = GainPortState(1)
    a = np.array(alphas)
    a_dot = np.concatenate(([0.0], np.diff(a) / dt))  # the controller's finite difference
    v = np.array(vs[: a.size])
    gammas = np.zeros(a.size)
    for k in range(a.size):
        r = _step(params, state, f_h=0.0, v=float(v[k]), f_m=0.0, alpha=float(a[k]), alpha_dot=float(a_dot[k]), dt=dt)
        gammas[k] = r.gamma[0]
    d = perceived_port_dissipation(v, a, a_dot, gammas, mass, damping, device.friction(v), dt)
    assert np.all(d >= -1e-12), d.min()
    assert max_drawdown(d) <= 1e-12 * a.size


# =============================================================================== MasterController
def _params(**kw) -> MasterParams:
    base = MasterParams(
        schedule=GainScheduleParams(kind="logistic", alpha_max=1.4),
        passivity=PassivityParams(method="tdpa", gamma_max_Ns_m=1e6),
        force_limit_N=1e3,
        force_rate_limit_N_s=1e9,
        alpha_rate_max_per_s=1e6,
    )
    return replace(base, **kw)


def _inputs(f_h=0.0, v=0.0, f_c=0.0, f_e=0.0, e_in=0.0, n=1, **kw) -> MasterInputs:
    return MasterInputs(
        f_h_raw=np.full(n, f_h, dtype=float) if f_h is not None else None,
        v_m=np.full(n, v, dtype=float),
        f_c_received=np.full(n, f_c, dtype=float),
        f_e_received=np.full(n, f_e, dtype=float),
        e_in_slave_received=np.full(n, e_in, dtype=float),
        **kw,
    )


SEQ = [  # (F_h, V_m, F_c, F_e, E_in^S)
    (5.0, 0.1, 2.0, 0.0, 0.01),
    (8.0, 0.2, -3.0, 4.0, 0.02),
    (-4.0, -0.15, 1.0, 12.0, 0.02),
    (12.0, 0.3, 20.0, 25.0, 0.5),
    (0.0, 0.0, 5.0, 10.0, 0.5),
    (3.0, 5e-4, -5.0, 2.0, 0.5),
]


@pytest.mark.parametrize("method", PASSIVITY_METHODS)
@pytest.mark.parametrize("schedule", ["none", "constant", "linear", "logistic"])
@pytest.mark.parametrize("tdpa_channel", [False, True])
def test_command_equation(method: str, schedule: str, tdpa_channel: bool) -> None:
    # u = alpha F_h - F~_m - gamma V_m (the human supplies F_h: the device sees (1 + alpha) F_h - ...)
    params = _params(channel_tdpa=tdpa_channel).with_method(schedule=schedule, passivity=method)
    ctl = MasterController(1, DT)
    for f_h, v, f_c, f_e, e_in in SEQ:
        s = ctl.step(params, _inputs(f_h, v, f_c, f_e, e_in))
        expected = s.alpha[0] * s.f_h[0] - s.f_m[0] - s.gamma[0] * v
        assert s.force_command[0] == pytest.approx(expected, rel=1e-12, abs=1e-12)
        assert s.f_h[0] == f_h  # no conditioning configured
        if not tdpa_channel:
            assert s.f_m[0] == pytest.approx(params.c2 * f_c)  # F~_m = C2 F_c(t - T_b)
            assert s.beta[0] == 0.0


def test_command_hand_computed_tick() -> None:
    # constant alpha 1.4, TDPA gain port, channel TDPA off, C2 = 1:
    # F_h = 10, V = 0.2, F_c = 30 -> F~_m = 30; P_obs = (10 - 30) 0.2 = -4 W -> gamma = 4 / 0.04 = 100
    # u = 1.4 * 10 - 30 - 100 * 0.2 = 14 - 30 - 20 = -36 N
    params = _params(channel_tdpa=False, schedule=GainScheduleParams(kind="constant", alpha_max=1.4))
    s = MasterController(1, DT).step(params, _inputs(f_h=10.0, v=0.2, f_c=30.0))
    assert s.gamma[0] == pytest.approx(100.0)
    assert s.p_obs[0] == pytest.approx(-4.0)
    assert s.force_command[0] == pytest.approx(-36.0)
    # extra damping (safety fallback) 50 N s/m adds -50 * 0.2 = -10 N; fade 0.5 halves the command
    s = MasterController(1, DT).step(params, _inputs(f_h=10.0, v=0.2, f_c=30.0, extra_damping_Ns_m=50.0, fade=0.5))
    assert s.force_command[0] == pytest.approx(-23.0)


def test_alpha_rate_limit_turns_a_parameter_step_into_a_ramp() -> None:
    # rate 100 /s at 1 kHz: 0.1 per tick. alpha_max 1.4 -> 0.4 takes 10 ticks: 1.3, 1.2, ..., 0.4
    mb = PassivityParams(method="model_based", model_mass_kg=4.0, model_damping_Ns_m=2.0, gamma_max_Ns_m=1e6)
    p_hi = _params(schedule=GainScheduleParams(kind="constant", alpha_max=1.4), passivity=mb, alpha_rate_max_per_s=100.0)
    p_lo = replace(p_hi, schedule=GainScheduleParams(kind="constant", alpha_max=0.4))
    ctl = MasterController(1, DT)
    s = ctl.step(p_hi, _inputs(v=0.1))
    assert s.alpha[0] == 1.4 and s.alpha_dot[0] == 0.0  # first tick: no ramp from 0, no alpha_dot
    alphas, dots, gammas = [], [], []
    for _ in range(12):
        s = ctl.step(p_lo, _inputs(v=0.1))
        alphas.append(s.alpha[0])
        dots.append(s.alpha_dot[0])
        gammas.append(s.gamma[0])
    np.testing.assert_allclose(alphas, [1.3, 1.2, 1.1, 1.0, 0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.4, 0.4], atol=1e-12)
    np.testing.assert_allclose(dots, [-100.0] * 10 + [0.0, 0.0], atol=1e-9)
    # the model-based PC sees the ramp (eq. 9): at alpha = 1.3: 4 * 100 / (2 * 2.3) - 2 = 86.9565 - 2 = 84.9565;
    # at alpha = 0.4: 400 / 2.8 - 2 = 140.857; after the ramp: 0
    assert gammas[0] == pytest.approx(400.0 / 4.6 - 2.0)
    assert gammas[9] == pytest.approx(400.0 / 2.8 - 2.0)
    assert gammas[10] == 0.0 and gammas[11] == 0.0


def test_alpha_scale_fallback_ramps_the_gain_out() -> None:
    params = _params(schedule=GainScheduleParams(kind="constant", alpha_max=1.0), alpha_rate_max_per_s=250.0)
    ctl = MasterController(1, DT)
    ctl.step(params, _inputs())
    got = [ctl.step(params, _inputs(alpha_scale=0.0)).alpha[0] for _ in range(5)]
    # 0.25 per tick: 0.75, 0.5, 0.25, 0, 0
    np.testing.assert_allclose(got, [0.75, 0.5, 0.25, 0.0, 0.0], atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(f_e=st.lists(st.floats(-60.0, 60.0), min_size=2, max_size=40), rate=st.floats(1.0, 1e4))
def test_alpha_dot_is_the_finite_difference(f_e, rate) -> None:
    params = _params(alpha_rate_max_per_s=rate)
    ctl = MasterController(1, DT)
    alphas, dots = [], []
    for f in f_e:
        s = ctl.step(params, _inputs(f_e=f))
        alphas.append(s.alpha[0])
        dots.append(s.alpha_dot[0])
    fd = np.diff(alphas) / DT
    np.testing.assert_allclose(dots[1:], fd, rtol=1e-9, atol=1e-9)
    assert np.all(np.abs(fd) <= rate * (1 + 1e-9))  # the rate limit holds
    assert dots[0] == 0.0


def test_method_switch_resets_gain_port_observers() -> None:
    capped = PassivityParams(method="tdpa", gamma_max_Ns_m=0.0)
    params = _params(passivity=capped, channel_tdpa=False)
    ctl = MasterController(1, DT)
    # F_h = 0, F_c = 10, V = 0.1: P_obs = -1 W, nothing dissipated -> debt 1e-3 J per tick
    for _ in range(3):
        s = ctl.step(params, _inputs(v=0.1, f_c=10.0))
    assert s.gain_debt[0] == pytest.approx(3e-3)
    assert s.e_obs_gain[0] == pytest.approx(-3e-3)
    # a schedule change alone keeps the observers
    s = ctl.step(params.with_method(schedule="constant"), _inputs(v=0.1, f_c=10.0))
    assert s.gain_debt[0] == pytest.approx(4e-3)
    # a passivity-method switch starts fresh: only this tick is booked (P_obs dt = -1e-3 J, gamma 0)
    s = ctl.step(params.with_method(schedule="constant", passivity="model_based"), _inputs(v=0.1, f_c=10.0))
    assert s.gain_debt[0] == 0.0
    assert s.e_obs_gain[0] == pytest.approx(-1e-3)
    # and back to TDPA: the old debt is gone, the new one counts from here
    s = ctl.step(params.with_method(schedule="constant"), _inputs(v=0.1, f_c=10.0))
    assert s.gain_debt[0] == pytest.approx(1e-3)
    assert s.e_obs_gain[0] == pytest.approx(-1e-3)


@settings(max_examples=60, deadline=None)
@given(
    seq=st.lists(
        st.tuples(
            st.floats(-200.0, 200.0), st.floats(-3.0, 3.0), st.floats(-500.0, 500.0), st.floats(-50.0, 50.0),
            st.floats(0.0, 1.0),
        ),
        min_size=1,
        max_size=50,
    ),
    limit=st.floats(0.1, 100.0),
    rate=st.floats(1.0, 1e5),
    method=st.sampled_from(PASSIVITY_METHODS),
)
def test_force_and_rate_limits_hold(seq, limit, rate, method) -> None:
    params = _params(force_limit_N=limit, force_rate_limit_N_s=rate).with_method(passivity=method)
    ctl = MasterController(1, DT)
    u_prev = 0.0
    for f_h, v, f_c, f_e, fade in seq:
        s = ctl.step(params, _inputs(f_h, v, f_c, f_e, 0.1, fade=fade))
        u = float(s.force_command[0])
        assert abs(u) <= limit
        assert abs(u - u_prev) <= rate * DT * (1 + 1e-12) + 1e-12
        u_prev = u


def test_rate_limit_ramp_hand() -> None:
    # rate 1000 N/s at 1 kHz: 1 N per tick toward the unlimited command -36 N (see the hand tick above);
    # force limit 2.5 N: -1, -2, -2.5, -2.5
    params = _params(channel_tdpa=False, schedule=GainScheduleParams(kind="constant", alpha_max=1.4),
                     force_rate_limit_N_s=1000.0, force_limit_N=2.5)
    ctl = MasterController(1, DT)
    got = [ctl.step(params, _inputs(f_h=10.0, v=0.2, f_c=30.0)).force_command[0] for _ in range(4)]
    np.testing.assert_allclose(got, [-1.0, -2.0, -2.5, -2.5])


def test_slave_fade_scales_received_forces_and_hold_of_missing_f_h() -> None:
    params = _params(channel_tdpa=False, schedule=GainScheduleParams(kind="constant", alpha_max=1.0),
                     passivity=PassivityParams(method="none"))
    ctl = MasterController(1, DT)
    s = ctl.step(params, _inputs(f_h=4.0, v=0.0, f_c=10.0, slave_fade=0.25))
    # F~_m = C2 * 0.25 * 10 = 2.5; u = 1 * 4 - 2.5 = 1.5
    assert s.f_m[0] == pytest.approx(2.5)
    assert s.force_command[0] == pytest.approx(1.5)
    # no new F/T sample: the last conditioned F_h is held (not accepted)
    s = ctl.step(params, _inputs(f_h=None, v=0.0, f_c=10.0))
    assert s.f_h[0] == 4.0 and not s.f_h_accepted
    assert s.force_command[0] == pytest.approx(4.0 - 10.0)


def test_position_integrates_velocity() -> None:
    ctl = MasterController(1, DT)
    for v in (0.1, 0.2, -0.05):
        s = ctl.step(_params(), _inputs(v=v))
    assert s.x_m[0] == pytest.approx((0.1 + 0.2 - 0.05) * DT)


@pytest.mark.parametrize(
    "kwargs",
    [{"c2": -1.0}, {"alpha_rate_max_per_s": 0.0}, {"force_limit_N": float("nan")},
     {"force_rate_limit_N_s": -1.0}, {"beta_max_Ns_m": float("inf")}],
)
def test_invalid_master_parameters(kwargs: dict) -> None:
    with pytest.raises(MasterParamError):
        MasterParams(**kwargs)


@pytest.mark.parametrize("n_dof, dt", [(0, 1e-3), (1, 0.0), (1, float("nan"))])
def test_invalid_controller_construction(n_dof: int, dt: float) -> None:
    with pytest.raises(MasterParamError):
        MasterController(n_dof, dt)


def test_six_dof_axes_are_independent() -> None:
    params = _params(channel_tdpa=False)
    ctl6 = MasterController(6, DT)
    ctl1 = MasterController(1, DT)
    rows = [(5.0, 0.1, 2.0, 3.0), (8.0, -0.2, -30.0, 14.0)]
    for f_h, v, f_c, f_e in rows:
        f = np.array([f_h, 0.0, -f_h, 1.0, 0.0, 0.0])
        s6 = ctl6.step(params, MasterInputs(f, np.array([v, 0, -v, 0, 0, 0]), np.array([f_c, 0, -f_c, 0, 0, 0]),
                                            np.array([f_e, 0, f_e, 0, 0, 0]), np.zeros(6)))
        s1 = ctl1.step(params, _inputs(f_h, v, f_c, f_e))
    assert s6.force_command.shape == (6,)
    assert s6.force_command[0] == pytest.approx(s1.force_command[0])
    assert s6.force_command[2] == pytest.approx(-s1.force_command[0])  # mirrored axis, per-axis schedule
