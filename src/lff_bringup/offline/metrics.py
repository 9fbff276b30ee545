"""Metrics of a teleoperation run (offline lockstep, live bringup or a recorded bag); pure numpy.

Phases: by default the trajectory's own phases (paper Sec. 5: the two free-motion parts, 0.36 Hz
and 0.72 Hz, are *free*; the slow pushes into the wall are *contact*), passed in as a boolean mask. When
no trajectory phase is known (e.g. a hardware bag without the operator target topic), a sample is
*contact* when the measured environment force |F_e| exceeds ``contact_threshold_N``
(dilated by ``contact_hold_s`` on both sides, so the few ms around touching and leaving count as
contact), else *free*. This works the same on simulated and hardware bags (no trajectory needed).

Errors: RMSE of F_e - F_h per phase [N] (the paper's Fig. 15 metric); nRMSE = RMSE / ``f_ref_N``, one
fixed reference force for all cases (default 20 N, the order of the quasi-static contact force of the
paper trajectory), so bars of different methods compare directly.

Stability (documented criterion): a run is stable when every signal is finite, |x_m|, |x_s| stay below
``x_bound_m``, the coupling force F_c carries no sustained oscillation (RMS of F_c minus its 50 ms moving
average <= ``hf_rms_max_N``), and the slave does not chatter on the wall: the number of contact onsets (|F_e| rising
through the threshold, no dilation) is at most ``max_onsets_per_push`` times the number of contact
episodes of the dilated mask (a stable push touches once; a bouncing contact touches again and again).

Passivity violation of the gain port, as the largest drawdown of its cumulative dissipated energy (the
largest amount by which ``energy in >= energy stored`` fails over any interval):
- ``perceived``: the perceived 2-port of the apparent inertia (eq. 7-8), storage 1/2 M~ V^2,
  dissipation d = (M~/M)(B + gamma) V^2 + (M~/M) F_mu V - 1/2 dM~/dt V^2, dM~/dt = -M alpha_dot/(1+alpha)^2,
  evaluated with the *true* device M, B, F_mu (simulation) or the model's (hardware bags).
- ``power``: the observed power of eq. 10 after the PC, p = (F_h - F~_m) V + gamma V^2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "MetricParams",
    "contact_mask",
    "max_drawdown",
    "perceived_port_dissipation",
    "power_port_dissipation",
    "summarize",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class MetricParams:
    contact_threshold_N: float = 1.0
    contact_hold_s: float = 0.05
    f_ref_N: float = 20.0
    x_bound_m: float = 1.0
    max_onsets_per_push: int = 3
    hf_window_s: float = 0.05
    hf_rms_max_N: float = 2.0


def _dilate(mask: NDArray[np.bool_], n: int) -> NDArray[np.bool_]:
    if n <= 0 or not mask.any():
        return mask.copy()
    c = np.concatenate(([0], np.cumsum(mask.astype(np.int64))))
    idx = np.arange(mask.size)
    lo = np.clip(idx - n, 0, mask.size)
    hi = np.clip(idx + n + 1, 0, mask.size)
    return (c[hi] - c[lo]) > 0


def contact_mask(f_e: FloatArray, dt: float, params: MetricParams) -> NDArray[np.bool_]:
    raw = np.abs(f_e) > params.contact_threshold_N
    return _dilate(raw, int(round(params.contact_hold_s / dt)))


def _rising_edges(mask: NDArray[np.bool_]) -> int:
    m = mask.astype(np.int8)
    return int(np.count_nonzero(np.diff(m) == 1) + (1 if m.size and m[0] else 0))


def max_drawdown(dissipated_J_per_step: FloatArray) -> float:
    """Largest drop of the cumulative sum over any interval (0 when it never decreases) [J]."""
    c = np.concatenate(([0.0], np.cumsum(dissipated_J_per_step)))
    return float(np.max(np.maximum.accumulate(c) - c))


def perceived_port_dissipation(
    v: FloatArray, alpha: FloatArray, alpha_dot: FloatArray, gamma: FloatArray,
    mass_kg: float, damping_Ns_m: float, friction_N: FloatArray, dt: float,
) -> FloatArray:
    """Per-step dissipated energy of the perceived 2-port (eq. 7-8) [J]."""
    ratio = 1.0 / (1.0 + alpha)  # M~ / M
    dm_tilde = -mass_kg * alpha_dot * ratio * ratio
    return (ratio * (damping_Ns_m + gamma) * v * v + ratio * friction_N * v - 0.5 * dm_tilde * v * v) * dt


def power_port_dissipation(f_h: FloatArray, f_m: FloatArray, v: FloatArray, gamma: FloatArray, dt: float) -> FloatArray:
    """Per-step observed energy of eq. 10 after the PC [J]."""
    return ((f_h - f_m) * v + gamma * v * v) * dt


def hf_rms(x: FloatArray, dt: float, window_s: float) -> float:
    """RMS of ``x`` minus its centred moving average over ``window_s``: the oscillation content above
    roughly 1/window_s (20 Hz at 50 ms), far above the operator's trajectory (<= 0.72 Hz)."""
    n = max(1, int(round(window_s / dt)))
    if x.size <= n:
        return 0.0
    c = np.concatenate(([0.0], np.cumsum(x)))
    avg = (c[n:] - c[:-n]) / n
    centred = x[n // 2 : n // 2 + avg.size]
    return float(np.sqrt(np.mean((centred - avg) ** 2)))


def _rmse(err: FloatArray, mask: NDArray[np.bool_]) -> float:
    return float(np.sqrt(np.mean(err[mask] ** 2))) if mask.any() else float("nan")


def summarize(
    *, t: FloatArray, f_h: FloatArray, f_e: FloatArray, x_m: FloatArray, x_s: FloatArray,
    gamma: FloatArray, violation_perceived_J: float, violation_power_J: float, method: str,
    f_c: FloatArray | None = None, params: MetricParams = MetricParams(), phase_contact: NDArray[np.bool_] | None = None,
) -> dict[str, float | bool | int | str]:
    """The per-run metrics written to results.json / metrics.json."""
    dt = float(np.median(np.diff(t))) if t.size > 1 else 1e-3
    force_contact = contact_mask(f_e, dt, params)
    contact = force_contact if phase_contact is None else np.asarray(phase_contact, dtype=bool)
    free = ~contact
    err = f_e - f_h
    finite = bool(np.all(np.isfinite(f_h)) and np.all(np.isfinite(f_e)) and np.all(np.isfinite(x_m)) and np.all(np.isfinite(x_s)))
    bounded = finite and float(np.max(np.abs(x_m), initial=0.0)) < params.x_bound_m and float(np.max(np.abs(x_s), initial=0.0)) < params.x_bound_m
    onsets = _rising_edges(np.abs(f_e) > params.contact_threshold_N)
    episodes = _rising_edges(force_contact)
    osc = hf_rms(f_c, dt, params.hf_window_s) if f_c is not None else 0.0
    stable = bool(bounded and onsets <= params.max_onsets_per_push * max(episodes, 1) and osc <= params.hf_rms_max_N)
    rmse_free, rmse_contact = _rmse(err, free), _rmse(err, contact)
    if method == "model_based":
        violation = violation_perceived_J
    elif method == "tdpa":
        violation = violation_power_J
    else:
        violation = max(violation_perceived_J, violation_power_J)
    return {
        "rmse_free_N": rmse_free,
        "rmse_contact_N": rmse_contact,
        "nrmse_free": rmse_free / params.f_ref_N,
        "nrmse_contact": rmse_contact / params.f_ref_N,
        "peak_fe_N": float(np.max(np.abs(f_e), initial=0.0)),
        "peak_fh_N": float(np.max(np.abs(f_h), initial=0.0)),
        "stable": stable,
        "contact_onsets": onsets,
        "hf_coupling_force_rms_N": osc,
        "contact_episodes": episodes,
        "passivity_violation_J": float(violation),
        "passivity_violation_perceived_J": float(violation_perceived_J),
        "passivity_violation_power_J": float(violation_power_J),
        "pc_active_fraction": float(np.mean(gamma > 0.0)) if gamma.size else 0.0,
        "contact_fraction": float(np.mean(contact)) if contact.size else 0.0,
        "phase_source": "force_threshold" if phase_contact is None else "trajectory",
    }
