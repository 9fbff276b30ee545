"""Time Delay Power Network energy bookkeeping (Artigas et al., IROS 2011) for the channel TDPA.

Each side of the channel splits the power at its port into the energy entering the channel (``e_in``)
and the energy leaving it (``e_out``), both cumulative and non-decreasing. Each side sends its ``e_in``
across; the other side's observer W = E_in(received, delayed) - E_out(local) must stay >= 0, and its
passivity controller dissipates whatever would make it negative. Delayed, lost or reordered energy
samples only make W smaller (E_in is monotone and the receiver keeps the largest value it has seen), so
the bookkeeping stays conservative under any delay, jitter or loss.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .jit import kernel

__all__ = ["PortEnergyCounter", "energy_account", "energy_plausible", "energy_receive"]

FloatArray = NDArray[np.float64]


@kernel
def energy_plausible(e_in_remote: FloatArray, t_accepted_s: float, e: FloatArray, now_s: float,
                     max_power_W: float) -> bool:
    """Whether a received remote E_in ``e`` is plausible: every entry finite and grown no faster than
    ``max_power_W`` since the last accepted sample (at ``t_accepted_s``; at least 1 ms is granted)."""
    budget = max_power_W * max(now_s - t_accepted_s, 1e-3)
    for i in range(e.shape[0]):
        x = e[i]
        if not (math.isfinite(x) and x - e_in_remote[i] <= budget):
            return False
    return True


@kernel
def energy_receive(e_in_remote: FloatArray, t_accepted_s: FloatArray, e: FloatArray, now_s: float,
                   max_power_W: float) -> bool:
    """Take a plausible received E_in (in place: the running maximum, and the acceptance time in
    ``t_accepted_s[0]``); returns whether it was taken."""
    if not energy_plausible(e_in_remote, t_accepted_s[0], e, now_s, max_power_W):
        return False
    for i in range(e.shape[0]):
        if e[i] > e_in_remote[i]:
            e_in_remote[i] = e[i]
    t_accepted_s[0] = now_s
    return True


@kernel
def energy_account(e_in: FloatArray, e_out: FloatArray, power_into_channel: FloatArray, dt: float) -> None:
    """Book one tick of port power (positive: into the channel) into the cumulative energies, in place."""
    for i in range(power_into_channel.shape[0]):
        p = power_into_channel[i]
        e_in[i] += max(p, 0.0) * dt
        e_out[i] += max(-p, 0.0) * dt


@dataclass
class PortEnergyCounter:
    """Cumulative in/out energies at one channel port [J], one entry per DoF.

    The arrays are the live state, updated in place by the kernels (copy one to keep a value)."""

    n_dof: int
    e_in: FloatArray = field(init=False)
    e_out: FloatArray = field(init=False)
    e_in_remote: FloatArray = field(init=False)
    rejected: int = 0
    # receiver time of the last accepted remote sample [s], as a 1-element array the kernels update
    t_accepted_s: FloatArray = field(init=False)

    def __post_init__(self) -> None:
        self.e_in = np.zeros(self.n_dof)
        self.e_out = np.zeros(self.n_dof)
        self.e_in_remote = np.zeros(self.n_dof)
        self.t_accepted_s = np.zeros(1)

    def reset(self) -> None:
        for a in (self.e_in, self.e_out, self.e_in_remote, self.t_accepted_s):
            a[:] = 0.0

    def receive(self, e_in_remote: FloatArray, now_s: float = 0.0, max_power_W: float = np.inf) -> FloatArray:
        """Take a received remote E_in; keeps the maximum (stale or reordered samples are harmless).

        A sample that is not finite, has the wrong shape, or grew faster than ``max_power_W`` since the
        last accepted sample (at ``now_s``, the receiver's clock [s]) is ignored and counted: one bogus
        packet must not switch the passivity controller off for good.
        """
        e = np.asarray(e_in_remote, dtype=np.float64)  # (ascontiguousarray would make a 0-d array 1-d)
        if e.shape != self.e_in_remote.shape or not energy_receive(
            self.e_in_remote, self.t_accepted_s, np.ascontiguousarray(e), float(now_s), float(max_power_W)
        ):
            self.rejected += 1
        return self.e_in_remote

    def plausible(self, e_in_remote: FloatArray, now_s: float = 0.0, max_power_W: float = np.inf) -> bool:
        """Whether :meth:`receive` would take this sample (finite, right shape, grown no faster than
        ``max_power_W`` since the last accepted one): the nodes check on arrival, so the sample is
        rejected and counted like any other malformed input instead of being dropped silently here."""
        e = np.asarray(e_in_remote, dtype=np.float64)
        if e.shape != self.e_in_remote.shape:
            return False
        return bool(energy_plausible(self.e_in_remote, float(self.t_accepted_s[0]), np.ascontiguousarray(e), float(now_s),
                                     float(max_power_W)))

    def observer(self) -> FloatArray:
        """W = E_in(remote, received) - E_out(local) [J] (a new array)."""
        return self.e_in_remote - self.e_out

    def account(self, power_into_channel: FloatArray, dt: float) -> None:
        """Book one tick of port power (positive: into the channel)."""
        energy_account(self.e_in, self.e_out, np.ascontiguousarray(power_into_channel, dtype=np.float64), float(dt))
