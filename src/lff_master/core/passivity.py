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

import math

import numpy as np
from numpy.typing import NDArray

from lff_common.jit import kernel

__all__ = [
    "PassivityError",
    "PassivityParams",
    "PASSIVITY_METHODS",
    "GainPortState",
    "GainPortResult",
    "gain_port_step",
    "model_based_gamma",
    "full_dissipation_gamma",
    "METHOD_CODES",
    "gain_port_kernel",
]

FloatArray = NDArray[np.float64]
Method = Literal["none", "full", "model_based", "tdpa"]
PASSIVITY_METHODS: tuple[str, ...] = ("none", "full", "model_based", "tdpa")
# the method as the kernels see it (an int)
METHOD_CODES: dict[str, int] = {name: code for code, name in enumerate(PASSIVITY_METHODS)}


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

    @property
    def code(self) -> int:
        """The method as :func:`gain_port_kernel` takes it."""
        return METHOD_CODES[self.method]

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
    """Memory of the gain-port controller (one entry per DoF; the live state, updated in place)."""

    n_dof: int
    gamma: FloatArray = field(init=False)
    debt_J: FloatArray = field(init=False)
    e_obs_J: FloatArray = field(init=False)

    def __post_init__(self) -> None:
        self.gamma = np.zeros(self.n_dof)
        self.debt_J = np.zeros(self.n_dof)
        self.e_obs_J = np.zeros(self.n_dof)

    def reset(self) -> None:
        """Observer reset (on a method switch): debt and observed energy start from zero."""
        for a in (self.gamma, self.debt_J, self.e_obs_J):
            a[:] = 0.0


@dataclass(frozen=True)
class GainPortResult:
    gamma: FloatArray  # injected damping [N s/m]
    p_obs: FloatArray  # eq. 10 observed power before the PC [W]
    e_obs_J: FloatArray  # cumulative observed energy after the PC, sum of (P_obs + gamma V^2) dt [J]
    debt_J: FloatArray  # tdpa: created energy not yet dissipated (cap/floor bound) [J]
    active: NDArray[np.bool_]


@kernel
def _full_gamma(alpha: float, f_h: float, v: float, v_floor: float) -> float:
    p_active = alpha * f_h * v  # eq. 4
    return p_active / max(v * v, v_floor * v_floor) if p_active > 0.0 else 0.0


@kernel
def _model_based_gamma(alpha: float, alpha_dot: float, mass_kg: float, damping_Ns_m: float) -> float:
    return max(0.0, -mass_kg * alpha_dot / (2.0 * (1.0 + alpha)) - damping_Ns_m)


@kernel
def _full_gamma_rows(alpha: FloatArray, f_h: FloatArray, v: FloatArray, v_floor: float, out: FloatArray) -> None:
    for i in range(out.shape[0]):
        out[i] = _full_gamma(alpha[i], f_h[i], v[i], v_floor)


@kernel
def _model_based_rows(alpha: FloatArray, alpha_dot: FloatArray, mass_kg: float, damping_Ns_m: float,
                      out: FloatArray) -> None:
    for i in range(out.shape[0]):
        out[i] = _model_based_gamma(alpha[i], alpha_dot[i], mass_kg, damping_Ns_m)


def _flat(*arrays: object) -> tuple[tuple[int, ...], list[FloatArray]]:
    b = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in arrays))
    return b[0].shape, [np.ascontiguousarray(a).reshape(-1) for a in b]


def full_dissipation_gamma(alpha: FloatArray, f_h: FloatArray, v_m: FloatArray, v_floor: float) -> FloatArray:
    """Eq. 5: gamma = alpha F_h V_m / V_m^2 when the active power alpha F_h V_m (eq. 4) is positive."""
    shape, (a, f, v) = _flat(alpha, f_h, v_m)
    out = np.empty(a.shape)
    _full_gamma_rows(a, f, v, float(v_floor), out)
    return out.reshape(shape)


