"""TickClock (elapsed nominal periods per timer call) and the master core integrating over them."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lff_common.tick_clock import TickClock, TickClockError
from lff_master.core.controller import MasterController, MasterInputs, MasterParamError, MasterParams

P = 0.001


def _grants(times_ms: list[float], **kw: object) -> list[int]:
    clock = TickClock(P, **kw)  # type: ignore[arg-type]
    return [clock.elapsed(t * 1e-3) for t in times_ms]


@pytest.mark.parametrize(
    "times_ms, expected",
    [
        ([0, 1, 2, 3], [1, 1, 1, 1]),                 # on time
        ([0, 1, 3, 4], [1, 1, 2, 1]),                 # slot 2 skipped by the timer
        ([0, 1, 5, 6], [1, 1, 4, 1]),                 # three skipped
        ([0, 1.7, 2.0, 3.0], [1, 1, 1, 1]),           # late within its slot, then on the grid again
        ([0, 1.05, 1.98, 3.02], [1, 1, 1, 1]),        # jitter both ways
        ([5, 6, 8, 9], [1, 1, 2, 1]),                 # the origin is the first call, not 0
    ],
)
def test_elapsed_counts_skipped_periods(times_ms, expected) -> None:
    assert _grants(times_ms) == expected


def test_a_very_late_call_overcounts_by_at_most_one_and_the_next_skip_absorbs_it() -> None:
    # slot 1 comes 0.8 periods late (beyond the 0.25 lead): counted as slot 2; the on-time call at 2.0
    # still gets 1 (one ahead); the skip of slot 4 then grants 1 instead of 2: in step with the wall clock
    clock = TickClock(P)
    got = [clock.elapsed(t * 1e-3) for t in (0, 1.8, 2.0, 3.0, 5.0, 6.0)]
    assert got == [1, 2, 1, 1, 1, 1]
    assert clock.granted == 7  # wall clock: slots 0..6 = 7 periods


def test_a_stall_is_capped_and_not_integrated_later() -> None:
    clock = TickClock(P, max_elapsed=20)
    got = [clock.elapsed(t * 1e-3) for t in (0, 1, 101, 102, 103)]
    assert got == [1, 1, 20, 1, 1]
    assert clock.stalls == 1 and clock.dropped == 80 and clock.missed == 19


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 5), st.floats(0.0, 0.7)), min_size=1, max_size=200))
def test_granted_periods_track_the_wall_clock(steps) -> None:
    """Any sequence of on-time, late (< 0.75 period) and skipped calls: the periods granted equal the
    wall-clock slots, within one period, at every call; every grant >= 1."""
    clock = TickClock(P, max_elapsed=100)
    slot = 0
    clock.elapsed(0.0)
    for skip, late in steps:
        slot += 1 + skip
        k = clock.elapsed((slot + late) * P)
        assert k >= 1
        assert slot + 1 <= clock.granted <= slot + 2


@pytest.mark.parametrize("kw", [{"period_s": 0.0}, {"period_s": float("nan")}, {"period_s": P, "max_elapsed": 0},
                                {"period_s": P, "lead": 1.0}])
def test_invalid_settings_raise(kw) -> None:
    with pytest.raises(TickClockError):
        TickClock(**kw)  # type: ignore[arg-type]


def test_non_finite_reading_raises() -> None:
    with pytest.raises(TickClockError):
        TickClock(P).elapsed(float("inf"))


# ------------------------------------------------------------------ the master core over elapsed periods
def _inputs(f_h: float, v: float, f_c: float) -> MasterInputs:
    return MasterInputs(np.array([f_h]), np.array([v]), np.array([f_c]), np.array([0.0]), np.array([0.0]))


def test_one_step_over_two_periods_integrates_like_two_steps() -> None:
    """x_m (sent to the slave as x_cmd) and the channel energies integrate over the time that passed:
    a step with elapsed_ticks=2 equals two held steps; with nominal dt the skipped period would be lost."""
    params = MasterParams()
    a, b, lost = MasterController(1, P), MasterController(1, P), MasterController(1, P)
    inp = _inputs(4.0, 0.2, -3.0)
    for c in (a, b, lost):
        c.step(params, inp)
    a.step(params, inp)
    a.step(params, inp)
    b.step(params, inp, elapsed_ticks=2)
    lost.step(params, inp)
    assert b.x_m[0] == pytest.approx(a.x_m[0], rel=1e-12)
    assert b.x_m[0] == pytest.approx(0.2 * 3 * P, rel=1e-12)
    assert lost.x_m[0] == pytest.approx(0.2 * 2 * P, rel=1e-12)
    assert b.channel.e_in[0] + b.channel.e_out[0] == pytest.approx(a.channel.e_in[0] + a.channel.e_out[0], rel=1e-12)
    assert b.elapsed == 3 and b.ticks == 2


def test_elapsed_ticks_one_is_the_nominal_step_bit_for_bit() -> None:
    params = MasterParams()
    a, b = MasterController(1, P), MasterController(1, P)
    rng = np.random.default_rng(3)
    for _ in range(300):
        inp = _inputs(*rng.normal(0.0, [5.0, 0.2, 5.0]))
        sa, sb = a.step(params, inp), b.step(params, inp, elapsed_ticks=1)
        assert sa.force_command.tobytes() == sb.force_command.tobytes()
        assert sa.x_m.tobytes() == sb.x_m.tobytes()


@pytest.mark.parametrize("bad", [0, -1, 1.5, "2"])
def test_elapsed_ticks_must_be_a_positive_int(bad) -> None:
    with pytest.raises(MasterParamError):
        MasterController(1, P).step(MasterParams(), _inputs(0.0, 0.0, 0.0), elapsed_ticks=bad)


def test_x_m_follows_the_device_when_the_timer_skips_calls() -> None:
    """A device moving at V_m(t) = 0.3 sin(2 pi 0.5 t) m/s for 10 s, a 1 kHz timer that skips 3 % of its
    calls and fires the others up to 0.6 periods late: with TickClock the master's x_m (x_cmd) stays
    within two periods' motion (0.6 mm) of the device's true position; integrating each call over the
    nominal period would lose the skipped periods (the drift this guards against, >> 1 mm here)."""
    rng = np.random.default_rng(11)
    params = MasterParams()
    with_clock, nominal = MasterController(1, P), MasterController(1, P)
    clock = TickClock(P)
    w = 2.0 * np.pi * 0.5

    def v_at(slot: int) -> float:
        return 0.3 * float(np.sin(w * slot * P))

    worst, worst_nominal, slot = 0.0, 0.0, 0
    # device truth: x(t_slot) = integral of V over the periods up to this slot (sampled like the controller)
    x_true, last = 0.0, 0
    while slot < 10_000:
        slot += 2 if rng.random() < 0.03 else 1
        late = float(rng.uniform(0.0, 0.6))
        # the device moved over the slots since the last call with the velocity sampled at that call
        v = v_at(last)
        x_true += v * (slot - last) * P
        inp = _inputs(0.0, v, 0.0)
        with_clock.step(params, inp, elapsed_ticks=clock.elapsed((slot + late) * P))
        nominal.step(params, inp)
        last = slot
        worst = max(worst, abs(with_clock.x_m[0] - x_true))
        worst_nominal = max(worst_nominal, abs(nominal.x_m[0] - x_true))
    assert worst <= 2 * 0.3 * P  # +-1 period of counting (the first call's phase) + the held velocity
    assert worst_nominal > 1e-3


def test_measured_device_position_leaves_no_x_cmd_drift_when_ticks_are_skipped() -> None:
    """The same device and timer (3 % of the calls skipped, the others up to 0.6 periods late), each call
    integrating over the nominal period (no TickClock: the worst case of the test above), but with the
    device's measured position (issue 14): x_m, sent as x_cmd, is the device's position at every call
    (exactly, up to rounding), where integration drifted > 1 mm. With the position missing on 20 % of the
    calls (a slower or lossy driver), the calls without a sample integrate V_m from the last measured
    value: the error stays within those calls' motion and never accumulates."""
    rng = np.random.default_rng(11)
    params = MasterParams()
    measured, sparse, integrated = MasterController(1, P), MasterController(1, P), MasterController(1, P)
    w = 2.0 * np.pi * 0.5
    worst, worst_sparse, worst_integrated = 0.0, 0.0, 0.0
    x_true, last, slot, gap = 0.0, 0, 0, 0
    while slot < 10_000:
        slot += 2 if rng.random() < 0.03 else 1
        v = 0.3 * float(np.sin(w * last * P))
        x_true += v * (slot - last) * P
        last = slot
        step = measured.step(params, MasterInputs(None, np.array([v]), np.zeros(1), np.zeros(1), np.zeros(1),
                                                  x_m_measured=np.array([x_true])))
        assert step.x_measured
        has_sample = rng.random() >= 0.2
        gap = 0 if has_sample else gap + 1
        sp = sparse.step(params, MasterInputs(None, np.array([v]), np.zeros(1), np.zeros(1), np.zeros(1),
                                              x_m_measured=np.array([x_true]) if has_sample else None))
        assert sp.x_measured == has_sample
        integrated.step(params, _inputs(0.0, v, 0.0))
        worst = max(worst, abs(measured.x_m[0] - x_true))
        worst_sparse = max(worst_sparse, abs(sparse.x_m[0] - x_true) / (1 + gap))
        worst_integrated = max(worst_integrated, abs(integrated.x_m[0] - x_true))
    assert worst < 1e-12, worst
    assert worst_sparse <= 2 * 0.3 * P  # per call without a sample: at most one (skipped) period's motion
    assert worst_integrated > 1e-3  # the drift the measured position removes


