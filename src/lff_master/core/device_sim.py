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

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "DeviceModelError",
    "HapticDeviceParams",
    "OperatorParams",
    "FTSensorParams",
    "TrajectorySegment",
    "Trajectory",
    "paper_trajectory",
    "DeviceSim",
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


@dataclass(frozen=True)
class Trajectory:
    segments: tuple[TrajectorySegment, ...]
    start_rest_s: float = 0.5
    offset_m: float = 0.0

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
        tau = t - self.start_rest_s
        if tau < 0.0:
            return self.offset_m, 0.0
        for seg in self.segments:
            stroke = seg.cycles / seg.frequency_hz
            if tau < stroke:
                w = 2.0 * math.pi * seg.frequency_hz
                return (
                    self.offset_m + 0.5 * seg.amplitude_m * (1.0 - math.cos(w * tau)),
                    0.5 * seg.amplitude_m * w * math.sin(w * tau),
                )
            tau -= seg.duration_s
            if tau < 0.0:
                return self.offset_m, 0.0
        return self.offset_m, 0.0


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


@dataclass
class DeviceSim:
    """Haptic device + operator + handle F/T sensor, ``n_dof`` axes (the operator moves axis 0)."""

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
        """(F_h as the handle sensor reads it [N], V_m [m/s]) at the start of the tick."""
        f = self.f_h_true.copy()
        f[0] += self.sensor.bias_N
        if self.sensor.noise_std_N > 0.0:
            f = f + self._rng.normal(0.0, self.sensor.noise_std_N, self.n_dof)
        return f, self.v.copy()

    def step(self, x_d: float, dx_d: float, u: FloatArray, dt: float) -> None:
        """Integrate one tick with the actuator command ``u`` held (semi-implicit Euler)."""
        op, dev = self.operator, self.device
        # the hand follows x_d on axis 0 and holds the other axes at rest
        f_mus = -op.kp_N_m * self.x - op.kd_Ns_m * self.v
        f_mus[0] += op.kp_N_m * x_d + op.kd_Ns_m * dx_d
        # hand rigidly on the handle: (M + m_h) a = F_mus + u - B V - F_mu
        a = (f_mus + u - dev.damping_Ns_m * self.v - dev.friction(self.v)) / (dev.mass_kg + op.hand_mass_kg)
        self.f_h_true = f_mus - op.hand_mass_kg * a
        self.v = self.v + a * dt
        self.x = self.x + self.v * dt
