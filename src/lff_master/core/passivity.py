"""Passivity controllers of the gain port (paper Sec. 4, eq. 4, 5, 9, 10, 11).

The local force feedback gain makes the port ``<F_h, V_m> -> <(1+alpha) F_h, V_m>`` active (eq. 4:
P_active = alpha F_h V_m). It is made passive by damping injection gamma [N s/m] on the master device:

- ``none``: gamma = 0 (the unpassivated varying gain of Fig. 12).
- ``full``: eq. 5, gamma = alpha F_h / V_m whenever alpha F_h V_m > 0: the naive always-on damping that
  dissipates all the active power of the gain.
- ``model_based``: eq. 9, gamma = max(0, -M alpha_dot / (2 (1 + alpha)) - B): keeps the perceived 2-port of
  the apparent inertia M~ = M / (1 + alpha) passive (eq. 7-8), using the controller's *model* of the
  device's M and B.
- ``tdpa``: eq. 10-11, power-based TDPA: P_obs = F_h V_m - F~_m V_m, gamma = -P_obs / V_m^2 when
  P_obs < 0. Model-free.

Guards: 1/V^2 uses max(V^2, v_floor^2); gamma is capped at gamma_max; gamma >= 0 always, so the
controller can only dissipate, never add energy. When the cap or the floor leaves part of the required
dissipation undone, that energy is kept as a debt [J] and dissipated as soon as the velocity allows
(power-based otherwise: surplus dissipation is never banked, so no energy accumulates).

Passive force filter (against the TDPA chatter the paper notes in Sec. 5): with ``gamma_release_s`` > 0
the injected damping rises at once but decays with that time constant instead of dropping to zero,
gamma = max(gamma_required, gamma_prev exp(-dt / tau)). Extra damping only dissipates, so the filtered
controller stays passive while its force is smooth.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "PassivityError",
    "PassivityParams",
    "PASSIVITY_METHODS",
    "GainPortState",
    "GainPortResult",
    "gain_port_step",
    "model_based_gamma",
    "full_dissipation_gamma",
]

FloatArray = NDArray[np.float64]
Method = Literal["none", "full", "model_based", "tdpa"]
PASSIVITY_METHODS: tuple[str, ...] = ("none", "full", "model_based", "tdpa")


class PassivityError(ValueError):
    """Passivity controller parameters are out of range."""


@dataclass(frozen=True)
class PassivityParams:
    """Gain-port passivity controller parameters.

    method: none, full (eq. 5), model_based (eq. 9), tdpa (eq. 10-11).
    model_mass_kg / model_damping_Ns_m: the controller's model M, B of the device (eq. 9).
    v_floor_m_s: velocity floor of the 1/V^2 guard [m/s], > 0.
    gamma_max_Ns_m: cap of the injected damping [N s/m], >= 0.
    gamma_release_s: passive force filter release time constant [s]; 0 disables the filter.
    """

    method: Method = "tdpa"
    model_mass_kg: float = 4.0
    model_damping_Ns_m: float = 2.0
    v_floor_m_s: float = 1e-4
    gamma_max_Ns_m: float = 1e5
    gamma_release_s: float = 0.0

    def __post_init__(self) -> None:
        if self.method not in PASSIVITY_METHODS:
            raise PassivityError(f"unknown passivity method {self.method!r}; expected one of {PASSIVITY_METHODS}")
        for name, lower, strict in (
            ("model_mass_kg", 0.0, True),
            ("model_damping_Ns_m", 0.0, False),
            ("v_floor_m_s", 0.0, True),
            ("gamma_max_Ns_m", 0.0, False),
            ("gamma_release_s", 0.0, False),
        ):
            value = getattr(self, name)
            if not np.isfinite(value) or value < lower or (strict and value == lower):
                rel = ">" if strict else ">="
                raise PassivityError(f"{name} must be finite and {rel} {lower}, got {value}")


@dataclass
class GainPortState:
    """Memory of the gain-port controller (one entry per DoF)."""

    n_dof: int
    gamma: FloatArray = field(init=False)
    debt_J: FloatArray = field(init=False)
    e_obs_J: FloatArray = field(init=False)

    def __post_init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Observer reset (on a method switch): debt and observed energy start from zero."""
        self.gamma = np.zeros(self.n_dof)
        self.debt_J = np.zeros(self.n_dof)
        self.e_obs_J = np.zeros(self.n_dof)


