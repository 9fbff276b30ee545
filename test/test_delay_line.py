"""DelayLine / DelayModel (no ROS): delays, ordering, loss, profile, spikes, validation, live changes; the
kernels (same random stream and delivery times as the pure-Python implementation they replaced) and the
array packet queue of the compiled lockstep (same delivery order as DelayLine)."""

from __future__ import annotations

import heapq
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lff_channel.delay_line import (
    MAX_DELAY_S,
    READY_TOLERANCE_S,
    ChannelConfigError,
    DelayLine,
    DelayModel,
    delivery_time_kernel,
    drawn_delivery_time_kernel,
    nominal_delay_kernel,
    queue_arrays,
    queue_pop_ready,
    queue_push,
    warm_up,
)


@pytest.fixture(autouse=True, scope="module")
def _compiled() -> None:
    """Compile the kernels before the first test (a cold compile would blow hypothesis's deadline)."""
    warm_up()

# Send instants: sorted, 0..10 s, as a 1 kHz sender with irregular gaps would produce.
send_times = st.lists(st.floats(0.0, 10.0, allow_nan=False), min_size=1, max_size=200).map(sorted)
delays = st.floats(0.0, MAX_DELAY_S, allow_nan=False)


def _drain(line: DelayLine, t_end: float = 1e9) -> list:
    return line.pop_ready(t_end)


@given(times=send_times, delay=delays)
def test_constant_delay_is_exact(times: list[float], delay: float) -> None:
    line: DelayLine[int] = DelayLine(DelayModel(delay_s=delay))
    for k, t in enumerate(times):
        assert line.push(t, k)
    out = _drain(line)
    assert [p.payload for p in out] == list(range(len(times)))
    for p in out:
        assert p.t_deliver == p.t_send + delay  # no jitter: bit-exact, not approximately


@given(times=send_times, delay=delays, jitter=st.floats(0.0, 0.5), seed=st.integers(0, 2**32 - 1))
def test_fifo_without_reordering(times: list[float], delay: float, jitter: float, seed: int) -> None:
    line: DelayLine[int] = DelayLine(DelayModel(delay_s=delay, jitter_s=jitter, reorder=False), seed=seed)
    for k, t in enumerate(times):
        line.push(t, k)
    out = _drain(line)
    assert [p.payload for p in out] == list(range(len(times)))  # nothing overtakes
    deliver = [p.t_deliver for p in out]
    assert all(b >= a for a, b in zip(deliver, deliver[1:]))  # delivery times monotone
    # A packet is held back by its predecessor, never delivered before its own (clipped) delay.
    for p in out:
        assert p.delay >= max(0.0, delay - 3 * jitter) - 1e-12


def test_reordering_allowed_with_jitter() -> None:
    # 1 kHz sender, 5 ms jitter: neighbours' delays differ by ~7 ms, far more than the 1 ms spacing.
    model = DelayModel(delay_s=0.02, jitter_s=0.005, reorder=True)
    line: DelayLine[int] = DelayLine(model, seed=3)
    for k in range(2000):
        line.push(k * 1e-3, k)
    out = _drain(line)
    order = [p.payload for p in out]
    assert sorted(order) == list(range(2000))
    inversions = sum(1 for a, b in zip(order, order[1:]) if b < a)
    assert inversions > 100
    for p in out:  # each packet keeps its own delay, clipped to +-3 sigma
        assert 0.02 - 0.015 - 1e-12 <= p.delay <= 0.02 + 0.015 + 1e-12
    assert [p.t_deliver for p in out] == sorted(p.t_deliver for p in out)  # handed out in delivery order


