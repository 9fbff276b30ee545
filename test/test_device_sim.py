"""Simulation models of the master side (device_sim.py): haptic device (eq. 6), operator, F/T sensor and the
paper's desired trajectory (Sec. 5).

Device with the actuator command u = alpha F_h - F~_m - gamma V_m:
    M dV/dt = F_h + u - B V - F_mu(V) = (1 + alpha) F_h - F~_m - (B + gamma) V - F_mu      (eq. 6)
Operator: F_mus = K_h (x_d - x) + B_h (dx_d - V); hand of mass m_h on the handle: F_h = F_mus - m_h dV/dt.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lff_common.jit import kernel
from lff_master.core.device_sim import (
    DeviceModelError,
    DeviceSim,
    FTSensorParams,
    HapticDeviceParams,
    OperatorParams,
    Trajectory,
    TrajectorySegment,
    device_sense_kernel,
    device_step_kernel,
    paper_trajectory,
    trajectory_desired_kernel,
)

DT = 1e-3
A = np.array
NO_HAND = OperatorParams(hand_mass_kg=0.0, kp_N_m=0.0, kd_Ns_m=0.0)


def test_free_device_hand_computed() -> None:
    # M = 4, B = 2, no friction, no operator, u = 8 N from rest:
    # a = 8 / 4 = 2 -> v = 2e-3, x = 2e-6 (semi-implicit Euler: x uses the new v)
    # a = (8 - 2 * 2e-3) / 4 = 1.999 -> v = 3.999e-3, x = 2e-6 + 3.999e-6 = 5.999e-6
    sim = DeviceSim(1, HapticDeviceParams(mass_kg=4.0, damping_Ns_m=2.0, coulomb_N=0.0), NO_HAND)
    sim.step(0.0, 0.0, A([8.0]), DT)
    assert sim.v[0] == pytest.approx(2e-3) and sim.x[0] == pytest.approx(2e-6)
    sim.step(0.0, 0.0, A([8.0]), DT)
    assert sim.v[0] == pytest.approx(3.999e-3) and sim.x[0] == pytest.approx(5.999e-6)
    assert sim.f_h_true[0] == 0.0  # no hand on the handle


def test_operator_and_handle_force_hand_computed() -> None:
    # K_h = 300, B_h = 3, m_h = 0.5, M = 4, no B, no friction, u = 0, from rest, x_d = 0.01, dx_d = 0.1:
    # F_mus = 300 * 0.01 + 3 * 0.1 = 3.3 N; a = 3.3 / (4 + 0.5) = 0.733333 m/s^2
    # F_h = F_mus - m_h a = 3.3 - 0.366667 = 2.933333 N = M a (eq. 6 with u = 0)
    sim = DeviceSim(1, HapticDeviceParams(mass_kg=4.0, damping_Ns_m=0.0, coulomb_N=0.0),
                    OperatorParams(hand_mass_kg=0.5, kp_N_m=300.0, kd_Ns_m=3.0))
    sim.step(0.01, 0.1, A([0.0]), DT)
    assert sim.v[0] == pytest.approx(0.7333333333333333e-3)
    assert sim.f_h_true[0] == pytest.approx(2.9333333333333333)
    # the sensor reads the interaction force at the start of the next tick
    f, v = sim.sense()
    assert f[0] == pytest.approx(2.9333333333333333) and v[0] == sim.v[0]


@pytest.mark.parametrize(
    "v, expected",
    [
        (0.0, 0.0),
        (0.005, 2.0 * math.tanh(1.0)),  # 2 tanh(1) = 1.52318831
        (-0.005, -2.0 * math.tanh(1.0)),
        (1.0, 2.0),  # saturated: mu |F_N| = 2 N (tanh(200) = 1)
    ],
)
def test_smoothed_coulomb_friction(v: float, expected: float) -> None:
    dev = HapticDeviceParams(coulomb_N=2.0, coulomb_v_smooth_m_s=0.005)
    assert dev.friction(A([v]))[0] == pytest.approx(expected, rel=1e-12, abs=1e-15)


@settings(max_examples=80, deadline=None)
@given(
    x0=st.floats(-0.5, 0.5), v0=st.floats(-2.0, 2.0), u=st.floats(-60.0, 60.0), x_d=st.floats(-0.5, 0.5),
    dx_d=st.floats(-1.0, 1.0), mass=st.floats(0.5, 10.0), damping=st.floats(0.0, 10.0), coulomb=st.floats(0.0, 5.0),
    hand=st.floats(0.0, 2.0), alpha=st.floats(0.0, 3.0), f_m=st.floats(-50.0, 50.0), gamma=st.floats(0.0, 100.0),
)
def test_eq6_holds_for_every_step(x0, v0, u, x_d, dx_d, mass, damping, coulomb, hand, alpha, f_m, gamma) -> None:
    dev = HapticDeviceParams(mass_kg=mass, damping_Ns_m=damping, coulomb_N=coulomb)
    sim = DeviceSim(1, dev, OperatorParams(hand_mass_kg=hand, kp_N_m=300.0, kd_Ns_m=3.0))
    sim.x[:] = x0
    sim.v[:] = v0
    sim.step(x_d, dx_d, A([u]), DT)
    a = (sim.v[0] - v0) / DT
    f_h = sim.f_h_true[0]
    # M dV/dt = F_h + u - B V - F_mu
    rhs = f_h + u - damping * v0 - dev.friction(A([v0]))[0]
    assert mass * a == pytest.approx(rhs, rel=1e-9, abs=1e-9)
    # with the controller's command u = alpha F_h - F~_m - gamma V this is eq. 6 itself
    sim2 = DeviceSim(1, dev, OperatorParams(hand_mass_kg=0.0, kp_N_m=0.0, kd_Ns_m=0.0))
    sim2.v[:] = v0
    f_h2 = 7.0  # the hand-free case: F_h enters through the command only, so hold it in u
    u2 = (1.0 + alpha) * f_h2 - f_m - gamma * v0  # = F_h + (alpha F_h - F~_m - gamma V) with F_h = f_h2
    sim2.step(0.0, 0.0, A([u2]), DT)
    eq6 = (1.0 + alpha) * f_h2 - f_m - (damping + gamma) * v0 - dev.friction(A([v0]))[0]
    assert mass * (sim2.v[0] - v0) / DT == pytest.approx(eq6, rel=1e-9, abs=1e-9)


def test_operator_holds_the_other_axes() -> None:
    sim = DeviceSim(3, HapticDeviceParams(coulomb_N=0.0), OperatorParams(hand_mass_kg=0.0, kp_N_m=300.0, kd_Ns_m=3.0))
    sim.x[:] = [0.0, 0.01, -0.02]
    sim.step(0.0, 0.0, np.zeros(3), DT)
    # axis 1: F_mus = -300 * 0.01 = -3 N; axis 2: +6 N; axis 0 stays at rest on x_d = 0
    np.testing.assert_allclose(sim.f_h_true, [0.0, -3.0, 6.0])


def test_sensor_bias_and_noise() -> None:
    quiet = DeviceSim(2, sensor=FTSensorParams(bias_N=1.5))
    f, _ = quiet.sense()
    np.testing.assert_array_equal(f, [1.5, 0.0])  # the bias sits on axis 0 only
    assert quiet.f_h_true[0] == 0.0  # sensing does not change the true force
    a = DeviceSim(1, sensor=FTSensorParams(noise_std_N=0.5, seed=11))
    b = DeviceSim(1, sensor=FTSensorParams(noise_std_N=0.5, seed=11))
    xa = np.array([a.sense()[0][0] for _ in range(4000)])
    xb = np.array([b.sense()[0][0] for _ in range(4000)])
    np.testing.assert_array_equal(xa, xb)  # deterministic per seed
    assert xa.std() == pytest.approx(0.5, rel=0.05)
    assert abs(xa.mean()) < 0.05


# ----------------------------------------------------------------------------------------- trajectory
SEG = TrajectorySegment(frequency_hz=0.5, cycles=2, amplitude_m=0.1, rest_s=0.5, label="free")
TRAJ = Trajectory(segments=(SEG,), start_rest_s=0.5, offset_m=0.05)


@pytest.mark.parametrize(
    "t, x, dx",
    [
        (0.0, 0.05, 0.0),  # start rest: the offset
        (0.2, 0.05, 0.0),
        (0.5, 0.05, 0.0),  # stroke starts: 0.05 + 0.05 (1 - cos 0) = 0.05
        # quarter period (tau = 0.5 s, w = pi): x = 0.05 + 0.05 (1 - cos(pi/2)) = 0.1; dx = 0.05 pi = 0.1570796
        (1.0, 0.1, 0.05 * math.pi),
        (1.5, 0.15, 0.0),  # half period: the peak offset + amplitude, dx = 0.05 pi sin(pi) = 0
        (4.7, 0.05, 0.0),  # 2 cycles (4 s) done: the rest
        (99.0, 0.05, 0.0),  # after the end
    ],
)
def test_trajectory_desired(t: float, x: float, dx: float) -> None:
    got_x, got_dx = TRAJ.desired(t)
    assert got_x == pytest.approx(x, abs=1e-12)
    assert got_dx == pytest.approx(dx, abs=1e-12)


def test_trajectory_durations_and_bounds() -> None:
    assert SEG.duration_s == pytest.approx(4.5)  # 2 / 0.5 + 0.5
    assert TRAJ.duration_s == pytest.approx(5.0)
    p = paper_trajectory()
    # 0.5 + (2 / 0.36 + 0.5) + (4 / 0.72 + 0.5) + (2 / 0.2 + 0.5) = 23.1111 s
    assert p.duration_s == pytest.approx(23.11111111111111)
    bounds = p.segment_bounds()
    assert [b[2] for b in bounds] == ["free", "free", "contact"]
    assert bounds[0][0] == pytest.approx(0.5)
    assert bounds[1][0] == pytest.approx(0.5 + 2 / 0.36 + 0.5)
    assert bounds[2][1] == pytest.approx(p.duration_s)
    # frequencies of the paper: 0.36 Hz, 0.72 Hz, slow pushes peaking at 0.3 m (past the 0.2 m wall)
    assert [s.frequency_hz for s in p.segments] == [0.36, 0.72, 0.2]
    t = np.arange(0.0, p.duration_s, 1e-3)
    xs = np.array([p.desired(float(ti))[0] for ti in t])
    contact = t >= bounds[2][0]
    assert xs[contact].max() == pytest.approx(0.3, abs=1e-6)
    assert xs[~contact].max() == pytest.approx(0.12, abs=1e-6)
    assert xs.min() >= 0.0


@pytest.mark.parametrize(
    "cls, kwargs",
    [
        (HapticDeviceParams, {"mass_kg": 0.0}),
        (HapticDeviceParams, {"damping_Ns_m": -1.0}),
        (HapticDeviceParams, {"coulomb_N": float("nan")}),
        (HapticDeviceParams, {"coulomb_v_smooth_m_s": 0.0}),
        (OperatorParams, {"kp_N_m": -1.0}),
        (OperatorParams, {"hand_mass_kg": float("inf")}),
        (FTSensorParams, {"noise_std_N": -0.1}),
    ],
)
def test_invalid_device_parameters(cls, kwargs) -> None:
    with pytest.raises(DeviceModelError):
        cls(**kwargs)


# ------------------------------------------------------------------------------ kernels and live state
def test_sensor_noise_is_numpys_stream_and_state_is_in_place() -> None:
    sim = DeviceSim(3, sensor=FTSensorParams(noise_std_N=0.3, bias_N=0.5, seed=7))
    x, v, f_h = sim.x, sim.v, sim.f_h_true
    sim.step(0.01, 0.1, A([1.0, -2.0, 3.0]), DT)
    assert sim.x is x and sim.v is v and sim.f_h_true is f_h  # updated in place, never rebound
    twin = np.random.default_rng(7)
    for _ in range(50):
        f, vel = sim.sense()
        expected = sim.f_h_true.copy()
        expected[0] += 0.5
        np.testing.assert_array_equal(f, expected + twin.normal(0.0, 0.3, 3))  # rng.normal(0, std, n), drawn per axis
        assert f is not sim.f_h_true and vel is not sim.v


def test_trajectory_segment_table() -> None:
    np.testing.assert_array_equal(TRAJ.segment_table, [[0.5, 2.0, 0.1, 0.5]])
    assert TRAJ.segment_table is TRAJ.segment_table  # packed once
    assert Trajectory(()).segment_table.shape == (0, 4) and Trajectory(()).desired(3.0) == (0.0, 0.0)
    assert TRAJ == Trajectory(segments=(SEG,), start_rest_s=0.5, offset_m=0.05)  # still a plain frozen value
    assert hash(TRAJ) == hash(Trajectory(segments=(SEG,), start_rest_s=0.5, offset_m=0.05))


@kernel
def _device_loop(ticks, segments, u, x, v, f_h_true, rng, f_meas, out):
    for k in range(ticks):
        x_d, dx_d = trajectory_desired_kernel(segments, 0.5, 0.0, k * 1e-3)
        device_sense_kernel(f_h_true, 0.2, 0.1, rng, f_meas)
        out[k, 0] = x_d
        out[k, 1] = dx_d
        out[k, 2] = f_meas[0]
        out[k, 3] = f_meas[1]
        device_step_kernel(x, v, f_h_true, x_d, dx_d, u[k], 1e-3, 4.0, 2.0, 2.0, 0.005, 0.5, 300.0, 3.0)
        out[k, 4] = x[0]
        out[k, 5] = f_h_true[0]


def test_kernels_run_inside_one_compiled_loop_as_the_wrappers() -> None:
    traj = paper_trajectory()
    ticks = 3000
    u = np.random.default_rng(2).uniform(-5.0, 5.0, (ticks, 2))
    sim = DeviceSim(2, HapticDeviceParams(), OperatorParams(), FTSensorParams(noise_std_N=0.1, bias_N=0.2, seed=4))
    ref = np.zeros((ticks, 6))
    for k in range(ticks):
        x_d, dx_d = traj.desired(k * 1e-3)
        f, _ = sim.sense()
        ref[k, :4] = x_d, dx_d, f[0], f[1]
        sim.step(x_d, dx_d, u[k], 1e-3)
        ref[k, 4:] = sim.x[0], sim.f_h_true[0]
    out = np.zeros((ticks, 6))
    z = [np.zeros(2) for _ in range(3)]
    _device_loop(ticks, traj.segment_table, u, *z, np.random.default_rng(4), np.zeros(2), out)
    np.testing.assert_array_equal(out, ref)
    assert (ref[:, 1] != 0.0).any()
