"""Conditioning of the handle force/torque sensor signal F_h.

Order per sample: reject non-finite samples (hold the last good value, count the rejection), remove
the bias (tare), first-order low-pass, soft deadband (continuous: shrinks toward zero by the deadband
width), saturation. A rejected sample is never propagated: the output stays the last good value.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

__all__ = ["FTConditioningError", "FTConditioningParams", "FTConditioner"]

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


@dataclass
class FTConditioner:
    """Stateful conditioner for one sensor with ``n_dof`` axes."""

    n_dof: int
    bias: FloatArray = field(init=False)
    output: FloatArray = field(init=False)
    rejected: int = 0
    _filtered: FloatArray = field(init=False)
    _primed: bool = False

    def __post_init__(self) -> None:
        self.bias = np.zeros(self.n_dof)
        self.output = np.zeros(self.n_dof)
        self._filtered = np.zeros(self.n_dof)

    def tare(self, samples: FloatArray) -> FloatArray:
        """Set the bias to the mean of ``samples`` (shape (k, n_dof)), ignoring non-finite rows."""
        samples = np.atleast_2d(np.asarray(samples, dtype=np.float64))
        good = samples[np.all(np.isfinite(samples), axis=1)]
        if good.shape[0] == 0:
            raise FTConditioningError("tare needs at least one finite sample")
        self.bias = good.mean(axis=0)
        self._primed = False
        return self.bias

    @staticmethod
    def is_valid(raw: FloatArray, params: FTConditioningParams) -> bool:
        """Every entry finite and within +-max_abs_N (itself finite, > 0): NaN and Inf fail the one
        comparison. On Python floats: for 1..6 entries cheaper than numpy reductions."""
        limit = params.max_abs_N
        return all(abs(x) <= limit for x in np.asarray(raw, dtype=np.float64).ravel().tolist())

    def update(self, raw: FloatArray, params: FTConditioningParams, dt: float) -> tuple[FloatArray, bool]:
        """Condition one sample; returns (F_h, accepted). Rejected samples leave the state unchanged."""
        raw = np.asarray(raw, dtype=np.float64)
        if raw.shape != (self.n_dof,) or not self.is_valid(raw, params):
            self.rejected += 1
            return self.output, False
        x = raw - self.bias
        if params.lowpass_hz > 0.0 and self._primed:
            a = 1.0 - np.exp(-2.0 * np.pi * params.lowpass_hz * dt)
            self._filtered = self._filtered + a * (x - self._filtered)
        else:
            self._filtered = x
        self._primed = True
        y = self._filtered
        if params.deadband_N > 0.0:
            y = np.sign(y) * np.maximum(np.abs(y) - params.deadband_N, 0.0)
        self.output = np.minimum(np.maximum(y, -params.saturation_N), params.saturation_N)
        return self.output, True