@settings(max_examples=50, deadline=None)
@given(loss=st.floats(0.0, 1.0), seed=st.integers(0, 2**32 - 1))
def test_loss_rate_within_binomial_tolerance(loss: float, seed: int) -> None:
    n = 5000
    line: DelayLine[int] = DelayLine(DelayModel(delay_s=0.01, loss=loss), seed=seed)
    kept = sum(line.push(k * 1e-3, k) for k in range(n))
    dropped = n - kept
    assert line.dropped == dropped and line.sent == n
    # 5 sigma of the binomial (+1 for the discreteness at p ~ 0 or 1): a false alarm is ~1e-6 per example.
    sigma = math.sqrt(n * loss * (1.0 - loss))
    assert abs(dropped - n * loss) <= 5.0 * sigma + 1.0
    assert len(_drain(line)) == kept


def test_loss_extremes() -> None:
    line: DelayLine[int] = DelayLine(DelayModel(loss=0.0))
    assert all(line.push(k * 1e-3, k) for k in range(1000))
    line = DelayLine(DelayModel(loss=1.0))
    assert not any(line.push(k * 1e-3, k) for k in range(1000))
    assert len(line) == 0


def test_loss_is_reproducible_for_a_seed() -> None:
    def pattern(seed: int) -> list[bool]:
        line: DelayLine[int] = DelayLine(DelayModel(loss=0.3, jitter_s=0.001), seed=seed)
        return [line.push(k * 1e-3, k) for k in range(500)]

    assert pattern(7) == pattern(7)
    assert pattern(7) != pattern(8)


def test_profile_interpolation() -> None:
    model = DelayModel(delay_s=0.01, profile=((0.0, 0.0), (1.0, 0.1), (2.0, 0.1), (3.0, 0.0)))
    assert model.nominal_delay(-1.0) == pytest.approx(0.01)  # held before the first point
    assert model.nominal_delay(0.5) == pytest.approx(0.06)  # linear between points
    assert model.nominal_delay(1.5) == pytest.approx(0.11)
    assert model.nominal_delay(2.25) == pytest.approx(0.085)
    assert model.nominal_delay(10.0) == pytest.approx(0.01)  # held after the last point
    line: DelayLine[int] = DelayLine(model)
    line.push(0.5, 0)
    assert _drain(line)[0].delay == pytest.approx(0.06)


def test_spikes() -> None:
    model = DelayModel(delay_s=0.01, spike_period_s=1.0, spike_duration_s=0.2, spike_delay_s=0.05)
    assert model.nominal_delay(0.1) == pytest.approx(0.06)
    assert model.nominal_delay(0.5) == pytest.approx(0.01)
    assert model.nominal_delay(1.1) == pytest.approx(0.06)
    assert model.nominal_delay(1.25) == pytest.approx(0.01)
    # Spike period 0 disables spikes whatever the other two say.
    assert DelayModel(delay_s=0.01, spike_duration_s=0.2, spike_delay_s=0.05).nominal_delay(0.1) == 0.01
    # FIFO across the end of a spike: packets after the spike wait for those sent during it.
    line: DelayLine[int] = DelayLine(model)
    for k in range(400):
        line.push(k * 1e-3, k)
    out = _drain(line)
    assert [p.payload for p in out] == list(range(400))
    assert out[199].t_deliver == pytest.approx(0.199 + 0.06)
    assert out[200].t_deliver == pytest.approx(0.199 + 0.06)  # held back by the last spiked packet
    assert out[399].delay == pytest.approx(0.01)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"delay_s": -0.001},
        {"delay_s": MAX_DELAY_S + 0.001},
        {"delay_s": math.nan},
        {"delay_s": math.inf},
        {"jitter_s": -1.0},
        {"loss": -0.1},
        {"loss": 1.5},
        {"loss": math.nan},
        {"spike_period_s": 1.0, "spike_duration_s": 2.0},
        {"spike_delay_s": -0.01},
        {"profile": ((1.0, 0.0), (1.0, 0.1))},
        {"profile": ((0.0, 0.0), (1.0, -0.5)), "delay_s": 0.01},
        {"profile": ((0.0, math.nan),)},
    ],
)
def test_invalid_configs_raise(kwargs: dict) -> None:
    with pytest.raises(ChannelConfigError):
        DelayModel(**kwargs)


