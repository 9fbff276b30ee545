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

import math

import numpy as np
from numpy.typing import NDArray

from lff_common.jit import kernel

__all__ = ["ScheduleError", "GainScheduleParams", "SCHEDULES", "SCHEDULE_CODES", "evaluate_alpha", "alpha_kernel"]

FloatArray = NDArray[np.float64]
Schedule = Literal["none", "constant", "linear", "logistic"]
SCHEDULES: tuple[str, ...] = ("none", "constant", "linear", "logistic")
# the schedule as the kernels see it (an int)
SCHEDULE_CODES: dict[str, int] = {name: code for code, name in enumerate(SCHEDULES)}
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

    @property
    def code(self) -> int:
        """The schedule kind as :func:`alpha_kernel` takes it."""
        return SCHEDULE_CODES[self.kind]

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


@kernel
def alpha_kernel(
    kind: int, alpha_max: float, k_per_N: float, f_e0_N: float, f_e_max_N: float, on_norm: bool,
    f_e: FloatArray, alpha: FloatArray, dalpha: FloatArray,
) -> None:
    """alpha(F~_e) and d alpha / d F~_e of one force vector ``f_e`` (n,), written into ``alpha`` and
    ``dalpha``. ``kind``: ``SCHEDULE_CODES`` (0 none, 1 constant, 2 linear, 3 logistic).

    logistic (eq. 3): alpha = alpha_max / (1 + exp(k (|F_e| - F_e0))),
        d alpha / d|F_e| = -k alpha (1 - alpha / alpha_max).
    linear (Fig. 8 left): alpha = alpha_max * clip(1 - |F_e| / F_e_max, 0, 1).
    |F_e| is per axis, or with ``on_norm`` the norm of the translational force (first three axes) for
    every axis, with d|F_e|/dF_i = F_i / |F_e| on the translational axes (0 at |F_e| = 0) and 0 on torques.
    """
    n = f_e.shape[0]
    if kind == 0 or alpha_max == 0.0 or kind == 1:
        value = alpha_max if kind == 1 else 0.0
        for i in range(n):
            alpha[i] = value
            dalpha[i] = 0.0
        return
    norm = 0.0
    if on_norm:
        for i in range(min(3, n)):
            norm += f_e[i] * f_e[i]
        norm = math.sqrt(norm)
    for i in range(n):
        if on_norm:
            mag = norm
            dmag = f_e[i] / norm if norm > 0.0 and i < 3 else 0.0
        else:
            mag = abs(f_e[i])
            dmag = 1.0 if f_e[i] > 0.0 else (-1.0 if f_e[i] < 0.0 else 0.0)
        if kind == 2:
            ratio = mag / f_e_max_N
            alpha[i] = alpha_max * min(max(1.0 - ratio, 0.0), 1.0)
            dalpha[i] = (-alpha_max / f_e_max_N if ratio < 1.0 else 0.0) * dmag
        else:
            u = min(max(k_per_N * (mag - f_e0_N), -_EXP_LIMIT), _EXP_LIMIT)
            s = 1.0 / (1.0 + math.exp(u))
            alpha[i] = alpha_max * s
            dalpha[i] = -alpha_max * k_per_N * s * (1.0 - s) * dmag


@kernel
def _alpha_rows(kind: int, alpha_max: float, k_per_N: float, f_e0_N: float, f_e_max_N: float, on_norm: bool,
                f_e: FloatArray, alpha: FloatArray, dalpha: FloatArray) -> None:
    for r in range(f_e.shape[0]):
        alpha_kernel(kind, alpha_max, k_per_N, f_e0_N, f_e_max_N, on_norm, f_e[r], alpha[r], dalpha[r])


def evaluate_alpha(params: GainScheduleParams, f_e: FloatArray) -> tuple[FloatArray, FloatArray]:
    """alpha(F~_e) and d alpha / d F~_e per axis (:func:`alpha_kernel`); the last axis of ``f_e`` is the
    DoF axis, leading axes (a batch) are evaluated row by row."""
    f_e = np.asarray(f_e, dtype=np.float64)
    shape = f_e.shape
    rows = np.ascontiguousarray(f_e.reshape(-1, shape[-1] if f_e.ndim else 1))
    alpha, dalpha = np.empty(rows.shape), np.empty(rows.shape)
    _alpha_rows(params.code, float(params.alpha_max), float(params.k_per_N), float(params.f_e0_N),
                float(params.f_e_max_N), bool(params.on_norm), rows, alpha, dalpha)
    return alpha.reshape(shape), dalpha.reshape(shape)
