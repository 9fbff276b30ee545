"""ROS-free delay line: the communication channel between master and slave.

One :class:`DelayLine` models one direction (T_f master->slave or T_b slave->master). Each packet gets a
delay drawn from a :class:`DelayModel` (constant, jitter with or without reordering, Bernoulli loss,
time-varying profile); :meth:`DelayLine.pop_ready` hands out the packets whose delivery time has come,
in delivery order. The same class backs the offline lockstep simulation and the ``channel`` node (there
the payloads are serialized messages), so both see the same channel.

Without reordering, delivery times are made monotonic (a packet never overtakes an earlier one: it waits
for it, as a FIFO link does); with reordering, each packet keeps its own delay.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field
from typing import Generic, TypeVar

import numpy as np

__all__ = ["ChannelConfigError", "DelayModel", "DelayLine", "Delivered"]

T = TypeVar("T")

MAX_DELAY_S = 2.0


class ChannelConfigError(ValueError):
    """A delay model parameter is out of range or inconsistent."""


@dataclass(frozen=True)
class DelayModel:
    """Delay of one direction.

    delay_s: constant (mean) one-way delay [s], 0..2.
    jitter_s: standard deviation of a Gaussian jitter added per packet [s] (clipped to +-3 sigma and >= 0).
    reorder: if False, delivery is FIFO (a late packet holds back the following ones).
    loss: probability that a packet is dropped, 0..1.
    profile: optional time-varying extra delay, a sequence of (t_s, extra_delay_s) points, linearly
        interpolated over the send time and held constant outside; added to ``delay_s``.
    spike_period_s / spike_duration_s / spike_delay_s: optional periodic delay spikes (fault injection):
        during ``spike_duration_s`` of every ``spike_period_s`` the delay grows by ``spike_delay_s``.
    """

    delay_s: float = 0.0
    jitter_s: float = 0.0
    reorder: bool = False
    loss: float = 0.0
    profile: tuple[tuple[float, float], ...] = ()
    spike_period_s: float = 0.0
    spike_duration_s: float = 0.0
    spike_delay_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("delay_s", "jitter_s", "spike_period_s", "spike_duration_s", "spike_delay_s"):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0.0:
                raise ChannelConfigError(f"{name} must be finite and >= 0, got {value!r}")
        if self.delay_s > MAX_DELAY_S:
            raise ChannelConfigError(f"delay_s must be <= {MAX_DELAY_S} s, got {self.delay_s}")
        if not 0.0 <= self.loss <= 1.0:
            raise ChannelConfigError(f"loss must be in [0, 1], got {self.loss!r}")
        if self.spike_duration_s > self.spike_period_s > 0.0:
            raise ChannelConfigError("spike_duration_s must not exceed spike_period_s")
        times = [p[0] for p in self.profile]
        if any(b <= a for a, b in zip(times, times[1:])):
            raise ChannelConfigError("profile times must be strictly increasing")
        if any(not math.isfinite(d) or self.delay_s + d < 0.0 for _, d in self.profile):
            raise ChannelConfigError("profile extra delays must be finite and keep the delay >= 0")

    def nominal_delay(self, t_send: float) -> float:
        """Deterministic part of the delay for a packet sent at ``t_send`` [s]."""
        delay = self.delay_s
        if self.profile:
            times = [p[0] for p in self.profile]
            extras = [p[1] for p in self.profile]
            delay += float(np.interp(t_send, times, extras))
        if self.spike_period_s > 0.0 and self.spike_delay_s > 0.0:
            if math.fmod(t_send, self.spike_period_s) < self.spike_duration_s:
                delay += self.spike_delay_s
        return delay


@dataclass(order=True)
class Delivered(Generic[T]):
    """A packet handed out by the line: when it was sent and delivered, and its sequence number."""

    t_deliver: float
    seq: int
    t_send: float = field(compare=False)
    payload: T = field(compare=False)

    @property
    def delay(self) -> float:
        return self.t_deliver - self.t_send


class DelayLine(Generic[T]):
    """One direction of the channel; not thread-safe (the node guards it with its own lock)."""

    def __init__(self, model: DelayModel | None = None, seed: int = 0) -> None:
        self._model = model or DelayModel()
        self._rng = np.random.default_rng(seed)
        # (t_deliver, seq, packet): the heap orders by the tuple's first two items, compared in C (a
        # dataclass's generated __lt__ is a Python call per comparison, ~6 per push/pop at 1 kHz x 7 topics)
        self._heap: list[tuple[float, int, Delivered[T]]] = []
        self._seq = 0
        self._last_deliver = -math.inf
        self.sent = 0
        self.dropped = 0
        self.delivered = 0

    @property
    def model(self) -> DelayModel:
        return self._model

    def set_model(self, model: DelayModel) -> None:
        """Change the delay live; packets already in flight keep their delivery times."""
        self._model = model

    def __len__(self) -> int:
        return len(self._heap)

    def push(self, t_send: float, payload: T) -> bool:
        """Send a packet at ``t_send`` [s]; returns False when the loss model dropped it."""
        model = self._model
        self.sent += 1
        if model.loss > 0.0 and self._rng.random() < model.loss:
            self.dropped += 1
            return False
        delay = model.nominal_delay(t_send)
        if model.jitter_s > 0.0:
            jitter = float(np.clip(self._rng.normal(0.0, model.jitter_s), -3 * model.jitter_s, 3 * model.jitter_s))
            delay = max(0.0, delay + jitter)
        t_deliver = t_send + delay
        if not model.reorder:
            t_deliver = max(t_deliver, self._last_deliver)
            self._last_deliver = t_deliver
        seq = self._seq
        heapq.heappush(self._heap, (t_deliver, seq, Delivered(t_deliver, seq, t_send, payload)))
        self._seq = seq + 1
        return True

    def next_delivery_time(self) -> float | None:
        return self._heap[0][0] if self._heap else None

    def pop_ready(self, t_now: float) -> list[Delivered[T]]:
        """All packets with delivery time <= ``t_now``, in delivery order."""
        heap = self._heap
        limit = t_now + 1e-12
        if not heap or heap[0][0] > limit:
            return []
        out: list[Delivered[T]] = []
        pop = heapq.heappop
        while heap and heap[0][0] <= limit:
            out.append(pop(heap)[2])
        self.delivered += len(out)
        return out

    def clear(self) -> None:
        self._heap.clear()
        self._last_deliver = -math.inf