def test_config_error_is_a_value_error() -> None:
    assert issubclass(ChannelConfigError, ValueError)


def test_set_model_keeps_in_flight_packets_fifo() -> None:
    line: DelayLine[str] = DelayLine(DelayModel(delay_s=0.1))
    line.push(0.0, "slow")
    line.set_model(DelayModel(delay_s=0.01))
    line.push(0.01, "fast")
    assert line.pop_ready(0.05) == []  # FIFO: the new packet waits for the in-flight one
    out = line.pop_ready(0.1)
    assert [p.payload for p in out] == ["slow", "fast"]
    assert out[0].t_deliver == pytest.approx(0.1)  # in-flight packet kept its delivery time
    assert out[1].t_deliver == pytest.approx(0.1)
    line.push(0.2, "later")
    assert line.pop_ready(0.21)[0].delay == pytest.approx(0.01)  # new delay once the old ones are out


def test_set_model_with_reordering_lets_new_packets_overtake() -> None:
    line: DelayLine[str] = DelayLine(DelayModel(delay_s=0.1, reorder=True))
    line.push(0.0, "slow")
    line.set_model(DelayModel(delay_s=0.01, reorder=True))
    line.push(0.01, "fast")
    assert [p.payload for p in line.pop_ready(0.05)] == ["fast"]
    assert [p.payload for p in line.pop_ready(0.1)] == ["slow"]
    assert line.delivered == 2


def test_pop_ready_only_hands_out_due_packets() -> None:
    line: DelayLine[int] = DelayLine(DelayModel(delay_s=0.015))
    for k in range(10):
        line.push(k * 1e-3, k)
    assert line.next_delivery_time() == pytest.approx(0.015)
    assert line.pop_ready(0.0149) == []
    assert [p.payload for p in line.pop_ready(0.0175)] == [0, 1, 2]
    assert len(line) == 7
    line.clear()
    assert len(line) == 0 and line.next_delivery_time() is None


# ---------------------------------------------------------------------------------------------------------
# Kernels against the pure-Python implementation they replaced (kept here, verbatim, as the reference).


def _reference_nominal_delay(model: DelayModel, t_send: float) -> float:
    delay = model.delay_s
    if model.profile:
        times = [p[0] for p in model.profile]
        extras = [p[1] for p in model.profile]
        delay += float(np.interp(t_send, times, extras))
    if model.spike_period_s > 0.0 and model.spike_delay_s > 0.0:
        if math.fmod(t_send, model.spike_period_s) < model.spike_duration_s:
            delay += model.spike_delay_s
    return delay


class _ReferenceLine:
    """DelayLine.push before the kernels: packets as (t_deliver, seq, t_send, payload)."""

    def __init__(self, model: DelayModel, seed: int) -> None:
        self.model = model
        self.rng = np.random.default_rng(seed)
        self.heap: list[tuple[float, int, float, object]] = []
        self.seq = 0
        self.last_deliver = -math.inf

    def push(self, t_send: float, payload: object) -> bool:
        model = self.model
        if model.loss > 0.0 and self.rng.random() < model.loss:
            return False
        delay = _reference_nominal_delay(model, t_send)
        if model.jitter_s > 0.0:
            jitter = float(np.clip(self.rng.normal(0.0, model.jitter_s), -3 * model.jitter_s, 3 * model.jitter_s))
            delay = max(0.0, delay + jitter)
        t_deliver = t_send + delay
        if not model.reorder:
            t_deliver = max(t_deliver, self.last_deliver)
            self.last_deliver = t_deliver
        heapq.heappush(self.heap, (t_deliver, self.seq, t_send, payload))
        self.seq += 1
        return True


