"""ROS-free delay line: the communication channel between master and slave.

One :class:`DelayLine` models one direction (T_f master->slave or T_b slave->master). Each packet gets a
delay drawn from a :class:`DelayModel` (constant, jitter with or without reordering, Bernoulli loss,
time-varying profile); :meth:`DelayLine.pop_ready` hands out the packets whose delivery time has come,
in delivery order. The same class backs the offline lockstep simulation and the ``channel`` node (there
the payloads are serialized messages), so both see the same channel.

Without reordering, delivery times are made monotonic (a packet never overtakes an earlier one: it waits
for it, as a FIFO link does); with reordering, each packet keeps its own delay.

The per-packet arithmetic is a set of kernels (:mod:`lff_common.jit`): :func:`delivery_time_kernel`
(loss draw, nominal delay, jitter draw, FIFO clamp) and :func:`nominal_delay_kernel`. The compiled
lockstep, which sends one packet per tick and direction with ``seq`` = tick index, keeps its pending
packets in an array-backed min-heap (:func:`queue_push` / :func:`queue_pop_ready`) that hands them out in
exactly the order of :meth:`DelayLine.pop_ready`.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Generic, TypeVar

import numpy as np
from numpy.typing import NDArray

from lff_common.jit import kernel

__all__ = [
    "ChannelConfigError",
    "DelayModel",
    "DelayLine",
    "Delivered",
    "READY_TOLERANCE_S",
    "delivery_time_kernel",
    "drawn_delivery_time_kernel",
    "nominal_delay_kernel",
    "queue_arrays",
    "queue_pop_ready",
    "queue_push",
    "warm_up",
]

T = TypeVar("T")
FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

MAX_DELAY_S = 2.0
# pop_ready's tolerance: a packet due at t_now (up to float rounding of t_send + delay) is handed out
READY_TOLERANCE_S = 1e-12


class ChannelConfigError(ValueError):
    """A delay model parameter is out of range or inconsistent."""


# ------------------------------------------------------------------------------------------ kernels
@kernel
def _interp_held(x: float, xp: FloatArray, fp: FloatArray) -> float:
    """``np.interp(x, xp, fp)`` for one scalar, bit for bit (numpy's arr_interp: held outside, exact at
    the sample points, the other-side formula when the slope gives NaN); ``xp`` strictly increasing,
    at least one point."""
    n = xp.shape[0]
    if n == 1:
        return fp[0]
    if math.isnan(x):
        return x
    if x > xp[n - 1]:
        return fp[n - 1]
    if x < xp[0]:
        return fp[0]
    # j with xp[j] <= x < xp[j + 1], or n - 1 when x == xp[n - 1]
    lo, hi = 0, n
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        if xp[mid] <= x:
            lo = mid
        else:
            hi = mid
    j = lo
    if j == n - 1 or xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    y = slope * (x - xp[j]) + fp[j]
    if math.isnan(y):
        y = slope * (x - xp[j + 1]) + fp[j + 1]
        if math.isnan(y) and fp[j] == fp[j + 1]:
            y = fp[j]
    return y


@kernel
def nominal_delay_kernel(t_send: float, delay_s: float, profile_t: FloatArray, profile_d: FloatArray,
                         spike_period_s: float, spike_duration_s: float, spike_delay_s: float) -> float:
    """Deterministic part of the delay [s] of a packet sent at ``t_send`` [s]: ``delay_s``, plus the
    profile's extra delay (``profile_d`` over ``profile_t``, linear, held outside; no profile when the
    arrays are empty), plus ``spike_delay_s`` while ``fmod(t_send, spike_period_s) < spike_duration_s``
    (spikes off when the period or the spike delay is 0)."""
    delay = delay_s
    if profile_t.shape[0] > 0:
        delay += _interp_held(t_send, profile_t, profile_d)
    if spike_period_s > 0.0 and spike_delay_s > 0.0:
        if np.fmod(t_send, spike_period_s) < spike_duration_s:  # C fmod (exact), as math.fmod
            delay += spike_delay_s
    return delay


@kernel
def _fifo_clamp(t_deliver: float, reorder: bool, last_deliver: FloatArray) -> float:
    """Without reordering a packet waits for the previous one (``last_deliver[0]``, updated in place)."""
    if not reorder:
        if last_deliver[0] > t_deliver:
            t_deliver = last_deliver[0]
        last_deliver[0] = t_deliver
    return t_deliver


@kernel
def delivery_time_kernel(rng: np.random.Generator, t_send: float, delay_s: float, jitter_s: float,
                         reorder: bool, loss: float, profile_t: FloatArray, profile_d: FloatArray,
                         spike_period_s: float, spike_duration_s: float, spike_delay_s: float,
                         last_deliver: FloatArray) -> float:
    """Delivery time [s] of a packet sent at ``t_send`` [s], or NaN when the loss model drops it.

    Draws from ``rng``, in this order: ``rng.random() < loss`` (only when ``loss > 0``; a dropped packet
    draws nothing else and leaves ``last_deliver`` alone), then the jitter ``rng.normal(0, jitter_s)``
    (only when ``jitter_s > 0``), clipped to +-3 sigma, the delay kept >= 0. The delay is the
    :func:`nominal_delay_kernel` of the send time plus the jitter. Without ``reorder`` the delivery
    time is held >= ``last_deliver[0]`` (the previous packet's, -inf at first), which is updated in
    place; with ``reorder`` it is neither read nor written."""
    if loss > 0.0 and rng.random() < loss:
        return math.nan
    jitter = rng.normal(0.0, jitter_s) if jitter_s > 0.0 else 0.0
    return drawn_delivery_time_kernel(t_send, jitter, delay_s, jitter_s, reorder, profile_t, profile_d,
                                      spike_period_s, spike_duration_s, spike_delay_s, last_deliver)


@kernel
def drawn_delivery_time_kernel(t_send: float, jitter: float, delay_s: float, jitter_s: float, reorder: bool,
                               profile_t: FloatArray, profile_d: FloatArray, spike_period_s: float,
                               spike_duration_s: float, spike_delay_s: float, last_deliver: FloatArray) -> float:
    """:func:`delivery_time_kernel` after its draws, for a packet that was not dropped: ``jitter`` is the
    packet's N(0, jitter_s) draw [s] (ignored when ``jitter_s`` is 0), clipped to +-3 sigma, the delay kept
    >= 0. :class:`DelayLine` draws in Python and calls this: passing the generator into a kernel from
    Python costs ~7 us per call (numba unboxes it), ten times the rest of the push."""
    delay = nominal_delay_kernel(t_send, delay_s, profile_t, profile_d, spike_period_s, spike_duration_s,
                                 spike_delay_s)
    if jitter_s > 0.0:
        bound = 3.0 * jitter_s
        if jitter < -bound:
            jitter = -bound
        elif jitter > bound:
            jitter = bound
        delay += jitter
        if not delay > 0.0:
            delay = 0.0
    return _fifo_clamp(t_send + delay, reorder, last_deliver)


@kernel
def _before(t_a: float, seq_a: int, t_b: float, seq_b: int) -> bool:
    """(t_a, seq_a) < (t_b, seq_b), the order of DelayLine's heap tuples."""
    return t_a < t_b or (t_a == t_b and seq_a < seq_b)


@kernel
def queue_push(heap_t: FloatArray, heap_seq: IntArray, size: IntArray, t_deliver: float, seq: int) -> bool:
    """Queue packet ``seq`` due at ``t_deliver`` [s] in the min-heap (``heap_t``, ``heap_seq``) of
    ``size[0]`` entries ordered by (delivery time, seq); all three updated in place. Returns False, and
    queues nothing, when the heap is full (``size[0]`` = capacity, the arrays' length) or ``t_deliver``
    is NaN (a dropped packet is not queued)."""
    n = size[0]
    if n >= heap_t.shape[0] or n >= heap_seq.shape[0] or math.isnan(t_deliver):
        return False
    i = n
    while i > 0:
        parent = (i - 1) >> 1
        if _before(t_deliver, seq, heap_t[parent], heap_seq[parent]):
            heap_t[i] = heap_t[parent]
            heap_seq[i] = heap_seq[parent]
            i = parent
        else:
            break
    heap_t[i] = t_deliver
    heap_seq[i] = seq
    size[0] = n + 1
    return True


@kernel
def queue_pop_ready(heap_t: FloatArray, heap_seq: IntArray, size: IntArray, limit: float) -> int:
    """Pop the next packet due by ``limit`` [s] (delivery time <= limit; DelayLine.pop_ready(t_now) uses
    ``t_now + READY_TOLERANCE_S``): returns its seq, or -1 when none is due. Packets come out by
    delivery time, then seq. The popped packet is left in the freed slot: its delivery time is
    ``heap_t[size[0]]`` right after the call."""
    n = size[0]
    if n == 0 or not heap_t[0] <= limit:
        return -1
    top_t = heap_t[0]
    top_seq = heap_seq[0]
    n -= 1
    last_t = heap_t[n]
    last_seq = heap_seq[n]
    i = 0
    while True:
        child = 2 * i + 1
        if child >= n:
            break
        right = child + 1
        if right < n and _before(heap_t[right], heap_seq[right], heap_t[child], heap_seq[child]):
            child = right
        if _before(heap_t[child], heap_seq[child], last_t, last_seq):
            heap_t[i] = heap_t[child]
            heap_seq[i] = heap_seq[child]
            i = child
        else:
            break
    heap_t[i] = last_t
    heap_seq[i] = last_seq
    heap_t[n] = top_t
    heap_seq[n] = top_seq
    size[0] = n
    return top_seq


def queue_arrays(capacity: int) -> tuple[FloatArray, IntArray, IntArray]:
    """Empty packet queue for :func:`queue_push` / :func:`queue_pop_ready`: (heap_t, heap_seq, size)."""
    return np.zeros(int(capacity)), np.zeros(int(capacity), dtype=np.int64), np.zeros(1, dtype=np.int64)


_warmed = False


def warm_up() -> None:
    """Compile (or load from the disk cache) the kernels :class:`DelayLine` calls, with the argument types
    it passes, so that no first packet compiles inside a 1 kHz callback: ~1.3 s cold, ~0.2 s from the cache, which
    at 1 kHz was ~80 messages lost from the channel node's subscription queue on its first packet.
    :class:`DelayLine` calls it once per process, on construction."""
    global _warmed
    _warmed = True
    last = np.full(1, -math.inf)
    model = DelayModel(delay_s=0.01, jitter_s=0.001, loss=0.5, profile=((0.0, 0.0), (1.0, 0.01)),
                       spike_period_s=1.0, spike_duration_s=0.1, spike_delay_s=0.01)
    a = model.kernel_args
    # only what DelayLine calls from Python (the compiled lockstep compiles its own calls of the rest)
    drawn_delivery_time_kernel(0.0, 0.0, a[0], a[1], a[2], a[4], a[5], a[6], a[7], a[8], last)
    nominal_delay_kernel(0.0, a[0], a[4], a[5], a[6], a[7], a[8])


# ------------------------------------------------------------------------------------------ objects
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

    # Packed for the kernels (cached on the instance: the dataclass is frozen, the fields never change).
    # The arrays are shared by every user of the model: read them, never write them.
    @cached_property
    def profile_times(self) -> FloatArray:
        """The profile's send times [s] (empty without a profile), C-contiguous float64."""
        return np.ascontiguousarray([float(p[0]) for p in self.profile], dtype=np.float64).reshape(-1)

    @cached_property
    def profile_extras(self) -> FloatArray:
        """The profile's extra delays [s] at :attr:`profile_times`, C-contiguous float64."""
        return np.ascontiguousarray([float(p[1]) for p in self.profile], dtype=np.float64).reshape(-1)

    @cached_property
    def kernel_args(self) -> tuple[float, float, bool, float, FloatArray, FloatArray, float, float, float]:
        """The model as :func:`delivery_time_kernel` takes it, after ``rng, t_send`` and before
        ``last_deliver``: (delay_s, jitter_s, reorder, loss, profile_t, profile_d, spike_period_s,
        spike_duration_s, spike_delay_s), Python floats/bool (one compiled specialization)."""
        return (float(self.delay_s), float(self.jitter_s), bool(self.reorder), float(self.loss),
                self.profile_times, self.profile_extras, float(self.spike_period_s),
                float(self.spike_duration_s), float(self.spike_delay_s))

    def nominal_delay(self, t_send: float) -> float:
        """Deterministic part of the delay for a packet sent at ``t_send`` [s]."""
        a = self.kernel_args
        return float(nominal_delay_kernel(float(t_send), a[0], a[4], a[5], a[6], a[7], a[8]))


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
        if not _warmed:
            warm_up()
        self._model = model or DelayModel()
        self._rng = np.random.default_rng(seed)
        # (t_deliver, seq, packet): the heap orders by the tuple's first two items, compared in C (a
        # dataclass's generated __lt__ is a Python call per comparison, ~6 per push/pop at 1 kHz x 7 topics)
        self._heap: list[tuple[float, int, Delivered[T]]] = []
        self._seq = 0
        # delivery time of the last FIFO packet [s], the kernels' state (written in place, never rebound)
        self._last_deliver = np.full(1, -math.inf)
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
        t_send = float(t_send)
        # the draws of delivery_time_kernel, in its order, made here (the same numpy stream): a generator
        # passed into a kernel from Python costs ~7 us per call
        if model.loss > 0.0 and self._rng.random() < model.loss:
            self.dropped += 1
            return False
        jitter = self._rng.normal(0.0, model.jitter_s) if model.jitter_s > 0.0 else 0.0
        a = model.kernel_args
        t_deliver = drawn_delivery_time_kernel(t_send, float(jitter), a[0], a[1], a[2], a[4], a[5], a[6], a[7], a[8],
                                               self._last_deliver)
        seq = self._seq
        heapq.heappush(self._heap, (t_deliver, seq, Delivered(t_deliver, seq, t_send, payload)))
        self._seq = seq + 1
        return True

    def next_delivery_time(self) -> float | None:
        return self._heap[0][0] if self._heap else None

    def pop_ready(self, t_now: float) -> list[Delivered[T]]:
        """All packets with delivery time <= ``t_now``, in delivery order."""
        heap = self._heap
        limit = t_now + READY_TOLERANCE_S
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
        self._last_deliver[0] = -math.inf
