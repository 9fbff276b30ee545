"""DelayLine / DelayModel (no ROS): delays, ordering, loss, profile, spikes, validation, live changes."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lff_channel.delay_line import MAX_DELAY_S, ChannelConfigError, DelayLine, DelayModel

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