_PROFILE = ((0.5, 0.0), (1.5, 0.05), (2.0, 0.02), (3.0, 0.0))
STREAM_MODELS = [
    DelayModel(delay_s=0.015),
    DelayModel(delay_s=0.015, jitter_s=0.004, reorder=True, loss=0.1),
    DelayModel(delay_s=0.02, jitter_s=0.01, loss=0.3, profile=_PROFILE, spike_period_s=0.7, spike_duration_s=0.1,
               spike_delay_s=0.03),
    DelayModel(delay_s=0.0, jitter_s=0.02, reorder=True, loss=0.05, profile=((1.0, 0.1),), spike_period_s=0.25,
               spike_duration_s=0.25, spike_delay_s=0.01),
    DelayModel(delay_s=0.001, jitter_s=0.003, profile=((0.0, 0.0), (1.0, 0.01)), spike_period_s=0.3,
               spike_duration_s=0.05, spike_delay_s=0.2),
    DelayModel(delay_s=0, jitter_s=0, loss=0, spike_period_s=1, spike_duration_s=1, spike_delay_s=1),  # ints
]


@pytest.mark.parametrize("model", STREAM_MODELS)
@pytest.mark.parametrize("seed", [0, 1, 2**32 - 1])
def test_kernel_and_line_follow_the_reference_stream(model: DelayModel, seed: int) -> None:
    """Same drops, bit-identical delivery times and the same generator state after 4000 packets."""
    ref = _ReferenceLine(model, seed)
    line: DelayLine[int] = DelayLine(model, seed=seed)
    rng, last = np.random.default_rng(seed), np.full(1, -math.inf)
    kernel_t: list[float] = []
    for k in range(4000):
        t = k * 1e-3 + (3e-4 if k % 7 == 0 else 0.0)  # irregular sender
        kept = ref.push(t, k)
        assert line.push(t, k) == kept
        kernel_t.append(delivery_time_kernel(rng, t, *model.kernel_args, last))
        assert math.isnan(kernel_t[-1]) == (not kept)
    expected = [(p[3], p[0], p[1]) for p in sorted(ref.heap)]
    got = [(p.payload, p.t_deliver, p.seq) for p in line.pop_ready(1e9)]
    assert got == expected
    assert [(k, kernel_t[k]) for k, _, _ in expected] == [(k, t) for k, t, _ in expected]
    assert line.dropped == 4000 - len(expected)
    state = ref.rng.bit_generator.state
    assert line._rng.bit_generator.state == state and rng.bit_generator.state == state
    if not model.reorder and expected:
        assert last[0] == ref.last_deliver


profiles = st.lists(
    st.tuples(st.floats(-5.0, 15.0, allow_nan=False), st.floats(0.0, 1.0, allow_nan=False)), min_size=1, max_size=6
).map(lambda pts: tuple(sorted(dict(pts).items())))


@settings(deadline=None)
@given(profile=profiles, delay=st.floats(0.0, MAX_DELAY_S), period=st.sampled_from([0.0, 0.3, 1.0, 2.5]),
       duty=st.floats(0.0, 1.0), spike=st.sampled_from([0.0, 0.05]), t=st.lists(st.floats(-20.0, 30.0), max_size=20))
def test_nominal_delay_matches_numpy_interp(profile: tuple, delay: float, period: float, duty: float, spike: float,
                                            t: list[float]) -> None:
    model = DelayModel(delay_s=delay, profile=profile, spike_period_s=period, spike_duration_s=duty * period,
                       spike_delay_s=spike)
    # on, just off and between the sample points, and outside them
    times = t + [p[0] for p in profile] + [math.nextafter(p[0], math.inf) for p in profile] + [-1e9, 1e9]
    for x in times:
        assert model.nominal_delay(x) == _reference_nominal_delay(model, x)  # bit-exact
        assert nominal_delay_kernel(x, *model.kernel_args[:1], *model.kernel_args[4:]) == model.nominal_delay(x)