def model_based_gamma(alpha: FloatArray, alpha_dot: FloatArray, mass_kg: float, damping_Ns_m: float) -> FloatArray:
    """Eq. 9: gamma >= -M alpha_dot / (2 (1 + alpha)) - B, taken with equality and clipped at 0."""
    shape, (a, ad) = _flat(alpha, alpha_dot)
    out = np.empty(a.shape)
    _model_based_rows(a, ad, float(mass_kg), float(damping_Ns_m), out)
    return out.reshape(shape)


@kernel
def gain_port_kernel(
    method: int, model_mass_kg: float, model_damping_Ns_m: float, v_floor_m_s: float, gamma_max_Ns_m: float,
    gamma_release_s: float, gamma: FloatArray, debt_J: FloatArray, e_obs_J: FloatArray,
    f_h: FloatArray, v_m: FloatArray, f_m: FloatArray, alpha: FloatArray, alpha_dot: FloatArray, dt: float,
    p_obs: FloatArray,
) -> None:
    """One tick of the gain-port passivity controller (``method``: ``METHOD_CODES``).

    State, in place: ``gamma`` (the injected damping of this tick [N s/m]), ``debt_J`` (tdpa: created
    energy not yet dissipated), ``e_obs_J`` (cumulative observed energy after the PC). Writes the eq. 10
    observed power before the PC into ``p_obs`` [W]. Inputs: F_h [N], V_m [m/s], F~_m [N], alpha,
    alpha_dot [1/s].
    """
    decay = math.exp(-dt / gamma_release_s) if gamma_release_s > 0.0 else 0.0
    v_floor2 = v_floor_m_s * v_floor_m_s
    for i in range(v_m.shape[0]):
        v = v_m[i]
        v2 = v * v
        p = (f_h[i] - f_m[i]) * v  # eq. 10
        if method == 0:
            g = 0.0
        elif method == 1:
            g = _full_gamma(alpha[i], f_h[i], v, v_floor_m_s)  # eq. 5
        elif method == 2:
            g = _model_based_gamma(alpha[i], alpha_dot[i], model_mass_kg, model_damping_Ns_m)  # eq. 9
        else:
            # eq. 11 with the open debt: dissipate -P_obs dt plus what earlier ticks could not
            need_J = max(0.0, debt_J[i] - p * dt)
            g = need_J / (max(v2, v_floor2) * dt)
        if gamma_release_s > 0.0:
            g = max(g, gamma[i] * decay)  # passive force filter: damping decays, never drops at once
        g = min(max(g, 0.0), gamma_max_Ns_m)
        step_J = (p + g * v2) * dt
        if method == 3:
            debt_J[i] = max(0.0, debt_J[i] - step_J)
        e_obs_J[i] += step_J
        gamma[i] = g
        p_obs[i] = p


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
    """One control tick of the gain-port passivity controller (:func:`gain_port_kernel`); updates
    ``state`` in place and returns copies.

    f_h: conditioned handle force F_h [N]; v_m: device velocity V_m [m/s]; f_m: the bilateral
    controller's force on the device F~_m [N]; alpha, alpha_dot: current gain and its rate.
    """
    c = [np.ascontiguousarray(np.broadcast_to(np.asarray(a, dtype=np.float64), state.gamma.shape))
         for a in (f_h, v_m, f_m, alpha, alpha_dot)]
    p_obs = np.empty(state.gamma.shape)
    gain_port_kernel(params.code, float(params.model_mass_kg), float(params.model_damping_Ns_m),
                     float(params.v_floor_m_s), float(params.gamma_max_Ns_m), float(params.gamma_release_s),
                     state.gamma, state.debt_J, state.e_obs_J, *c, float(dt), p_obs)
    gamma = state.gamma.copy()
    return GainPortResult(gamma=gamma, p_obs=p_obs, e_obs_J=state.e_obs_J.copy(), debt_J=state.debt_J.copy(),
                          active=gamma > 0.0)
