"""Gain schedules alpha(F_e) of the local force feedback (paper Sec. 3.1, Fig. 8, eq. 3).

The gain is scheduled on the *received* (delayed) environment force F~_e: high in free motion, low in
contact. Every schedule returns alpha and d alpha / d F_e (per axis), so the caller can form alpha_dot
for the model-based passivity controller (eq. 9).

Arrays: the last axis is the DoF axis (1 for the paper's 1-DoF case, 6 for force+torque); leading axes
(a batch of runs) broadcast.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

__all__ = ["ScheduleError", "GainScheduleParams", "SCHEDULES", "evaluate_alpha"]

FloatArray = NDArray[np.float64]
Schedule = Literal["none", "constant", "linear", "logistic"]
SCHEDULES: tuple[str, ...] = ("none", "constant", "linear", "logistic")
# exp() argument bound: beyond +-700 the logistic is 0 or alpha_max to double precision anyway
_EXP_LIMIT = 700.0


class ScheduleError(ValueError):
    """Gain schedule parameters are out of range or inconsistent."""


@dataclass(frozen=True)
class GainScheduleParams:
    """Parameters of alpha(F_e).

    kind: ``none`` (alpha = 0), ``constant`` (alpha = alpha_max), ``linear`` (Fig. 8 left: alpha_max at
        F_e = 0 down to 0 at |F_e| = f_e_max_N, clipped), ``logistic`` (eq. 3, Fig. 8 right).
    alpha_max: maximum gain [1], >= 0.
    k_per_N: logistic steepness k [1/N], > 0.
    f_e0_N: logistic midpoint F_e0 [N], >= 0 (alpha(F_e0) = alpha_max / 2).
    f_e_max_N: linear schedule's zero crossing F_e^max [N], > 0.
    on_norm: schedule every axis on the norm of the translational force (first three axes) instead of
        per axis. For 1-DoF both are the same.
    """

    kind: Schedule = "logistic"
    alpha_max: float = 1.4
    k_per_N: float = 1.0
    f_e0_N: float = 10.0
    f_e_max_N: float = 30.0
    on_norm: bool = False

    def __post_init__(self) -> None:
        if self.kind not in SCHEDULES:
            raise ScheduleError(f"unknown gain schedule {self.kind!r}; expected one of {SCHEDULES}")
        _check(self.alpha_max >= 0.0, f"alpha_max must be finite and >= 0, got {self.alpha_max}")
        _check(np.isfinite(self.alpha_max), "alpha_max must be finite")
        _check(self.k_per_N > 0.0 and np.isfinite(self.k_per_N), f"k must be finite and > 0, got {self.k_per_N}")
        _check(self.f_e0_N >= 0.0 and np.isfinite(self.f_e0_N), f"F_e0 must be finite and >= 0, got {self.f_e0_N}")
        _check(
            self.f_e_max_N > 0.0 and np.isfinite(self.f_e_max_N),
            f"F_e_max must be finite and > 0 for the linear schedule, got {self.f_e_max_N}",
        )


def _check(ok: bool, message: str) -> None:
    if not ok:
        raise ScheduleError(message)


def _magnitude(f_e: FloatArray, on_norm: bool) -> tuple[FloatArray, FloatArray]:
    """|F_e| to schedule on (broadcast to f_e's shape) and d|F_e|/dF_e per axis."""
    if on_norm:
        trans = f_e[..., : min(3, f_e.shape[-1])]
        norm = np.sqrt(np.sum(trans * trans, axis=-1, keepdims=True))
        mag = np.broadcast_to(norm, f_e.shape)
        # derivative of the norm w.r.t. the own axis (0 for rotational axes, guarded at 0)
        dmag = np.where(mag > 0.0, f_e / np.where(mag > 0.0, mag, 1.0), 0.0)
        if f_e.shape[-1] > 3:
            dmag = dmag.copy()
            dmag[..., 3:] = 0.0
        return mag, dmag
    return np.abs(f_e), np.sign(f_e)


def evaluate_alpha(params: GainScheduleParams, f_e: FloatArray) -> tuple[FloatArray, FloatArray]:
    """alpha(F~_e) and d alpha / d F~_e per axis.

    logistic (eq. 3): alpha = alpha_max / (1 + exp(k (|F_e| - F_e0))),
        d alpha / d|F_e| = -k alpha (1 - alpha / alpha_max).
    linear (Fig. 8 left): alpha = alpha_max * clip(1 - |F_e| / F_e_max, 0, 1).
    """
    f_e = np.asarray(f_e, dtype=np.float64)
    kind = params.kind
    if kind == "none" or params.alpha_max == 0.0:
        return np.zeros(f_e.shape), np.zeros(f_e.shape)
    if kind == "constant":
        return np.full(f_e.shape, params.alpha_max), np.zeros(f_e.shape)
    mag, dmag = _magnitude(f_e, params.on_norm)
    if kind == "linear":
        ratio = mag / params.f_e_max_N
        alpha = params.alpha_max * np.minimum(np.maximum(1.0 - ratio, 0.0), 1.0)
        dalpha = np.where(ratio < 1.0, -params.alpha_max / params.f_e_max_N, 0.0) * dmag
        return alpha, dalpha
    u = np.minimum(np.maximum(params.k_per_N * (mag - params.f_e0_N), -_EXP_LIMIT), _EXP_LIMIT)
    s = 1.0 / (1.0 + np.exp(u))
    alpha = params.alpha_max * s
    dalpha = -params.alpha_max * params.k_per_N * s * (1.0 - s) * dmag
    return alpha, dalpha