def test_nominal_delay_bit_exact_between_sample_points() -> None:
    """Random profiles and send times inside them (where the interpolation rounds): np.interp's bits."""
    gen = np.random.default_rng(11)
    for _ in range(200):
        n = int(gen.integers(2, 9))
        times = np.sort(gen.uniform(-2.0, 12.0, n))
        extras = gen.uniform(0.0, 0.5, n)
        model = DelayModel(delay_s=float(gen.uniform(0.0, 0.1)), profile=tuple(zip(times.tolist(), extras.tolist())))
        for x in gen.uniform(times[0], times[-1], 50):
            assert model.nominal_delay(x) == _reference_nominal_delay(model, x)


def test_model_packs_kernel_arguments_once() -> None:
    model = DelayModel(delay_s=0, jitter_s=0, reorder=0, profile=((0, 1), (2, 3)))  # type: ignore[arg-type]
    args = model.kernel_args
    assert model.kernel_args is args  # cached on the frozen instance
    assert [type(a) for a in args] == [float, float, bool, float, np.ndarray, np.ndarray, float, float, float]
    for a in (model.profile_times, model.profile_extras):
        assert a.dtype == np.float64 and a.flags.c_contiguous
    assert model.profile_times.tolist() == [0.0, 2.0] and model.profile_extras.tolist() == [1.0, 3.0]
    assert DelayModel().profile_times.shape == (0,)
    assert model == DelayModel(delay_s=0, profile=((0, 1), (2, 3)))  # the cache is not part of equality


def test_drawn_kernel_is_the_kernel_after_its_draws() -> None:
    # draw-free models: nothing drawn, the same times
    model = STREAM_MODELS[4]
    rng, last_a, last_b = np.random.default_rng(0), np.full(1, -math.inf), np.full(1, -math.inf)
    free = DelayModel(delay_s=model.delay_s, profile=model.profile, spike_period_s=model.spike_period_s,
                      spike_duration_s=model.spike_duration_s, spike_delay_s=model.spike_delay_s)
    a = free.kernel_args
    for k in range(1000):
        t = k * 1e-3
        assert drawn_delivery_time_kernel(t, 0.0, a[0], a[1], a[2], a[4], a[5], a[6], a[7], a[8], last_a) == \
            delivery_time_kernel(rng, t, *free.kernel_args, last_b)
    assert rng.bit_generator.state == np.random.default_rng(0).bit_generator.state  # nothing drawn
    # with jitter (and reordering): numpy's draw in Python, then the drawn kernel, is the kernel's own draw
    noisy = DelayModel(delay_s=0.01, jitter_s=0.004, reorder=True)
    a = noisy.kernel_args
    r_py, r_nb = np.random.default_rng(5), np.random.default_rng(5)
    for k in range(1000):
        t = k * 1e-3
        z = r_py.normal(0.0, noisy.jitter_s)
        assert drawn_delivery_time_kernel(t, z, a[0], a[1], a[2], a[4], a[5], a[6], a[7], a[8], last_a) == \
            delivery_time_kernel(r_nb, t, *a, last_b)
    assert r_py.bit_generator.state == r_nb.bit_generator.state


# ---------------------------------------------------------------------------------------------------------
# The array packet queue of the compiled lockstep (one packet per tick, seq = tick index).


def test_queue_orders_by_time_then_seq() -> None:
    heap_t, heap_seq, size = queue_arrays(8)
    assert heap_t.dtype == np.float64 and heap_seq.dtype == np.int64 and size.dtype == np.int64
    for seq, t in [(0, 0.3), (1, 0.1), (2, 0.3), (3, 0.1), (4, 0.2)]:
        assert queue_push(heap_t, heap_seq, size, t, seq)
    assert size[0] == 5
    assert queue_pop_ready(heap_t, heap_seq, size, 0.05) == -1  # nothing due yet
    out = []
    while (seq := queue_pop_ready(heap_t, heap_seq, size, 1.0)) != -1:
        out.append((seq, heap_t[size[0]]))  # the popped packet's delivery time is left in the freed slot
    assert out == [(1, 0.1), (3, 0.1), (4, 0.2), (0, 0.3), (2, 0.3)]
    assert size[0] == 0 and queue_pop_ready(heap_t, heap_seq, size, math.inf) == -1