@dataclass(frozen=True)
class GainPortResult:
    gamma: FloatArray  # injected damping [N s/m]
    p_obs: FloatArray  # eq. 10 observed power before the PC [W]
    e_obs_J: FloatArray  # cumulative observed energy after the PC, sum of (P_obs + gamma V^2) dt [J]
    debt_J: FloatArray  # tdpa: created energy not yet dissipated (cap/floor bound) [J]
    active: NDArray[np.bool_]


def full_dissipation_gamma(alpha: FloatArray, f_h: FloatArray, v_m: FloatArray, v_floor: float) -> FloatArray:
    """Eq. 5: gamma = alpha F_h V_m / V_m^2 when the active power alpha F_h V_m (eq. 4) is positive."""
    p_active = alpha * f_h * v_m
    return np.where(p_active > 0.0, p_active / np.maximum(v_m * v_m, v_floor * v_floor), 0.0)


def model_based_gamma(alpha: FloatArray, alpha_dot: FloatArray, mass_kg: float, damping_Ns_m: float) -> FloatArray:
    """Eq. 9: gamma >= -M alpha_dot / (2 (1 + alpha)) - B, taken with equality and clipped at 0."""
    return np.maximum(0.0, -mass_kg * alpha_dot / (2.0 * (1.0 + alpha)) - damping_Ns_m)


def gain_port_step(
    params: PassivityParams,
    state: GainPortState,
    *,
    f_h: FloatArray,
    v_m: FloatArray,
    f_m: FloatArray,
    alpha: FloatArray,
    alpha_dot: FloatArray,
    dt: float,
) -> GainPortResult:
    """One control tick of the gain-port passivity controller; updates ``state`` in place.

    f_h: conditioned handle force F_h [N]; v_m: device velocity V_m [m/s]; f_m: the bilateral
    controller's force on the device F~_m [N]; alpha, alpha_dot: current gain and its rate.
    """
    v2 = v_m * v_m
    p_obs = (f_h - f_m) * v_m  # eq. 10
    method = params.method
    if method == "none":
        gamma_req = np.zeros(np.shape(v_m))
    elif method == "full":
        gamma_req = full_dissipation_gamma(alpha, f_h, v_m, params.v_floor_m_s)
    elif method == "model_based":
        gamma_req = model_based_gamma(alpha, alpha_dot, params.model_mass_kg, params.model_damping_Ns_m)
    else:
        # eq. 11 with the open debt: dissipate -P_obs dt plus what earlier ticks could not
        need_J = np.maximum(0.0, state.debt_J - p_obs * dt)
        gamma_req = need_J / (np.maximum(v2, params.v_floor_m_s**2) * dt)
    if params.gamma_release_s > 0.0:
        decay = np.exp(-dt / params.gamma_release_s)
        gamma_req = np.maximum(gamma_req, state.gamma * decay)
    gamma = np.minimum(np.maximum(gamma_req, 0.0), params.gamma_max_Ns_m)
    step_J = (p_obs + gamma * v2) * dt
    if method == "tdpa":
        state.debt_J = np.maximum(0.0, state.debt_J - step_J)
    state.e_obs_J = state.e_obs_J + step_J
    state.gamma = gamma
    return GainPortResult(gamma=gamma, p_obs=p_obs, e_obs_J=state.e_obs_J, debt_J=state.debt_J, active=gamma > 0.0)