def test_measured_position_continues_from_the_integrated_x_m_and_falls_back_to_integration() -> None:
    """The first measured sample fixes the offset so x_m continues where integration had it (a device
    whose driver reports x = 0.5 m at start does not make x_cmd jump by 0.5 m); a non-finite sample is not
    used (integration); samples after a gap bring x_m back to the device's position (offset unchanged)."""
    params = MasterParams()
    c = MasterController(1, P)
    for _ in range(10):
        c.step(params, _inputs(0.0, 0.1, 0.0))  # integrated: 10 periods at 0.1 m/s = 1 mm
    assert c.x_m[0] == pytest.approx(1e-3)
    s = c.step(params, MasterInputs(None, np.array([0.1]), np.zeros(1), np.zeros(1), np.zeros(1),
                                    x_m_measured=np.array([0.5])))
    assert s.x_measured and s.x_m[0] == pytest.approx(1.1e-3)  # continued: + one period's motion
    s = c.step(params, MasterInputs(None, np.array([0.1]), np.zeros(1), np.zeros(1), np.zeros(1),
                                    x_m_measured=np.array([np.nan])))
    assert not s.x_measured and s.x_m[0] == pytest.approx(1.2e-3)
    s = c.step(params, MasterInputs(None, np.array([0.0]), np.zeros(1), np.zeros(1), np.zeros(1),
                                    x_m_measured=np.array([0.51])))
    assert s.x_measured and s.x_m[0] == pytest.approx(0.51 - 0.5 + 1.1e-3)