def test_queue_refuses_when_full_or_dropped() -> None:
    heap_t, heap_seq, size = queue_arrays(2)
    assert queue_push(heap_t, heap_seq, size, 0.2, 0)
    assert not queue_push(heap_t, heap_seq, size, math.nan, 1)  # a dropped packet is not queued
    assert queue_push(heap_t, heap_seq, size, 0.1, 2)
    assert not queue_push(heap_t, heap_seq, size, 0.0, 3)  # full
    assert size[0] == 2
    assert queue_pop_ready(heap_t, heap_seq, size, math.nan) == -1  # like DelayLine: NaN limit, nothing due
    assert [queue_pop_ready(heap_t, heap_seq, size, 1.0) for _ in range(3)] == [2, 0, -1]


models = st.builds(
    DelayModel,
    delay_s=st.floats(0.0, 0.05),
    jitter_s=st.sampled_from([0.0, 1e-4, 1e-3, 5e-3, 0.02]),
    reorder=st.booleans(),
    loss=st.sampled_from([0.0, 0.0, 0.05, 0.5, 1.0]),
    profile=st.sampled_from([(), ((0.05, 0.0), (0.15, 0.03)), ((0.1, 0.01),)]),
    spike_period_s=st.sampled_from([0.0, 0.02, 0.1]),
    spike_duration_s=st.sampled_from([0.0, 0.005, 0.02]),
    spike_delay_s=st.sampled_from([0.0, 0.001, 0.03]),
)


@settings(max_examples=150, deadline=None)
@given(first=models, second=models, switch=st.integers(0, 300), seed=st.integers(0, 2**32 - 1),
       pop_first=st.booleans(), dt=st.sampled_from([1e-3, 5e-4, 2e-3]))
def test_queue_delivers_like_the_delay_line(first: DelayModel, second: DelayModel, switch: int, seed: int,
                                            pop_first: bool, dt: float) -> None:
    """Tick by tick the same delivered (seq, t_deliver), also across a live model change."""
    steps = 300
    line: DelayLine[int] = DelayLine(first, seed=seed)
    rng, last = np.random.default_rng(seed), np.full(1, -math.inf)
    heap_t, heap_seq, size = queue_arrays(steps)
    model = first

    def pop(t: float) -> tuple[list[tuple[int, float]], list[tuple[int, float]]]:
        expected = [(p.payload, p.t_deliver) for p in line.pop_ready(t)]
        got = []
        while (seq := queue_pop_ready(heap_t, heap_seq, size, t + READY_TOLERANCE_S)) != -1:
            got.append((seq, float(heap_t[size[0]])))
        return expected, got

    for k in range(steps + 100):  # 100 ticks after the last send drain what is in flight
        t = k * dt
        if k == switch:
            line.set_model(second)
            model = second
        if pop_first:
            expected, got = pop(t)
            assert got == expected, k
        if k < steps:
            kept = line.push(t, k)
            t_deliver = delivery_time_kernel(rng, t, *model.kernel_args, last)
            assert queue_push(heap_t, heap_seq, size, t_deliver, k) == kept
        if not pop_first:
            expected, got = pop(t)
            assert got == expected, k
        assert size[0] == len(line)
    rest = [(p.payload, p.t_deliver) for p in line.pop_ready(math.inf)]
    got = []
    while (seq := queue_pop_ready(heap_t, heap_seq, size, math.inf)) != -1:
        got.append((seq, float(heap_t[size[0]])))
    assert got == rest
