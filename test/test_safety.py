"""The ROS-free safety layer (lff_common.safety): validators, watchdog fades on a simulated clock,
re-engagement, the e-stop latch and the state machine."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lff_master.core.controller import MasterController, MasterInputs, MasterParams
from lff_common.safety import (
    ACTIVE,
    ESTOP,
    FAULT,
    READY,
    WAITING,
    InputValidator,
    Ramp,
    SafetyConfigError,
    SafetyParams,
    SafetySupervisor,
)

DT = 0.001


# ---------------------------------------------------------------------------------------------- validator
def test_validator_accepts_good_samples_and_counts():
    v = InputValidator("ft", 1, limit=100.0, max_age_s=0.05, frame_id="lff_handle_ft")
    assert v.check([1.0], stamp_s=10.0, frame_id="lff_handle_ft", now_s=10.001)
    assert v.check([2.0], stamp_s=10.001, frame_id="lff_handle_ft", now_s=10.002)
    assert v.accepted == 2 and v.rejected == 0 and v.last_reason == ""


@pytest.mark.parametrize(
    "sample, kwargs, kind",
    [
        ([math.nan], {}, "non_finite"),
        ([math.inf], {}, "non_finite"),
        ([-math.inf], {}, "non_finite"),
        ([101.0], {}, "limit"),
        ([-1e9], {}, "limit"),
        ([1.0, 2.0], {}, "size"),
        ([1.0], {"frame_id": "world"}, "frame"),
        ([1.0], {"stamp_s": 9.0, "now_s": 10.0}, "backwards"),
        ([1.0], {"stamp_s": 10.5, "now_s": 11.0}, "old"),
        ([1.0], {"stamp_s": 12.0, "now_s": 11.0}, "future"),
        ([1.0], {"stamp_s": math.nan, "now_s": 11.0}, "stamp"),
    ],
)
def test_validator_rejects_with_reason(sample, kwargs, kind):
    v = InputValidator("ft", 1, limit=100.0, max_age_s=0.05, frame_id="lff_handle_ft")
    assert v.check([0.0], stamp_s=10.0, frame_id="lff_handle_ft", now_s=10.0)
    args = {"frame_id": "lff_handle_ft", **kwargs}
    assert not v.check(sample, **args)
    assert v.rejected == 1 and v.reasons[kind] == 1
    assert v.last_reason.startswith("ft: ")
    # a rejected sample does not move the stamp reference: the next good sample is accepted
    assert v.check([0.5], stamp_s=10.002, frame_id="lff_handle_ft", now_s=10.003)


def test_validator_empty_frame_and_zero_age_accept_anything():
    v = InputValidator("twist", 6, limit=5.0)
    assert v.check(np.zeros(6), frame_id="any", stamp_s=0.0, now_s=1e9)
    assert v.check(np.full(6, 5.0))  # the bound itself is allowed
    assert not v.check(np.full(6, 5.0001))


def test_validator_equal_stamps_are_accepted():
    v = InputValidator("w", 1)
    assert v.check([0.0], stamp_s=1.0) and v.check([0.0], stamp_s=1.0)


# ---------------------------------------------------------------------------------------------- params
def test_safety_params_cross_checks():
    SafetyParams()
    with pytest.raises(SafetyConfigError, match="estop_fade_time_s"):
        SafetyParams(fade_time_s=0.02, estop_fade_time_s=0.03)
    with pytest.raises(SafetyConfigError, match="fade_time_s must be <="):
        SafetyParams(fade_time_s=0.2)
    with pytest.raises(SafetyConfigError):
        SafetyParams(input_timeout_s=0.0)
    with pytest.raises(SafetyConfigError):
        SafetyParams(fallback_damping_Ns_m=math.nan)


def test_ramp_rates():
    r = Ramp(1.0)
    for _ in range(49):
        r.step(0.0, DT, down_s=0.05, up_s=0.5)
    assert r.value > 0.0
    r.step(0.0, DT, down_s=0.05, up_s=0.5)
    assert r.value == pytest.approx(0.0, abs=1e-9)
    r.step(1.0, 0.25, down_s=0.05, up_s=0.5)
    assert r.value == pytest.approx(0.5)
    r.step(1.0, 10.0, down_s=0.05, up_s=0.0)
    assert r.value == 1.0


# ---------------------------------------------------------------------------------------------- supervisor
def _run(sup: SafetySupervisor, t0: float, t1: float, feed: tuple[str, ...]):
    """Tick the supervisor at 1 kHz from t0 to t1 feeding ``feed`` every tick; returns outputs."""
    out = []
    n = int(round((t1 - t0) / DT))
    for k in range(n):
        t = t0 + k * DT
        for name in feed:
            sup.feed(name, t)
        out.append((t, sup.update(t)))
    return out


LOCAL = ("ft", "twist")
REMOTE = ("slave_wrench", "slave_coupling", "slave_energy")


def _active_supervisor() -> tuple[SafetySupervisor, float]:
    sup = SafetySupervisor(LOCAL, REMOTE, SafetyParams(), remote_label="slave data")
    outs = _run(sup, 0.0, 1.0, LOCAL + REMOTE)
    assert outs[-1][1].state == ACTIVE and outs[-1][1].fade == pytest.approx(1.0)
    return sup, 1.0


def test_state_machine_waiting_ready_active():
    sup = SafetySupervisor(LOCAL, REMOTE, SafetyParams(), remote_label="slave data")
    out = sup.update(0.0)
    assert out.state == WAITING and "ft and twist" in out.reason and out.fade == 0.0
    sup.feed("ft", 0.001)
    out = sup.update(0.001)
    assert out.state == WAITING and "twist" in out.reason
    outs = _run(sup, 0.002, 0.1, LOCAL)
    assert outs[0][1].state == READY and outs[0][1].transition is not None
    assert all(o.state == READY for _, o in outs)
    # fallback while the slave link is down: no LFF, extra damping
    assert outs[-1][1].alpha_scale == 0.0 and outs[-1][1].extra_damping_Ns_m == pytest.approx(20.0)
    assert 0.0 < outs[-1][1].fade < 1.0  # re-engaging over 0.5 s
    outs = _run(sup, 0.1, 0.7, LOCAL + REMOTE)
    assert outs[0][1].state == ACTIVE and outs[0][1].reason == ""
    assert outs[-1][1].fade == pytest.approx(1.0) and outs[-1][1].slave_fade == pytest.approx(1.0)
    assert outs[-1][1].extra_damping_Ns_m == pytest.approx(0.0)
    # exactly one transition record per state change
    assert sum(o.transition is not None for _, o in outs) == 1


@pytest.mark.parametrize("silent", ["ft", "twist"])
def test_local_watchdog_fades_to_zero_within_50ms(silent):
    sup, t = _active_supervisor()
    still = tuple(n for n in LOCAL + REMOTE if n != silent)
    last_fed = t - DT
    outs = _run(sup, t, t + 0.2, still)
    fault = [(tt, o) for tt, o in outs if o.state == FAULT]
    assert fault, "no fault"
    t_detect = fault[0][0]
    # detected right after the timeout (20 ms) ...
    assert t_detect - last_fed == pytest.approx(0.02, abs=1.5 * DT)
    assert silent in fault[0][1].reason and fault[0][1].transition is not None
    # ... and faded to zero within fade_time_s (50 ms) of the detection
    zero = [tt for tt, o in outs if o.fade == 0.0]
    assert zero and zero[0] - t_detect <= 0.05 + 1e-9
    # monotone, no jump bigger than one tick's share of the ramp
    fades = np.array([o.fade for _, o in outs])
    assert np.all(np.diff(fades) <= 1e-12) and np.max(-np.diff(fades)) <= DT / 0.05 + 1e-9
    # one transition only, although the silence keeps growing
    assert sum(o.transition is not None for _, o in outs) == 1


def test_reengagement_ramp_after_local_fault():
    sup, t = _active_supervisor()
    _run(sup, t, t + 0.1, REMOTE)  # F/T and twist silent
    assert sup.state == FAULT
    outs = _run(sup, t + 0.1, t + 0.8, LOCAL + REMOTE)
    assert outs[0][1].state == ACTIVE
    fades = np.array([o.fade for _, o in outs])
    assert fades[0] < 0.01
    assert np.all(np.diff(fades) >= -1e-12)
    assert np.max(np.diff(fades)) <= DT / 0.5 + 1e-9  # ramp over reengage_time_s
    k_half = int(0.25 / DT)
    assert fades[k_half] == pytest.approx(0.5, abs=0.01)
    assert fades[-1] == pytest.approx(1.0)


def test_slave_silence_falls_back_and_reengages():
    sup, t = _active_supervisor()
    outs = _run(sup, t, t + 0.3, LOCAL)
    fault = [(tt, o) for tt, o in outs if o.state == FAULT]
    assert fault and "slave data silent" in fault[0][1].reason and "fallback" in fault[0][1].reason
    assert fault[0][0] - (t - DT) == pytest.approx(0.1, abs=1.5 * DT)
    end = outs[-1][1]
    assert end.fade == pytest.approx(1.0)  # the device keeps rendering the safe fallback
    assert end.slave_fade == 0.0 and end.alpha_scale == 0.0 and end.extra_damping_Ns_m == pytest.approx(20.0)
    zero = [tt for tt, o in outs if o.slave_fade == 0.0]
    assert zero[0] - fault[0][0] <= 0.05 + 1e-9
    back = _run(sup, t + 0.3, t + 0.9, LOCAL + REMOTE)
    sf = np.array([o.slave_fade for _, o in back])
    assert back[0][1].state == ACTIVE
    assert np.all(np.diff(sf) >= -1e-12) and sf[-1] == pytest.approx(1.0)
    assert np.max(np.diff(sf)) <= DT / 0.5 + 1e-9


def test_estop_latches_until_reset():
    sup, t = _active_supervisor()
    assert sup.estop("service ~/estop")
    assert not sup.estop("again")  # already latched
    outs = _run(sup, t, t + 0.5, LOCAL + REMOTE)
    assert all(o.state == ESTOP for _, o in outs)
    assert "service ~/estop" in outs[0][1].reason
    zero = [tt for tt, o in outs if o.fade == 0.0]
    assert zero and zero[0] - t <= 0.01 + 1e-9  # 10 ms e-stop fade
    assert outs[-1][1].slave_fade == 0.0
    ok, _ = sup.reset()
    assert ok and not sup.estopped
    back = _run(sup, t + 0.5, t + 1.1, LOCAL + REMOTE)
    assert back[0][1].state == ACTIVE and back[0][1].transition.previous == ESTOP
    fades = np.array([o.fade for _, o in back])
    assert fades[0] < 0.01 and np.max(np.diff(fades)) <= DT / 0.5 + 1e-9 and fades[-1] == pytest.approx(1.0)


def test_estop_before_inputs_and_reset_without_estop():
    sup = SafetySupervisor(LOCAL, REMOTE)
    ok, msg = sup.reset()
    assert ok and "not in estop" in msg
    sup.estop("topic /lff/estop")
    assert sup.update(0.0).state == ESTOP
    sup.reset()
    assert sup.update(0.001).state == WAITING


def test_no_local_inputs_goes_ready_then_active():
    """The slave in sim mode: no local inputs, only the remote (master) data."""
    sup = SafetySupervisor((), ("master_energy",), remote_label="master data")
    assert sup.update(0.0).state == READY
    sup.feed("master_energy", 0.001)
    assert sup.update(0.001).state == ACTIVE


def test_fade_reaches_zero_on_the_actuator_command():
    """End to end with the core: the command under a local fault is zero within 20 + 50 ms and stays
    finite and bounded throughout."""
    params = MasterParams()
    ctrl = MasterController(1, DT)
    sup, _ = _active_supervisor()
    t = 1.0
    f_h = np.array([5.0])
    v = np.array([0.1])
    zero = np.zeros(1)
    commands = []
    for k in range(200):
        tt = t + k * DT
        if k < 50:  # inputs fresh for 50 ms, then F/T and twist stop
            for name in LOCAL:
                sup.feed(name, tt)
        for name in REMOTE:
            sup.feed(name, tt)
        out = sup.update(tt)
        step = ctrl.step(
            params,
            MasterInputs(
                f_h if k < 50 else None, v, zero, zero, zero, fade=out.fade, slave_fade=out.slave_fade,
                alpha_scale=out.alpha_scale, extra_damping_Ns_m=out.extra_damping_Ns_m,
            ),
        )
        commands.append(step.force_command[0])
    u = np.array(commands)
    assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= params.force_limit_N)
    assert abs(u[50 + 20 + 50 + 2]) == 0.0


# ---------------------------------------------------------------------------------------------- fuzzing
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from lff_common.msg_convert import (  # noqa: E402
    MalformedMessage,
    PortEnergyPacker,
    WrenchStampedPacker,
    parse_port_energy,
    parse_twist,
    parse_wrench_stamped,
)

ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=300, deadline=None)
@given(values=st.lists(ANY_FLOAT, min_size=0, max_size=7), stamp=ANY_FLOAT, limit=st.floats(0.0, 1e6))
def test_validator_never_raises_and_accepts_only_finite_bounded(values, stamp, limit):
    v = InputValidator("fuzz", 3, limit=limit, max_age_s=0.05, frame_id="f")
    ok = v.check(values, stamp_s=stamp, frame_id="f", now_s=0.0)
    if ok:
        assert len(values) == 3 and all(math.isfinite(x) and abs(x) <= limit for x in values)
        assert math.isfinite(stamp) and abs(stamp) <= 0.05
    assert v.accepted + v.rejected == 1


@settings(max_examples=500, deadline=None)
@given(body=st.binary(max_size=120))
def test_raw_parsers_reject_garbage_with_one_exception_type(body):
    """Random CDR bodies: a parser returns or raises MalformedMessage, nothing else escapes."""
    data = b"\x00\x01\x00\x00" + body
    for parse in (lambda d: parse_wrench_stamped(d, 6), lambda d: parse_twist(d, 6), parse_port_energy):
        try:
            parse(data)
        except MalformedMessage:
            pass


@settings(max_examples=200, deadline=None)
@given(values=st.lists(ANY_FLOAT, min_size=1, max_size=6), frame=st.text(max_size=12), cut=st.integers(0, 200))
def test_raw_roundtrip_and_truncation(values, frame, cut):
    n = len(values)
    data = WrenchStampedPacker(frame).pack(3, 4, values)
    stamp, frame2, got = parse_wrench_stamped(data, n)
    assert frame2 == frame and stamp == pytest.approx(3.000000004)
    assert all((a == b) or (math.isnan(a) and math.isnan(b)) for a, b in zip(got, values))
    energy = PortEnergyPacker(frame, n).pack(1, 2, 7, values, values, values)
    assert parse_port_energy(energy)[2] == 7
    for raw in (data, energy):
        short = raw[: min(cut, len(raw) - 1)]
        try:
            parse_wrench_stamped(short, n) if raw is data else parse_port_energy(short)
        except MalformedMessage:
            pass
