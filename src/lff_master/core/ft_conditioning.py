"""Conditioning of the handle force/torque sensor signal F_h.

Order per sample: reject non-finite samples (hold the last good value, count the rejection), remove
the bias (tare), first-order low-pass, soft deadband (continuous: shrinks toward zero by the deadband
width), saturation. A rejected sample is never propagated: the output stays the last good value.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import math

import numpy as np
from numpy.typing import NDArray

from lff_common.jit import kernel

__all__ = ["FTConditioningError", "FTConditioningParams", "FTConditioner", "ft_condition_kernel", "within_bound"]

FloatArray = NDArray[np.float64]


class FTConditioningError(ValueError):
    """F/T conditioning parameters are out of range."""


@dataclass(frozen=True)
class FTConditioningParams:
    """lowpass_hz: cutoff of the first-order low-pass [Hz], 0 = off. deadband_N: soft deadband [N or
    N m], >= 0. saturation_N: output bound per axis [N or N m], > 0. max_abs_N: samples with any axis
    beyond this magnitude are rejected as absurd [N or N m]."""

    lowpass_hz: float = 0.0
    deadband_N: float = 0.0
    saturation_N: float = 100.0
    max_abs_N: float = 1000.0

    def __post_init__(self) -> None:
        for name in ("lowpass_hz", "deadband_N"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0.0:
                raise FTConditioningError(f"{name} must be finite and >= 0, got {value}")
        for name in ("saturation_N", "max_abs_N"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0.0:
                raise FTConditioningError(f"{name} must be finite and > 0, got {value}")


@kernel
def within_bound(x: FloatArray, bound: float) -> bool:
    """Every entry of ``x`` finite and within +-``bound``: NaN and Inf fail the one comparison."""
    for i in range(x.shape[0]):
        if not abs(x[i]) <= bound:
            return False
    return True


@kernel
def ft_condition_kernel(
    raw: FloatArray, bias: FloatArray, filtered: FloatArray, output: FloatArray, primed: FloatArray,
    lowpass_hz: float, deadband_N: float, saturation_N: float, max_abs_N: float, dt: float,
) -> bool:
    """Condition one sample ``raw`` (shape (n,)); returns whether it was accepted.

    State, updated in place only for an accepted sample: ``bias`` (read), ``filtered`` (low-pass state),
    ``output`` (F_h), ``primed[0]`` (1.0 once the filter holds a sample). A sample with any entry
    non-finite or beyond +-max_abs_N is rejected (NaN fails the one comparison) and changes nothing.
    """
    if not within_bound(raw, max_abs_N):
        return False
    n = raw.shape[0]
    a = 1.0 - math.exp(-2.0 * math.pi * lowpass_hz * dt) if lowpass_hz > 0.0 and primed[0] != 0.0 else 1.0
    for i in range(n):
        x = raw[i] - bias[i]
        # first-order low-pass (a = 1: the filter takes the sample as it is, e.g. the first one)
        y = filtered[i] + a * (x - filtered[i]) if a != 1.0 else x
        filtered[i] = y
        if deadband_N > 0.0:
            # soft deadband: continuous, shrinks toward zero by the deadband width
            shrunk = max(abs(y) - deadband_N, 0.0)
            y = shrunk if y > 0.0 else (-shrunk if y < 0.0 else 0.0)
        output[i] = min(max(y, -saturation_N), saturation_N)
    primed[0] = 1.0
    return True


@dataclass
class FTConditioner:
    """Stateful conditioner for one sensor with ``n_dof`` axes (arrays: the live state, updated in place)."""

    n_dof: int
    bias: FloatArray = field(init=False)
    output: FloatArray = field(init=False)
    rejected: int = 0
    _filtered: FloatArray = field(init=False)
    _primed: FloatArray = field(init=False)  # [1.0] once the low-pass holds a sample

    def __post_init__(self) -> None:
        self.bias = np.zeros(self.n_dof)
        self.output = np.zeros(self.n_dof)
        self._filtered = np.zeros(self.n_dof)
        self._primed = np.zeros(1)

    def tare(self, samples: FloatArray) -> FloatArray:
        """Set the bias to the mean of ``samples`` (shape (k, n_dof)), ignoring non-finite rows."""
        samples = np.atleast_2d(np.asarray(samples, dtype=np.float64))
        good = samples[np.all(np.isfinite(samples), axis=1)]
        if good.shape[0] == 0:
            raise FTConditioningError("tare needs at least one finite sample")
        self.bias[:] = good.mean(axis=0)
        self._primed[0] = 0.0
        return self.bias

    def update(self, raw: FloatArray, params: FTConditioningParams, dt: float) -> tuple[FloatArray, bool]:
        """Condition one sample; returns (F_h, accepted). Rejected samples leave the state unchanged.
        F_h is the live output array (copy it to keep it across updates)."""
        raw = np.asarray(raw, dtype=np.float64)  # (ascontiguousarray would make a 0-d array 1-d)
        if raw.shape != (self.n_dof,) or not ft_condition_kernel(
            np.ascontiguousarray(raw), self.bias, self._filtered, self.output, self._primed, float(params.lowpass_hz),
            float(params.deadband_N), float(params.saturation_N), float(params.max_abs_N), float(dt),
        ):
            self.rejected += 1
            return self.output, False
        return self.output, True
