"""Slave side (lff_slave.core): P-Fc coupling F_c = K_p (x_cmd - x_s) + K_d (v_cmd - v_s), the slave-side
channel PC (output energy <= E_in^M received + E0), the virtual slave mass and the unilateral wall."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lff_common.jit import kernel
from lff_slave.core import (
    SlaveController,
    SlaveControllerParams,
    SlaveParamError,
    VirtualSlave,
    VirtualSlaveParams,
    VirtualWallParams,
    plant_step_kernel,
    slave_step_kernel,
    wall_force,
    wall_force_kernel,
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
    # the shift is kept: the applied reference is now 0.036 m, not x_cmd 0.1 m
    assert s.x_app[0] == pytest.approx(0.036)
    # no budget left: no catch-up toward x_cmd (rate x budget / E0 = 0), the reference stays 0.036:
    # F_c = 2500 * 0.036 - 40 = 50 N, output 0.05 J > budget 0 -> blocked to 0 N, reference shifted to
    # x_s + (0 + 40) / 2500 = 0.016 m
    s = _step(ctl, params, 0.1, 0.0, 0.0, 1.0)
    assert bool(s.limited[0])
    assert s.f_c[0] == pytest.approx(0.0, abs=1e-9)
    assert s.x_app[0] == pytest.approx(0.016)
    # the master's energy arrives: E_in^M = 0.01 J -> budget 0.01 - 0.05 + 0.05 = 0.01 J, the drift is paid
    # off at catch-up 0.05 m/s x (0.01 / 0.05) = 0.01 m/s: reference 0.016 + 1e-5 m,
    # F_c = 2500 * 0.01601 - 40 = 0.025 N (within the budget: not limited). The memoryless PC of before
    # brought the whole 0.1 m error back here: 210 N, limited to 10 N, and 0 N again a tick later.
    ctl.energy.receive(A([0.01]))
    s = _step(ctl, params, 0.1, 0.0, 0.0, 1.0)
    assert not bool(s.limited[0])
    assert s.x_app[0] == pytest.approx(0.01601, abs=1e-12)
    assert s.f_c[0] == pytest.approx(0.025, abs=1e-9)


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
    x_prev = None
    for x_cmd, v_cmd, x_s, v_s, de in seq:
        received += de  # E_in^M grows monotonically at the master
        ctl.energy.receive(A([received]))
        budget = max(received - ctl.energy.e_out[0] + e0, 0.0)
        s = _step(ctl, params, x_cmd, v_cmd, x_s, v_s)
        assert abs(s.f_c[0]) <= limit
        assert ctl.energy.e_out[0] <= received + e0 + 1e-12
        # every tick the force is the P-Fc law on the applied reference (limited ticks: the reference
        # equivalent to the allowed force), never a force the reference does not explain
        law = np.clip(2500.0 * (s.x_app[0] - x_s) + 40.0 * (v_cmd - v_s), -limit, limit)
        assert s.f_c[0] == pytest.approx(law, abs=1e-9)
        if bool(s.limited[0]):
            assert s.f_c[0] * v_s * DT == pytest.approx(budget, abs=1e-12)  # uses the budget, no more
        elif x_prev is not None and s.x_app[0] != x_cmd:
            # the reference moved toward x_cmd by at most 5 |v_cmd| dt + 0.05 m/s dt
            assert abs(s.x_app[0] - x_prev) <= 5.0 * abs(v_cmd) * DT + 0.05 * DT + 1e-15
        x_prev = s.x_app[0]


# ------------------------------------------------------------------------------ applied reference
TRACK = SlaveControllerParams(kp_N_m=2500.0, kd_Ns_m=0.0, tdpa=False, force_limit_N=200.0, catchup_velocity_m_s=0.05)


def test_streamed_x_cmd_is_applied_as_it_is() -> None:
    # x_cmd advancing by v_cmd dt per packet (and 2 v_cmd dt after a lost packet, or 5 when several
    # packets arrive in one tick) is followed at once: the applied reference is x_cmd itself, bit for bit
    ctl = SlaveController(1)
    x = 0.0
    for k, n in enumerate([1, 1, 2, 1, 5, 1, 3]):
        v = 0.3
        x = x + n * v * DT
        s = _step(ctl, TRACK, x, v, 0.0, 0.0)
        assert s.x_app[0] == x, k
        assert s.f_c[0] == pytest.approx(min(2500.0 * x, 200.0)), k


def test_burst_of_master_data_becomes_a_ramp() -> None:
    # the end of a delay spike: x_cmd jumps 46 mm in one tick (200 ms of packets at once), v_cmd 0.2 m/s.
    # The reference follows 5 |v_cmd| dt = 1 mm of it plus catch-up 0.05 m/s * 1 ms = 0.05 mm:
    # 1.05 mm -> F_c = 2500 * 1.05e-3 = 2.625 N instead of the 115 N step of the raw x_cmd
    ctl = SlaveController(1)
    _step(ctl, TRACK, 0.0, 0.2, 0.0, 0.0)
    s = _step(ctl, TRACK, 0.046, 0.2, 0.0, 0.0)
    assert s.x_app[0] == pytest.approx(1.05e-3, abs=1e-15)
    assert s.f_c[0] == pytest.approx(2.625, abs=1e-9)
    # next packet streams on (x_cmd + v_cmd dt = + 0.2 mm): followed, plus 0.05 mm catch-up
    s = _step(ctl, TRACK, 0.0462, 0.2, 0.0, 0.0)
    assert s.x_app[0] == pytest.approx(1.3e-3, abs=1e-15)
    assert s.f_c[0] == pytest.approx(3.25, abs=1e-9)


def test_held_x_cmd_then_jump_ramps_at_the_catch_up_rate() -> None:
    # master silent: the node fades v_cmd to 0 and holds x_cmd; data back with x_cmd 10 mm further:
    # with v_cmd 0 nothing is followed at once, the 10 mm close at 0.05 m/s = 0.05 mm per tick
    ctl = SlaveController(1)
    _step(ctl, TRACK, 0.1, 0.0, 0.1, 0.0)
    for k in range(1, 4):
        s = _step(ctl, TRACK, 0.11, 0.0, 0.1, 0.0)
        assert s.x_app[0] == pytest.approx(0.1 + k * 5e-5, abs=1e-15)
        assert s.f_c[0] == pytest.approx(2500.0 * k * 5e-5, abs=1e-9)  # 0.125, 0.25, 0.375 N
    # the reference reaches x_cmd exactly and stays on it
    for _ in range(200):
        s = _step(ctl, TRACK, 0.11, 0.0, 0.1, 0.0)
    assert s.x_app[0] == 0.11


def test_a_retracting_master_is_followed_while_drift_is_paid_off() -> None:
    # reference 20 mm behind x_cmd; the master retracts at 0.15 m/s (x_cmd -0.15 mm per tick): the
    # reference follows that motion (-0.15 mm) and closes 0.05 mm of drift: net -0.1 mm per tick, i.e.
    # the force falls instead of being pushed up by a catch-up toward where x_cmd was
    ctl = SlaveController(1)
    _step(ctl, TRACK, 0.2, 0.0, 0.2, 0.0)
    x = 0.22
    _step(ctl, TRACK, x, 0.0, 0.2, 0.0)  # (a jump of 20 mm with v_cmd 0: +0.05 mm)
    for k in range(1, 4):
        x -= 0.15e-3
        s = _step(ctl, TRACK, x, -0.15, 0.2, 0.0)
        assert s.x_app[0] == pytest.approx(0.2 + 5e-5 - k * 1e-4, abs=1e-15)


def test_limited_tick_keeps_the_shifted_reference_no_chatter() -> None:
    # contact, empty budget (E0 0): x_cmd 40 mm ahead of the slave. Tick 1, slave moving in (V_s > 0):
    # F_c = 2500 * 0.04 = 100 N would put out energy -> 0 N, reference shifted to x_s (0 N).
    # Tick 2, slave pushed back by the wall (V_s < 0): the memoryless PC applied the full 100 N again
    # (not limited: the port absorbs), tick 3 cut it to 0 again, and so on at the control rate.
    # Now the reference stays at x_s: 0 N, no catch-up while the budget is empty.
    p = SlaveControllerParams(kp_N_m=2500.0, kd_Ns_m=0.0, tdpa=True, e0_J=0.0, catchup_velocity_m_s=0.05)
    ctl = SlaveController(1)
    s = _step(ctl, p, 0.04, 0.0, 0.0, 0.01)
    assert bool(s.limited[0]) and s.f_c[0] == 0.0 and s.x_app[0] == 0.0
    for v_s in (-0.01, 0.01, -0.01):
        s = _step(ctl, p, 0.04, 0.0, 0.0, v_s)
        assert s.f_c[0] == 0.0 and s.x_app[0] == 0.0
    # energy arrives (1 J >= E0... with E0 0 any budget gives the full rate): 0.05 mm per tick again
    ctl.energy.receive(A([1.0]))
    s = _step(ctl, p, 0.04, 0.0, 0.0, 0.0)
    assert s.x_app[0] == pytest.approx(5e-5, abs=1e-15) and s.f_c[0] == pytest.approx(0.125, abs=1e-9)


def test_limited_faded_tick_stores_the_unfaded_reference() -> None:
    # fade 0.5: F_c = 0.5 * 2500 * 0.1 = 125 N, V_s 1 m/s, budget E0 0.05 J -> 50 N allowed; the stored
    # reference is the one whose unfaded force is 50 / 0.5 = 100 N: x_s + 100 / 2500 = 0.04 m
    p = SlaveControllerParams(kp_N_m=2500.0, kd_Ns_m=0.0, tdpa=True, e0_J=0.05)
    ctl = SlaveController(1)
    s = ctl.step(p, x_cmd=A([0.1]), v_cmd=A([0.0]), x_s=A([0.0]), v_s=A([1.0]), dt=DT, fade=0.5)
    assert bool(s.limited[0]) and s.f_c[0] == pytest.approx(50.0)
    assert s.x_app[0] == pytest.approx(0.04)


def test_reset_forgets_the_applied_reference() -> None:
    ctl = SlaveController(1)
    _step(ctl, TRACK, 0.0, 0.0, 0.0, 0.0)
    _step(ctl, TRACK, 0.1, 0.0, 0.0, 0.0)  # ramping
    ctl.reset()
    s = _step(ctl, TRACK, 0.05, 0.0, 0.0, 0.0)  # first tick after a reset takes x_cmd as it is
    assert s.x_app[0] == 0.05 and s.f_c[0] == pytest.approx(125.0)


def test_six_dof_references_are_independent() -> None:
    ctl = SlaveController(3)
    p = TRACK
    z = np.zeros(3)
    ctl.step(p, x_cmd=z, v_cmd=z, x_s=z, v_s=z, dt=DT)
    s = ctl.step(p, x_cmd=A([1e-4, 0.05, -0.05]), v_cmd=A([0.1, 0.0, 0.0]), x_s=z, v_s=z, dt=DT)
    # axis 0: 0.1 mm within 5 * 0.1 m/s * 1 ms = 0.5 mm: followed; axes 1, 2: +-0.05 mm catch-up only
    assert s.x_app.tolist() == pytest.approx([1e-4, 5e-5, -5e-5], abs=1e-15)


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
        (SlaveControllerParams, {"catchup_velocity_m_s": 0.0}),
        (SlaveControllerParams, {"catchup_velocity_m_s": float("inf")}),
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


# ------------------------------------------------------------------------------ kernels and live state
def test_state_is_updated_in_place_and_step_results_are_copies() -> None:
    p = SlaveControllerParams(tdpa=True, e0_J=0.05)
    ctl = SlaveController(2)
    state = (ctl.x_app, ctl.x_cmd_prev, ctl.has_prev, ctl.energy.e_in, ctl.energy.e_out, ctl.energy.e_in_remote)
    x_cmd = A([0.01, -0.02])
    s1 = ctl.step(p, x_cmd=x_cmd, v_cmd=A([0.1, 0.0]), x_s=np.zeros(2), v_s=A([0.2, -0.1]), dt=DT)
    kept = s1.x_app.copy()
    assert s1.x_app is not ctl.x_app and ctl.has_prev[0] == 1.0
    x_cmd[:] = 1.0  # the caller's array is not the controller's memory of x_cmd
    assert ctl.x_cmd_prev.tolist() == [0.01, -0.02]
    ctl.step(p, x_cmd=A([0.5, 0.5]), v_cmd=A([0.0, 0.0]), x_s=np.zeros(2), v_s=A([0.2, -0.1]), dt=DT)
    np.testing.assert_array_equal(s1.x_app, kept)  # a kept result does not move with the state
    ctl.reset()
    for a, b in zip(state, (ctl.x_app, ctl.x_cmd_prev, ctl.has_prev, ctl.energy.e_in, ctl.energy.e_out,
                            ctl.energy.e_in_remote)):
        assert a is b and not a.any()  # never rebound; reset zeroes in place
    plant = VirtualSlave(2)
    x, v = plant.x, plant.v
    plant.step(VirtualSlaveParams(), A([1.0, 2.0]), np.zeros(2), DT)
    assert plant.x is x and plant.v is v and v.tolist() == pytest.approx([5e-4, 1e-3])


@kernel
def _slave_loop(ticks, x_cmd, v_cmd, x_app, x_cmd_prev, has_prev, e_in, e_out, e_in_remote, x, v, f_c, w_s,
                limited, x_ref, f_e, out):
    for k in range(ticks):
        wall_force_kernel(x, v, 0.01, 1200.0, 10.0, True, f_e)
        slave_step_kernel(x_app, x_cmd_prev, has_prev, e_in, e_out, e_in_remote, x_cmd[k], v_cmd[k], x, v,
                          np.zeros(x.shape[0]), 2500.0, 40.0, True, 0.05, 200.0, 0.05, 0.0, 1e-3, 1.0, f_c, w_s,
                          limited, x_ref)
        out[k, 0] = f_c[0]
        out[k, 1] = w_s[0]
        out[k, 2] = limited[0]
        out[k, 3] = x_ref[0]
        out[k, 4] = f_e[0]
        plant_step_kernel(x, v, f_c, f_e, 2.0, 0.0, 1e-3)
        out[k, 5] = x[0]


def test_kernels_run_inside_one_compiled_loop_as_the_wrappers() -> None:
    # the offline lockstep calls the kernels from compiled code: the same numbers as the objects
    rng = np.random.default_rng(3)
    ticks = 400
    x_cmd = np.cumsum(rng.uniform(-0.5e-3, 1.5e-3, (ticks, 1)), axis=0)
    v_cmd = rng.uniform(-0.5, 0.5, (ticks, 1))
    p = SlaveControllerParams(kp_N_m=2500.0, kd_Ns_m=40.0, tdpa=True, e0_J=0.05, force_limit_N=200.0,
                              catchup_velocity_m_s=0.05)
    wall, plant_p = VirtualWallParams(position_m=0.01, stiffness_N_m=1200.0, damping_Ns_m=10.0), VirtualSlaveParams()
    ctl, plant = SlaveController(1), VirtualSlave(1)
    ctl.energy.receive(A([0.2]))  # some master energy: the slave reaches the wall, the PC still limits
    ref = np.zeros((ticks, 6))
    for k in range(ticks):
        f_e = wall_force(wall, plant.x, plant.v)
        s = ctl.step(p, x_cmd=x_cmd[k], v_cmd=v_cmd[k], x_s=plant.x, v_s=plant.v, dt=1e-3)
        ref[k, :5] = s.f_c[0], s.w_s[0], float(s.limited[0]), s.x_ref[0], f_e[0]
        plant.step(plant_p, s.f_c, f_e, 1e-3)
        ref[k, 5] = plant.x[0]
    z = [np.zeros(1) for _ in range(13)]
    z[5][0] = 0.2  # e_in_remote
    out = np.zeros((ticks, 6))
    _slave_loop(ticks, x_cmd, v_cmd, *z, out)
    np.testing.assert_array_equal(out, ref)
    assert ref[:, 2].any() and (ref[:, 4] > 0.0).any()  # the PC and the wall both acted
