"""Slave side (lff_slave.core): P-Fc coupling F_c = K_p (x_cmd - x_s) + K_d (v_cmd - v_s), the slave-side
channel PC (output energy <= E_in^M received + E0), the virtual slave mass and the unilateral wall."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lff_slave.core import (
    SlaveController,
    SlaveControllerParams,
    SlaveParamError,
    VirtualSlave,
    VirtualSlaveParams,
    VirtualWallParams,
    wall_force,
)

DT = 1e-3
A = np.array
NO_PC = SlaveControllerParams(kp_N_m=2500.0, kd_Ns_m=40.0, tdpa=False, force_limit_N=200.0)


def _step(ctl: SlaveController, params: SlaveControllerParams, x_cmd, v_cmd, x_s, v_s, dt=DT):
    return ctl.step(params, x_cmd=A([x_cmd], float), v_cmd=A([v_cmd], float), x_s=A([x_s], float),
                    v_s=A([v_s], float), dt=dt)


@pytest.mark.parametrize(
    "x_cmd, v_cmd, x_s, v_s, expected",
    [
        # 2500 (0.01 - 0) + 40 (0.2 - 0) = 25 + 8 = 33 N
        (0.01, 0.2, 0.0, 0.0, 33.0),
        # 2500 (0.05 - 0.06) + 40 (0 - 0.5) = -25 - 20 = -45 N
        (0.05, 0.0, 0.06, 0.5, -45.0),
        # 2500 * 0.1 = 250 -> clipped at the 200 N force limit
        (0.1, 0.0, 0.0, 0.0, 200.0),
        (-0.1, 0.0, 0.0, 0.0, -200.0),
        (0.3, 0.3, 0.3, 0.3, 0.0),  # tracking: no force
    ],
)
def test_p_fc_coupling_force(x_cmd, v_cmd, x_s, v_s, expected) -> None:
    s = _step(SlaveController(1), NO_PC, x_cmd, v_cmd, x_s, v_s)
    assert s.f_c[0] == pytest.approx(expected, rel=1e-12, abs=1e-12)
    assert not bool(s.limited[0])


def test_slave_pc_limits_output_to_the_budget_hand() -> None:
    params = SlaveControllerParams(kp_N_m=2500.0, kd_Ns_m=40.0, tdpa=True, e0_J=0.05, force_limit_N=200.0)
    ctl = SlaveController(1)
    # F_c = 2500 * 0.1 + 40 (0 - 1) = 210 -> clipped 200; V_s = 1: output 200 * 1 * 1e-3 = 0.2 J > budget
    # (W_s = 0 received + E0 0.05) -> F_c = 0.05 / (1 * 1e-3) = 50 N, the budget is used up exactly
    s = _step(ctl, params, 0.1, 0.0, 0.0, 1.0)
    assert bool(s.limited[0])
    assert s.f_c[0] == pytest.approx(50.0)
    assert s.w_s[0] == pytest.approx(0.0, abs=1e-15)
    assert ctl.energy.e_out[0] == pytest.approx(0.05)
    # equivalent position reference (admittance-type PC): x_ref = x_s + (F_c - K_d (v_cmd - v_s)) / K_p
    # = 0 + (50 + 40) / 2500 = 0.036 m
    assert s.x_ref[0] == pytest.approx(0.036)
    # no budget left: the next output tick is blocked to 0 N ...
    s = _step(ctl, params, 0.1, 0.0, 0.0, 1.0)
    assert s.f_c[0] == pytest.approx(0.0, abs=1e-9)
    # ... until the master's energy arrives: E_in^M = 0.01 J -> F_c = 0.01 / 1e-3 = 10 N
    ctl.energy.receive(A([0.01]))
    s = _step(ctl, params, 0.1, 0.0, 0.0, 1.0)
    assert s.f_c[0] == pytest.approx(10.0)


def test_slave_pc_never_limits_absorbing_ticks() -> None:
    params = SlaveControllerParams(tdpa=True, e0_J=0.0)
    ctl = SlaveController(1)
    # F_c = 2500 (0 - 0.05) = -125 N while V_s = +1: F_c V_s < 0, the slave port absorbs 0.125 J
    s = _step(ctl, params, 0.0, 0.0, 0.05, 1.0)
    assert not bool(s.limited[0])
    assert s.f_c[0] == pytest.approx(-125.0 - 40.0)  # + K_d (0 - 1) = -40
    assert ctl.energy.e_in[0] == pytest.approx(0.165)  # 165 N * 1 m/s * 1 ms into the channel
    assert ctl.energy.e_out[0] == 0.0


def test_slave_reset_clears_energy() -> None:
    ctl = SlaveController(1)
    ctl.energy.receive(A([1.0]))
    _step(ctl, NO_PC, 0.0, 0.0, 0.05, 1.0)
    ctl.reset()
    assert ctl.energy.e_in[0] == ctl.energy.e_out[0] == ctl.energy.e_in_remote[0] == 0.0


@settings(max_examples=80, deadline=None)
@given(
    seq=st.lists(
        st.tuples(st.floats(-1, 1), st.floats(-5, 5), st.floats(-1, 1), st.floats(-5, 5), st.floats(0, 0.05)),
        min_size=1,
        max_size=60,
    ),
    e0=st.floats(0.0, 0.2),
    limit=st.floats(1.0, 500.0),
)
def test_slave_output_never_exceeds_received_plus_e0(seq, e0, limit) -> None:
    params = SlaveControllerParams(tdpa=True, e0_J=e0, force_limit_N=limit)
    ctl = SlaveController(1)
    received = 0.0
    for x_cmd, v_cmd, x_s, v_s, de in seq:
        received += de  # E_in^M grows monotonically at the master
        ctl.energy.receive(A([received]))
        s = _step(ctl, params, x_cmd, v_cmd, x_s, v_s)
        assert abs(s.f_c[0]) <= limit
        assert ctl.energy.e_out[0] <= received + e0 + 1e-12
        # the PC only reduces the force (never flips or grows it)
        unlimited = np.clip(2500.0 * (x_cmd - x_s) + 40.0 * (v_cmd - v_s), -limit, limit)
        assert abs(s.f_c[0]) <= abs(unlimited) + 1e-12
        assert s.f_c[0] * unlimited >= 0.0


# ------------------------------------------------------------------------------ virtual slave and wall
WALL = VirtualWallParams(position_m=0.2, stiffness_N_m=1200.0, damping_Ns_m=10.0)


@pytest.mark.parametrize(
    "x, v, expected",
    [
        (0.1, 0.5, 0.0),  # before the wall
        (0.2, 0.5, 0.0),  # touching: no penetration
        (0.21, 0.0, 12.0),  # 1200 * 0.01 = 12 N
        (0.21, 0.5, 17.0),  # + damping 10 * 0.5 = 5 N
        (0.21, -2.0, 0.0),  # 12 - 20 < 0: a wall only pushes, never pulls
        (0.25, -0.5, 55.0),  # 1200 * 0.05 - 5 = 55 N
    ],
)
def test_wall_force(x, v, expected) -> None:
    f = wall_force(WALL, A([x, 0.0, 0.0]), A([v, 0.0, 0.0]))
    assert f[0] == pytest.approx(expected)
    assert f[1] == f[2] == 0.0  # the wall acts on x only


def test_wall_disabled() -> None:
    f = wall_force(VirtualWallParams(enabled=False), A([1.0]), A([0.0]))
    assert f[0] == 0.0


def test_virtual_slave_semi_implicit_euler() -> None:
    # M_s = 2 kg, b_s = 1 N s/m, F_c = 10 N, F_e = 4 N, from rest:
    # a = (10 - 4 - 0) / 2 = 3 -> v = 3e-3, x = 3e-6; next tick: a = (10 - 4 - 3e-3) / 2 = 2.9985
    # -> v = 3e-3 + 2.9985e-3 = 5.9985e-3, x = 3e-6 + 5.9985e-6 = 8.9985e-6
    p = VirtualSlaveParams(mass_kg=2.0, damping_Ns_m=1.0)
    s = VirtualSlave(1)
    s.step(p, A([10.0]), A([4.0]), DT)
    assert s.v[0] == pytest.approx(3e-3) and s.x[0] == pytest.approx(3e-6)
    s.step(p, A([10.0]), A([4.0]), DT)
    assert s.v[0] == pytest.approx(5.9985e-3) and s.x[0] == pytest.approx(8.9985e-6)


@pytest.mark.parametrize(
    "cls, kwargs",
    [
        (SlaveControllerParams, {"kp_N_m": -1.0}),
        (SlaveControllerParams, {"kd_Ns_m": float("nan")}),
        (SlaveControllerParams, {"e0_J": -0.1}),
        (SlaveControllerParams, {"force_limit_N": 0.0}),
        (VirtualSlaveParams, {"mass_kg": 0.0}),
        (VirtualSlaveParams, {"damping_Ns_m": -1.0}),
        (VirtualWallParams, {"stiffness_N_m": -1.0}),
        (VirtualWallParams, {"damping_Ns_m": -1.0}),
    ],
)
def test_invalid_slave_parameters(cls, kwargs) -> None:
    with pytest.raises(SlaveParamError):
        cls(**kwargs)


def test_faded_force_is_what_the_port_books() -> None:
    # F_c = K_p (x_cmd - x_s) = 1000 N/m * 0.01 m = 10 N, faded to 50 % -> 5 N acts; V_s = 0.1 m/s
    # energy out of the channel over dt = 1 ms: 5 N * 0.1 m/s * 1e-3 s = 5e-4 J (not the unfaded 1e-3 J)
    ctrl = SlaveController(1)
    p = SlaveControllerParams(kp_N_m=1000.0, kd_Ns_m=0.0, tdpa=False)
    step = ctrl.step(p, x_cmd=np.array([0.01]), v_cmd=np.array([0.0]), x_s=np.array([0.0]), v_s=np.array([0.1]),
                     dt=1e-3, fade=0.5)
    assert step.f_c[0] == pytest.approx(5.0)
    assert ctrl.energy.e_out[0] == pytest.approx(5e-4)
