"""Simulation models of the master side: haptic device (eq. 6), operator, handle F/T sensor, and the
desired trajectory of the paper's experiments (Sec. 5).

Device (eq. 6), with the actuator command u = alpha F_h - F~_m - gamma V_m that the controller sends:
    M dV_m/dt = F_h + u - B V_m - F_mu(V_m),   F_mu = mu tanh(V_m / v_s)   (smoothed Coulomb friction)
which is eq. 6's (1 + alpha) F_h - F~_m - (B + gamma) V_m - F_mu.

Operator: a hand of mass m_h rigidly holding the handle, driven by a PD "muscle" force toward the
desired trajectory, F_mus = K_h (x_d - x_m) + B_h (dx_d - V_m). The handle sensor measures the
interaction force F_h = F_mus - m_h dV_m/dt. The controller uses the sensor sample taken at the start of
the tick (the previous tick's interaction force), i.e. one sample of sensing latency, as on hardware.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from lff_common.jit import kernel

__all__ = [
    "DeviceModelError",
    "HapticDeviceParams",
    "OperatorParams",
    "FTSensorParams",
    "TrajectorySegment",
    "Trajectory",
    "paper_trajectory",
    "DeviceSim",
    "device_sense_kernel",
    "device_step_kernel",
    "sensor_bias_kernel",
    "trajectory_desired_kernel",
    "warm_up",
]

FloatArray = NDArray[np.float64]


class DeviceModelError(ValueError):
    """Simulation model parameters out of range."""


def _nonneg(owner: object, *names: str) -> None:
    for name in names:
        value = getattr(owner, name)
        if not math.isfinite(value) or value < 0.0:
            raise DeviceModelError(f"{name} must be finite and >= 0, got {value}")


@dataclass(frozen=True)
class HapticDeviceParams:
    """mass_kg M, damping_Ns_m B, coulomb_N mu |F_N|, coulomb_v_smooth_m_s: tanh smoothing velocity."""

    mass_kg: float = 4.0
    damping_Ns_m: float = 2.0
    coulomb_N: float = 2.0
    coulomb_v_smooth_m_s: float = 0.005

    def __post_init__(self) -> None:
        _nonneg(self, "damping_Ns_m", "coulomb_N")
        if not self.mass_kg > 0.0:
            raise DeviceModelError(f"mass_kg must be > 0, got {self.mass_kg}")
        if not self.coulomb_v_smooth_m_s > 0.0:
            raise DeviceModelError("coulomb_v_smooth_m_s must be > 0")

    def friction(self, v: FloatArray) -> FloatArray:
        return self.coulomb_N * np.tanh(v / self.coulomb_v_smooth_m_s)


@dataclass(frozen=True)
class OperatorParams:
    """hand_mass_kg m_h, kp_N_m K_h, kd_Ns_m B_h of the operator model."""

    hand_mass_kg: float = 0.5
    kp_N_m: float = 300.0
    kd_Ns_m: float = 3.0

    def __post_init__(self) -> None:
        _nonneg(self, "hand_mass_kg", "kp_N_m", "kd_Ns_m")


@dataclass(frozen=True)
class FTSensorParams:
    """noise_std_N: white Gaussian noise per axis [N]; bias_N: constant offset on axis 0 [N]."""

    noise_std_N: float = 0.0
    bias_N: float = 0.0
    seed: int = 1

    def __post_init__(self) -> None:
        _nonneg(self, "noise_std_N")


@dataclass(frozen=True)
class TrajectorySegment:
    """``cycles`` raised-cosine strokes x = offset + amplitude (1 - cos(2 pi f t)) / 2 at ``frequency_hz``,
    followed by ``rest_s`` at the offset. ``label``: phase label of the segment (``free``/``contact``)."""

    frequency_hz: float
    cycles: int
    amplitude_m: float
    rest_s: float = 0.5
    label: str = "free"

    @property
    def duration_s(self) -> float:
        return self.cycles / self.frequency_hz + self.rest_s


@kernel
def trajectory_desired_kernel(segments: FloatArray, start_rest_s: float, offset_m: float,
                              t: float) -> tuple[float, float]:
    """x_d(t) [m] and dx_d/dt [m/s] of a trajectory: ``start_rest_s`` [s] at ``offset_m`` [m], then the
    segments, one row each of ``segments`` (m, 4): frequency_hz, cycles, amplitude_m, rest_s (see
    :class:`TrajectorySegment`); the offset after the end."""
    tau = t - start_rest_s
    if tau < 0.0:
        return offset_m, 0.0
    for k in range(segments.shape[0]):
        frequency, cycles, amplitude, rest = segments[k, 0], segments[k, 1], segments[k, 2], segments[k, 3]
        stroke = cycles / frequency
        if tau < stroke:
            w = 2.0 * math.pi * frequency
            return (
                offset_m + 0.5 * amplitude * (1.0 - math.cos(w * tau)),
                0.5 * amplitude * w * math.sin(w * tau),
            )
        tau -= cycles / frequency + rest
        if tau < 0.0:
            return offset_m, 0.0
    return offset_m, 0.0


@dataclass(frozen=True)
class Trajectory:
    segments: tuple[TrajectorySegment, ...]
    start_rest_s: float = 0.5
    offset_m: float = 0.0

    @cached_property
    def segment_table(self) -> FloatArray:
        """The segments packed for :func:`trajectory_desired_kernel`, (m, 4) float64: frequency_hz,
        cycles, amplitude_m, rest_s per row (computed once; do not modify)."""
        table = np.array([[s.frequency_hz, s.cycles, s.amplitude_m, s.rest_s] for s in self.segments],
                         dtype=np.float64).reshape(len(self.segments), 4)
        return np.ascontiguousarray(table)

    @property
    def duration_s(self) -> float:
        return self.start_rest_s + sum(s.duration_s for s in self.segments)

    def segment_bounds(self) -> list[tuple[float, float, str]]:
        t0 = self.start_rest_s
        out = []
        for seg in self.segments:
            out.append((t0, t0 + seg.duration_s, seg.label))
            t0 += seg.duration_s
        return out

    def desired(self, t: float) -> tuple[float, float]:
        """x_d(t) [m] and dx_d/dt [m/s]."""
        x_d, dx_d = trajectory_desired_kernel(self.segment_table, float(self.start_rest_s), float(self.offset_m),
                                              float(t))
        return float(x_d), float(dx_d)


def paper_trajectory(
    free_amplitude_m: float = 0.12, push_amplitude_m: float = 0.3, push_frequency_hz: float = 0.2, pushes: int = 2
) -> Trajectory:
    """Sec. 5: two 0.36 Hz free-motion cycles, four 0.72 Hz cycles, then slow pushes past the wall."""
    return Trajectory(
        segments=(
            TrajectorySegment(0.36, 2, free_amplitude_m, label="free"),
            TrajectorySegment(0.72, 4, free_amplitude_m, label="free"),
            TrajectorySegment(push_frequency_hz, pushes, push_amplitude_m, label="contact"),
        )
    )


@kernel
def sensor_bias_kernel(f_h_true: FloatArray, bias_N: float, f_meas: FloatArray) -> None:
    """The noise-free handle sensor reading into ``f_meas`` [N]: ``f_h_true`` [N] + ``bias_N`` on axis 0."""
    for i in range(f_h_true.shape[0]):
        f_meas[i] = f_h_true[i]
    f_meas[0] += bias_N


@kernel
def device_sense_kernel(f_h_true: FloatArray, bias_N: float, noise_std_N: float, rng: np.random.Generator,
                        f_meas: FloatArray) -> None:
    """The handle sensor's reading of the interaction force ``f_h_true`` [N] into ``f_meas`` [N]: + ``bias_N``
    on axis 0, + white Gaussian noise of ``noise_std_N`` [N] per axis (one draw of ``rng`` per axis in axis
    order when > 0, none otherwise: the stream of ``rng.normal(0, noise_std_N, n)``)."""
    sensor_bias_kernel(f_h_true, bias_N, f_meas)
    if noise_std_N > 0.0:
        for i in range(f_meas.shape[0]):
            f_meas[i] = f_meas[i] + rng.normal(0.0, noise_std_N)


@kernel
def device_step_kernel(x: FloatArray, v: FloatArray, f_h_true: FloatArray, x_d: float, dx_d: float, u: FloatArray,
                       dt: float, mass: float, damping: float, coulomb: float, v_smooth: float,
                       hand_mass: float, kp_hand: float, kd_hand: float) -> None:
    """One tick of device + hand (eq. 6 with the operator model), the command ``u`` [N] held, semi-implicit
    Euler. The hand's PD muscle pulls axis 0 toward ``x_d`` [m], ``dx_d`` [m/s] and holds the other axes at
    rest: F_mus = K_h (x_d - x) + B_h (dx_d - V) (``kp_hand`` [N/m], ``kd_hand`` [N s/m]); hand (``hand_mass``
    m_h [kg]) rigidly on the handle: (M + m_h) a = F_mus + u - B V - mu tanh(V / v_s) (``mass`` M [kg],
    ``damping`` B [N s/m], ``coulomb`` mu [N], ``v_smooth`` v_s [m/s]); F_h = F_mus - m_h a. Updated in
    place: ``x`` [m], ``v`` [m/s], ``f_h_true`` [N] (the interaction force of this tick)."""
    m_total = mass + hand_mass
    for i in range(x.shape[0]):
        vi = v[i]
        f_mus = -kp_hand * x[i] - kd_hand * vi
        if i == 0:
            f_mus += kp_hand * x_d + kd_hand * dx_d
        a = (f_mus + u[i] - damping * vi - coulomb * math.tanh(vi / v_smooth)) / m_total
        f_h_true[i] = f_mus - hand_mass * a
        v[i] = vi + a * dt
        x[i] = x[i] + v[i] * dt


@dataclass
class DeviceSim:
    """Haptic device + operator + handle F/T sensor, ``n_dof`` axes (the operator moves axis 0).

    ``x``, ``v`` and ``f_h_true`` are live, updated in place by :meth:`step` (copy one to keep a value
    across a step); :meth:`sense` returns new arrays."""

    n_dof: int
    device: HapticDeviceParams = field(default_factory=HapticDeviceParams)
    operator: OperatorParams = field(default_factory=OperatorParams)
    sensor: FTSensorParams = field(default_factory=FTSensorParams)
    x: FloatArray = field(init=False)
    v: FloatArray = field(init=False)
    f_h_true: FloatArray = field(init=False)
    _rng: np.random.Generator = field(init=False)

    def __post_init__(self) -> None:
        self.x = np.zeros(self.n_dof)
        self.v = np.zeros(self.n_dof)
        self.f_h_true = np.zeros(self.n_dof)
        self._rng = np.random.default_rng(self.sensor.seed)

    def sense(self) -> tuple[FloatArray, FloatArray]:
        """(F_h as the handle sensor reads it [N], V_m [m/s]) at the start of the tick (new arrays)."""
        f = np.empty(self.n_dof)
        std = float(self.sensor.noise_std_N)
        sensor_bias_kernel(self.f_h_true, float(self.sensor.bias_N), f)
        if std > 0.0:
            # device_sense_kernel's draws, made here (the same numpy stream, one per axis in axis order): a
            # generator passed into a kernel from Python costs ~7 us per call
            f += self._rng.normal(0.0, std, self.n_dof)
        return f, self.v.copy()

    def step(self, x_d: float, dx_d: float, u: FloatArray, dt: float) -> None:
        """Integrate one tick with the actuator command ``u`` held (semi-implicit Euler)."""
        op, dev = self.operator, self.device
        uu = np.ascontiguousarray(u, dtype=np.float64)
        if uu.shape != (self.n_dof,):
            raise ValueError(f"u must have shape ({self.n_dof},), got {uu.shape}")
        # the hand follows x_d on axis 0 and holds the other axes at rest;
        # hand rigidly on the handle: (M + m_h) a = F_mus + u - B V - F_mu
        device_step_kernel(self.x, self.v, self.f_h_true, float(x_d), float(dx_d), uu, float(dt),
                           float(dev.mass_kg), float(dev.damping_Ns_m), float(dev.coulomb_N),
                           float(dev.coulomb_v_smooth_m_s), float(op.hand_mass_kg), float(op.kp_N_m),
                           float(op.kd_Ns_m))


def warm_up(n_dof: int) -> None:
    """Compile the device simulation's kernels (sensor with and without noise, device step, trajectory), or
    load them from the on-disk cache, on a throwaway simulation: the device sim node calls this before its
    timer starts."""
    traj = paper_trajectory()
    for noise in (0.0, 0.1):
        sim = DeviceSim(n_dof, sensor=FTSensorParams(noise_std_N=noise))
        sim.sense()
        x_d, dx_d = traj.desired(1.0)
        sim.step(x_d, dx_d, np.zeros(n_dof), 0.001)
