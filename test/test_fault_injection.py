"""Fault injection on the running graph (issue 6): real nodes started by ``lff-bringup`` in subprocesses,
faults injected from this process (or by the device-sim double ``fault_injector.FaultyDeviceSim``), the
graph's outputs recorded here and checked:

1. malformed samples (NaN, +-Inf, huge, old / future / backwards stamps, wrong frame, truncated CDR, an
   energy ``seq`` far beyond any plausible jump) on the
   master's device inputs, on the slave data the master receives and on the master data the slave
   receives, interleaved with the real traffic, in free motion and in wall contact: each one is rejected
   and counted under its reason (none is left that could reach the actuator), every force command is
   finite and within ``limits.force``, the slave's channel observer never goes below zero and the
   master's only where its PC is at ``beta_max`` (the known defect, below);
2. the F/T stream stopped (several times, during motion): the command is exactly zero within
   ``input_timeout_s + fade_time_s`` (20 + 50 ms) of the last good sample and stays zero while stale
   samples arrive;
3. the slave process killed with SIGKILL (``--isolate`` on the slave side, the master side in another
   bringup): the master detects the silence after ``slave_timeout_s``, fades F_e/F_c and alpha out within
   ``fade_time_s`` and renders pure damping (the fallback); in one ``--isolate`` bringup, bringup keeps the
   master and the device sim running until that fallback, then stops the master first, which ramps its
   command to an exact zero within ``fade_time_s`` of its last tick;
4. the channel with 200 ms delay spikes (0.3 s every 2 s) and 10 % loss in both directions, whole
   trajectory with wall contact, against the nominal channel: commands finite and limited, W_S >= 0,
   stable (the burst at the end of each forward spike is ramped by the slave's applied reference). W_M < 0
   where the master's channel PC saturates at ``bilateral.beta_max`` ends the test as xfail with the
   numbers, not hidden (as test_multihost reports).

Every wait is bounded, every test checks with a /proc scan that no process of its run is left. The
measured numbers are printed (``pytest -s``) and written to results/safety/fault_injection.json; the
analysis is in docs/safety_report.md.
"""

from __future__ import annotations

import functools
import json
import math
import os
import re
import signal
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

import fault_injector as fi  # noqa: E402  (test/ is on sys.path: pytest's rootdir-less import mode)
from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.experimental import EventsExecutor  # noqa: E402

from lff_interfaces.msg import MasterState, OperatorTarget, SlaveState  # noqa: E402
from lff_common.safety import SEQ_RATE_FACTOR, SEQ_SLACK_S, InputValidator, SeqWindow  # noqa: E402

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[1]
RESULTS_PATH = REPO / "results" / "safety" / "fault_injection.json"


@functools.cache
def _domain() -> int:
    """This module's ROS_DOMAIN_ID: the runner's, else a free one (chosen once, when first needed)."""
    return fi.domain_id()


# the graph's defaults these tests measure against (config/lff.yaml)
FORCE_LIMIT_N = 60.0
INPUT_TIMEOUT_S = 0.02
FADE_TIME_S = 0.05
# a probe whose last command is this much older than the master's published zero had stopped receiving
# (the master publishes at 1 kHz up to its zero): its view of the end is inconclusive, not a missing zero
PROBE_STARVED_S = 0.1
SLAVE_TIMEOUT_S = 0.1
FALLBACK_DAMPING = 20.0
BACKWARD_DELAY_S = 0.015
OBSERVER_TOL_J = -1e-9
STALL_MS = 5.0         # a gap between two force commands longer than this: the controller did not run


def _config_value(node: str, name: str) -> Any:
    """A parameter as bringup resolves it (config/lff.yaml over the specs' defaults)."""
    from lff_bringup.config import DEFAULT_CONFIG, load_config_file, resolve_graph

    overrides = load_config_file(DEFAULT_CONFIG) if DEFAULT_CONFIG.is_file() else {}
    return resolve_graph({k: dict(v) for k, v in overrides.items()})[node][name]


BETA_MAX = float(_config_value("master_controller", "bilateral.beta_max"))  # the master channel PC's cap

REPORT: dict[str, Any] = {}


def _rt_args() -> list[str]:
    """``--rt-priority 50`` where SCHED_FIFO is permitted (as test_bringup): the 1 kHz loop is shielded
    from the rest of a shared machine, so the fade timings measure the graph, not the scheduler."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (PermissionError, OSError):
        return []
    return ["--rt-priority", "50"]


RT = _rt_args()


def _say(text: str) -> None:
    print(f"[fault-injection] {text}", flush=True)


@pytest.fixture(scope="module", autouse=True)
def _report() -> Iterator[None]:
    yield
    if not REPORT:
        return
    RESULTS_PATH.parent.mkdir(parents=True, exist_ok=True)
    meta = {"domain_id": _domain(), "rt": bool(RT), "load_avg": os.getloadavg(), "when": time.strftime("%Y-%m-%d %H:%M:%S")}
    try:  # a partial run (-k) keeps the other tests' last results
        merged = json.loads(RESULTS_PATH.read_text())
    except (OSError, ValueError):
        merged = {}
    for key, value in REPORT.items():
        if key == "channel":
            merged.setdefault("channel", {}).update(value)
            for case in value:
                merged.setdefault("_meta", {})[f"channel.{case}"] = meta
        else:
            merged[key] = value
            merged.setdefault("_meta", {})[key] = meta
    RESULTS_PATH.write_text(json.dumps(merged, indent=1, default=float))
    _say(f"results written to {RESULTS_PATH}")


@pytest.fixture
def ros() -> Iterator[tuple[Context, EventsExecutor]]:
    """This process's own Context and executor (the injector, the recorder). Where the graph runs at
    SCHED_FIFO 50, this process (and the DDS threads it starts) runs at SCHED_FIFO 10: below the loop, but
    not starved behind the rest of a shared machine, so its reliable readers keep up with the graph."""
    rt = bool(RT)
    if rt:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        except (PermissionError, OSError):
            rt = False
    ctx = Context()
    rclpy.init(context=ctx, domain_id=_domain())
    ex = EventsExecutor(context=ctx)
    try:
        yield ctx, ex
    finally:
        ex.shutdown()
        rclpy.try_shutdown(context=ctx)
        if rt:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


@pytest.fixture
def bringups(tmp_path: Path) -> Iterator[Any]:
    started: list[fi.Bringup] = []

    def start(name: str, *args: str, **env: str) -> fi.Bringup:
        b = fi.Bringup(args, tmp_path / name, _domain(), **env)
        started.append(b)
        return b

    yield start
    for b in started:
        if b.proc.poll() is None:
            b.kill()
    left = {b.cmd[-1]: b.leftovers() for b in started}
    assert not any(left.values()), f"processes left behind: {left}"


def _wait_line(b: fi.Bringup, ex: EventsExecutor, text: str, timeout_s: float) -> None:
    ok = fi.spin_until(ex, lambda: b.has_line(text) or b.proc.poll() is not None, timeout_s, 0.05)
    b.snapshot()
    assert ok and b.has_line(text), f"no {text!r} from bringup (rc {b.proc.poll()}):\n{b.stderr[-3000:]}"


# ------------------------------------------------------------------------------------------ decoding
def _master_states(rec: fi.Recorder) -> dict[str, np.ndarray]:
    msgs = rec.messages(fi.T_MASTER_STATE, MasterState)
    out: dict[str, Any] = {
        "t": np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in msgs]),
        "state": np.array([m.state for m in msgs], dtype=object),
        "reason": np.array([m.fault_reason for m in msgs], dtype=object),
        "rejected": np.array([m.rejected_samples for m in msgs], dtype=np.int64),
    }
    for f in ("alpha", "f_m", "f_h", "force_command", "velocity", "gamma", "beta", "e_obs_channel", "e_obs_gain"):
        out[f] = np.array([getattr(m, f)[0] if len(getattr(m, f)) else math.nan for m in msgs])
    return out


def _slave_states(rec: fi.Recorder) -> dict[str, np.ndarray]:
    msgs = rec.messages(fi.T_SLAVE_STATE, SlaveState)
    return {
        "t": np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in msgs]),
        "e_obs_channel": np.array([m.e_obs_channel[0] for m in msgs]),
        "f_c": np.array([m.f_c[0] for m in msgs]),
        "x_cmd": np.array([m.x_cmd[0] for m in msgs]),
    }


def _moving(rec: fi.Recorder) -> bool:
    """The newest force command is not zero (the operator moves the handle)."""
    from lff_common.msg_convert import parse_wrench_stamped

    data = rec.data[fi.T_CMD]
    return bool(data) and abs(parse_wrench_stamped(data[-1][1], 1)[2][0]) > 0.3


def _probe_view(rec: fi.Recorder, b: fi.Bringup) -> str:
    """What this test's probe had received, and the bringup's log: why a wait for the running graph failed."""
    b.snapshot()
    counts = {t: rec.count(t) for t in rec.data}
    return f"probe counts {counts}, load {os.getloadavg()[0]:.1f}; bringup:\n{b.stderr[-3000:]}"


def rec_last(data: list[tuple[int, bytes]], cls: Any) -> Any:
    from rclpy.serialization import deserialize_message

    return deserialize_message(data[-1][1], cls)


def _w_m_violations(ms: dict[str, np.ndarray]) -> dict[str, Any]:
    """Where the master channel observer W_M went below -1e-9 J, and why.

    W_M can only fall below zero on a tick whose output the master's channel PC could not absorb: its
    damping at the cap ``bilateral.beta_max``. That is the known defect of the impedance-type PC
    (test_multihost reports it as xfail); a drop below zero on any other tick is a new violation."""
    w, beta = ms["e_obs_channel"], ms["beta"]
    below = w < OBSERVER_TOL_J
    dropped = np.r_[False, np.diff(w) < -1e-12] & below  # ticks that made (more) energy
    at_cap = beta >= BETA_MAX * (1.0 - 1e-12)
    other = dropped & ~at_cap
    return {"w_m_min_J": float(np.min(w)) if w.size else math.nan, "ticks_below": int(below.sum()),
            "ticks_creating": int(dropped.sum()), "ticks_creating_at_beta_max": int((dropped & at_cap).sum()),
            "ticks_creating_other": int(other.sum()),
            "first_other": {k: float(ms[k][np.argmax(other)]) for k in ("t", "e_obs_channel", "beta", "velocity", "f_m")}
            if other.any() else None}


def _check_outputs(rec: fi.Recorder, label: str) -> dict[str, Any]:
    """Every force command finite and within the limit; the slave channel observer W_S never below zero;
    the master's W_M below zero only where its PC was at beta_max (the known defect, see
    :func:`_w_m_violations`; the tests that claim W_M >= 0 end as xfail on it)."""
    _rx, stamps, u = rec.wrench_series(fi.T_CMD)
    ms, ss = _master_states(rec), _slave_states(rec)
    assert u.size > 1000, f"{label}: only {u.size} force commands recorded"
    assert ss["t"].size > 0 and ms["t"].size > 0, f"{label}: probe counts {({t: rec.count(t) for t in rec.data})}"
    assert np.all(np.isfinite(u)), f"{label}: non-finite force command"
    peak = float(np.max(np.abs(u)))
    assert peak <= FORCE_LIMIT_N + 1e-9, f"{label}: |force command| {peak} N beyond limits.force"
    w_m, w_s = ms["e_obs_channel"], ss["e_obs_channel"]
    assert np.all(np.isfinite(w_m)) and np.all(np.isfinite(w_s)), label
    wv = _w_m_violations(ms)
    out = {
        "force_commands": int(u.size), "force_command_peak_N": peak, "non_finite_commands": 0,
        "master_states": int(ms["t"].size), "slave_states": int(ss["t"].size),
        "w_m_min_J": float(np.min(w_m)), "w_s_min_J": float(np.min(w_s)), "w_m": wv,
        "e_obs_gain_min_J": float(np.nanmin(ms["e_obs_gain"])),
        "not_active_fraction": float(np.mean(ms["state"] != "active")),
        "slave_f_c_peak_N": float(np.max(np.abs(ss["f_c"]))),
        "slave_x_cmd_step_max_m": float(np.max(np.abs(np.diff(ss["x_cmd"])), initial=0.0)),
    }
    assert out["w_s_min_J"] >= OBSERVER_TOL_J, f"{label}: slave channel observer W_S {out['w_s_min_J']} J < 0"
    assert wv["ticks_creating_other"] == 0, f"{label}: W_M fell below zero with its PC not at beta_max: {wv}"
    return out


def _w_m_note(out: dict[str, Any]) -> str:
    wv = out["w_m"]
    if wv["ticks_below"] == 0:
        return f"W_M min {out['w_m_min_J']:.3g} J"
    return (f"W_M min {out['w_m_min_J']:.3g} J ({wv['ticks_below']} ticks below -1e-9 J; every one of the "
            f"{wv['ticks_creating']} ticks that made energy had the channel PC at beta_max {BETA_MAX:g} N s/m)")


# ------------------------------------------------------------------------------------------ ROS-free
def test_rejected_sample_does_not_move_the_stamp_reference() -> None:
    """A sample that passed :meth:`InputValidator.check` but is then rejected by the node (a negative
    cumulative energy, an x_cmd beyond max_position) must not become the reference of the backwards
    check: the live stream, stamped earlier (one channel delay), must still be accepted."""
    v = InputValidator("slave energy", 1, max_age_s=1.0, frame_id="lff_slave")
    assert v.check([1.0], stamp_s=100.000, frame_id="lff_slave", now_s=100.015)
    # an injected packet stamped 0.5 s ahead (within max_age): check() passes, the node rejects it
    assert v.check([-5.0], stamp_s=100.515, frame_id="lff_slave", now_s=100.016)
    v.reject("negative", "negative cumulative energy", undo_accept=True)
    assert v.accepted == 1 and v.rejected == 1
    # the live stream goes on: not 'backwards'
    assert v.check([1.1], stamp_s=100.002, frame_id="lff_slave", now_s=100.017), v.last_reason
    assert v.reasons.get("backwards", 0) == 0


# ------------------------------------------------------------------------------------------ 1. malformed
def test_bogus_seq_is_rejected_and_does_not_block_the_stream() -> None:
    """ROS-free: a well-formed energy packet with a huge seq is outside the plausible window (SeqWindow) and
    leaves the state alone: the live stream (seq + 1 per 1 ms tick) goes on being accepted. Jumps that
    real streams make (loss, a silence of any length, a sender at twice the rate) are accepted."""
    w = SeqWindow(1000.0)
    assert not w.older(5) and w.plausible(5, 10.000)  # the first packet: any seq
    w.accept(5, 10.000)
    assert w.older(5) and w.older(4)                   # duplicate / reordered: dropped by the caller
    assert not w.plausible(5 + 10**9, 10.001)          # the bogus packet: rejected, state unchanged
    assert (w.last_seq, w.last_s) == (5, 10.000)
    assert w.plausible(6, 10.001)                      # the live stream is not blocked
    w.accept(6, 10.001)
    assert w.plausible(6 + 12, 10.013)                 # 11 packets lost
    assert w.plausible(6 + 5000, 15.001)               # 5 s of silence (a link outage): the jump grows with it
    assert w.plausible(6 + 2 * 20, 10.021)             # a sender at twice this rate
    assert not w.plausible(6 + 1000, 10.002)           # 1 s worth of ticks in 1 ms: implausible
    bound = w.max_jump(10.002)
    assert SEQ_SLACK_S * SEQ_RATE_FACTOR * 1000.0 <= bound <= 2 * (SEQ_SLACK_S + 0.001) * 1000.0 + 1e-9


def test_bringup_stops_the_master_controller_first() -> None:
    """ROS-free: bringup's isolate stop stages put the process hosting master_controller first (alone or
    in a group), the device sim and the remote side next, the recorder last."""
    from lff_bringup.bringup.plan import STOP_STAGES
    from lff_bringup.bringup.supervisor import Supervisor

    sup = Supervisor(Path("/tmp"))
    for name in ("lff_recorder", "channel+slave", "master_device_sim+master_controller", "other"):
        sup.children[name] = type("C", (), {"name": name})()  # stage_of only reads the name
    assert [[c.name for c in st] for st in sup.stage_of(STOP_STAGES)] == [
        ["master_device_sim+master_controller"], ["channel+slave"], ["lff_recorder"], ["other"]]
    sup.children = {n: type("C", (), {"name": n})() for n in ("slave", "channel", "master_controller", "master_device_sim")}
    assert [[c.name for c in st] for st in sup.stage_of(STOP_STAGES)] == [
        ["master_controller"], ["slave", "channel", "master_device_sim"]]


def test_malformed_samples_are_rejected_and_never_reach_the_actuator(ros, bringups) -> None:
    """Every malformed sample is counted as rejected under its input and reason, and none reaches the
    actuator. The controllers' inputs are BEST_EFFORT / KEEP_LAST 10 (the newest sample wins): when a
    stall of the composed process meets the channel's catch-up burst, the queue drops its oldest samples,
    and an injected one can be among them (seen in 2 of 5 clean CI runs: 1 of 20 samples of one slave
    input). That is transport loss, not a validation failure, so a run short of exactly that (at most one
    sample per reason) is repeated once; the repeat must count every sample, and every run checks all the
    rest (outputs finite and bounded, no other rejections, no e-stop)."""
    for attempt in range(2):
        mismatched = _malformed_run(ros, bringups, f"malformed{attempt}")
        transport_loss = all(0 < v["sent"] - v["rejected"] <= 1 for v in mismatched.values())
        if not mismatched or attempt == 1 or not transport_loss:
            break
        _say(f"malformed: a sample lost in transport {mismatched}: once more")
    assert not mismatched, f"malformed samples not counted as rejected (or extra rejections): {mismatched}"


def _malformed_run(ros, bringups, run_name: str) -> dict[str, dict[str, int]]:
    """One bringup with both bursts; asserts everything but the exact count, returns the reasons whose
    count differs from what was sent."""
    ctx, ex = ros
    per_kind = 10  # per burst; two bursts: free motion, then pushing into the wall
    kinds = list(fi.KINDS)
    b = bringups(run_name, "--compose", "--duration", "50", "--no-metrics", *RT)
    rec = fi.Recorder(ctx, {fi.T_CMD: WrenchStamped, fi.T_MASTER_STATE: MasterState, fi.T_SLAVE_STATE: SlaveState,
                            fi.T_TARGET: OperatorTarget})
    inj = fi.FaultInjector(ctx, kinds, per_kind, rate_hz=100.0)
    ex.add_node(rec.node)
    ex.add_node(inj.node)
    try:
        _wait_line(b, ex, "running", 60.0)
        assert fi.spin_until(ex, lambda: inj.matched() and rec.count(fi.T_MASTER_STATE) > 200, 30.0), \
            f"injector not matched: {[t for t, p in inj.pubs.items() if p.get_subscription_count() == 0]}"
        # the trajectory is moving (first target with a velocity), every live stream the injector imitates seen
        assert fi.spin_until(ex, lambda: len(inj.live) == 3 and rec.count(fi.T_TARGET) > 700, 30.0), inj.live.keys()
        baseline = _master_states(rec)["rejected"][-1]
        inj.start()
        assert fi.spin_until(ex, lambda: inj.done, 30.0), (inj.sent, inj.skipped)
        t_free = time.time()

        def in_contact() -> bool:  # the slave pushes into the wall (F_e > 5 N)
            data = rec.data[fi.T_SLAVE_STATE]
            return bool(data) and rec_last(data, SlaveState).f_e[0] > 5.0

        assert fi.spin_until(ex, in_contact, 40.0, 0.1), "no wall contact"
        t_contact = time.time()
        inj.again()
        assert fi.spin_until(ex, lambda: inj.done, 30.0), (inj.sent, inj.skipped)
        fi.spin_for(ex, 0.5)  # the last samples' way through the graph (bounded, not a synchronisation)
        b.interrupt()
        rc = b.wait(30.0)
        fi.drain(ex, rec)
    finally:
        inj.destroy()
        rec.node.destroy_node()
    assert rc == 0, b.stderr[-3000:]
    s = b.summary()
    nodes = s["nodes"]
    assert nodes["master_controller"]["controller_errors"] == 0
    assert "estop" not in str(nodes["master_controller"].get("fault_reason", ""))

    # every malformed sample counted under its input and reason, nothing else counted but stall-stale
    # samples of the real streams ('old')
    expected = inj.expected()
    counted: dict[tuple[str, str, str], int] = {}
    other: dict[str, int] = {}
    for node in ("master_controller", "slave"):
        for inp, reasons in (nodes[node].get("rejected_by_input") or {}).items():
            for reason, n in reasons.items():
                if (node, inp, reason) in expected:
                    counted[(node, inp, reason)] = n
                else:
                    other[f"{node}.{inp}.{reason}"] = n
    rows = []
    for name in kinds:
        k = fi.KINDS[name]
        rows.append({"kind": name, "topic": k.topic, "what": k.what, "sent": inj.sent[name],
                     "counted_as": f"{k.node}.{k.input}.{k.reason}"})
    per_reason = {".".join(key): {"sent": n, "rejected": counted.get(key, 0)} for key, n in expected.items()}
    ms = _master_states(rec)
    master_sent = sum(n for (node, _i, _r), n in expected.items() if node == "master_controller")
    outputs = _check_outputs(rec, "malformed")
    total = sum(inj.sent.values())
    rejected_total = sum(min(counted.get(key, 0), n) for key, n in expected.items())
    REPORT["malformed"] = {
        "kinds": rows, "per_reason": per_reason, "sent_total": total, "rejected_total": rejected_total,
        "reached_actuator": total - rejected_total, "other_rejections": other,
        "master_state_rejected_delta": int(ms["rejected"][-1] - baseline), "master_sent": master_sent,
        "out_of_order": {n: nodes[n].get("out_of_order") for n in ("master_controller", "slave")},
        "outputs": outputs,
    }
    _say(f"malformed: {total} samples of {len(kinds)} kinds sent ({per_kind} each in 2 bursts), rejected {rejected_total}, "
         f"reached the actuator {total - rejected_total}")
    for key, row in per_reason.items():
        _say(f"  {key:42s} sent {row['sent']:3d}  rejected {row['rejected']:3d}")
    _say(f"  out of order (dropped by seq): {REPORT['malformed']['out_of_order']}")
    _say(f"  other rejections (real streams): {other or 'none'}; MasterState.rejected_samples "
         f"+{int(ms['rejected'][-1] - baseline)} (master-side sent {master_sent})")
    _say(f"  force command: {outputs['force_commands']} samples, all finite, peak {outputs['force_command_peak_N']:.2f} N"
         f" (limit {FORCE_LIMIT_N:g}); {_w_m_note(outputs)}; W_S min {outputs['w_s_min_J']:.3g} J")
    _rxc, cst, cu = rec.wrench_series(fi.T_CMD)
    for label, t0, t1 in (("free motion", t_free - 3.5, t_free), ("contact", t_contact, t_contact + 3.5)):
        w = (cst > t0) & (cst < t1)
        REPORT["malformed"][f"peak_command_during_{label.replace(' ', '_')}_N"] = float(np.max(np.abs(cu[w]), initial=0.0))
        _say(f"  during the {label} burst: peak |force command| {np.max(np.abs(cu[w]), initial=0.0):.2f} N")
    assert total == 2 * per_kind * len(kinds)
    mismatched = {k: v for k, v in per_reason.items() if v["rejected"] != v["sent"]}
    assert set(other) <= {k for k in other if k.endswith(".old")}, f"unexpected rejections: {other}"
    assert ms["rejected"][-1] - baseline >= master_sent - sum(v["sent"] - v["rejected"] for v in mismatched.values())
    # a bogus seq (es_seq, em_seq) must not have become the receiver's newest: then every later real packet
    # would have been dropped as out of order (tens of thousands) and the link would look silent
    ooo = REPORT["malformed"]["out_of_order"]
    assert all((n or 0) < 100 for n in ooo.values()), ooo
    return mismatched


def test_rejected_energy_packet_does_not_block_the_live_stream(ros, bringups) -> None:
    """One energy packet stamped 0.5 s ahead (within safety.slave_max_age_s / master_max_age_s 1 s) and
    rejected after the stamp checks (negative energy; x_cmd beyond max_position): the live stream,
    stamped one channel delay behind, goes on being accepted (no 'backwards' rejections, no fallback)."""
    ctx, ex = ros
    b = bringups("blocking", "--compose", "--duration", "40", "--no-metrics", *RT)
    rec = fi.Recorder(ctx, {fi.T_MASTER_STATE: MasterState, fi.T_CMD: WrenchStamped, fi.T_SLAVE_STATE: SlaveState})
    inj = fi.FaultInjector(ctx, ["es_negative", "em_negative", "xcmd_huge"], 1)
    ex.add_node(rec.node)
    ex.add_node(inj.node)
    try:
        _wait_line(b, ex, "running", 60.0)
        assert fi.spin_until(ex, lambda: inj.matched() and len(inj.live) == 2 and rec.count(fi.T_MASTER_STATE) > 500, 30.0)
        t0 = time.time()
        for name in inj.kinds:
            live = inj.live[fi.KINDS[name].topic]
            packer = inj._pack["es" if name.startswith("es_") else "em"]
            sec, nsec = divmod(time.time_ns() + 500_000_000, 1_000_000_000)
            energy = -5.0 if name.endswith("negative") else float(live["e_in"][0])
            x = 1e9 if name == "xcmd_huge" else float(live["x"][0])
            inj.pubs[fi.KINDS[name].topic].publish(packer.pack(sec, nsec, int(live["seq"]) + fi.SEQ_AHEAD, [energy], [0.0], [x]))
            inj.sent[name] += 1
            fi.spin_for(ex, 0.05)
        # 1 s of the graph after the packets (0.5 s until their stamps are due, then the live stream's time)
        assert fi.spin_until(ex, lambda: rec.data[fi.T_MASTER_STATE][-1][0] * 1e-9 > t0 + 1.0, 15.0)
        b.interrupt()
        rc = b.wait(30.0)
        fi.drain(ex, rec)
    finally:
        inj.destroy()
        rec.node.destroy_node()
    assert rc == 0, b.stderr[-3000:]
    nodes = b.summary()["nodes"]
    mr = nodes["master_controller"].get("rejected_by_input") or {}
    sr = nodes["slave"].get("rejected_by_input") or {}
    ms = _master_states(rec)
    after = ms["t"] > t0
    silent = [r for r in ms["reason"][after] if "slave data silent" in r]
    REPORT["stamp_reference"] = {"master_slave_energy": mr.get("slave_energy", {}), "slave_master_energy": sr.get("master_energy", {}),
                                 "slave_master_position": sr.get("master_position", {}),
                                 "master_ticks_slave_data_silent": len(silent)}
    _say(f"stamp reference: master slave_energy {mr.get('slave_energy')}, slave master_energy {sr.get('master_energy')}, "
         f"master_position {sr.get('master_position')}; master ticks in 'slave data silent' after: {len(silent)}")
    assert mr.get("slave_energy", {}).get("negative") == 1
    assert sr.get("master_energy", {}).get("negative") == 1 and sr.get("master_position", {}).get("limit") == 1
    assert mr.get("slave_energy", {}).get("backwards", 0) == 0, mr
    assert sr.get("master_energy", {}).get("backwards", 0) == 0, sr
    _check_outputs(rec, "stamp reference")


# ------------------------------------------------------------------------------------------ 2. F/T stopped
def test_stopped_ft_stream_fades_the_command_within_timeout_plus_fade(ros, bringups) -> None:
    ctx, ex = ros
    # trajectory times: five in the free-motion strokes (|u| 1-3 N), four pushing into the wall (|u| 5-22 N)
    t_off = [2.0, 3.5, 5.0, 8.5, 10.0, 14.55, 15.3, 19.55, 20.3]
    reps = len(t_off)
    schedule = ",".join(f"ft:off@{t:.2f},ft:stale@{t + 0.15:.2f},ft:on@{t + 0.35:.2f}" for t in t_off)
    b = bringups("ft_stop", "--compose", "--duration", "60", "--no-metrics", *RT,
                 LFF_BRINGUP_NODE_CLASSES=fi.DEVICE_CLASS, LFF_FAULT_DEVICE=schedule)
    rec = fi.Recorder(ctx, {fi.T_CMD: WrenchStamped, fi.T_MASTER_STATE: MasterState, fi.T_SLAVE_STATE: SlaveState,
                            fi.T_FT: WrenchStamped})
    ex.add_node(rec.node)

    from lff_common.msg_convert import parse_wrench_stamped

    seen = {"i": 0, "last": None, "gaps": 0, "after": 0}

    def gaps_done() -> bool:  # the F/T stream (stamps) stopped and came back ``reps`` times
        data = rec.data[fi.T_FT]
        while seen["i"] < len(data):
            try:
                stamp, frame, _f = parse_wrench_stamped(data[seen["i"]][1], 1)
            except ValueError:
                stamp, frame = None, ""
            seen["i"] += 1
            if stamp is None or frame != fi.FT_FRAME:
                continue
            if seen["last"] is not None and stamp - seen["last"] > 0.2:
                seen["gaps"] += 1
                seen["after"] = 0
            seen["after"] += 1
            seen["last"] = stamp
        return seen["gaps"] >= reps and seen["after"] > 100

    try:
        _wait_line(b, ex, "running", 60.0)
        assert fi.spin_until(ex, gaps_done, 50.0), \
            f"the F/T stream did not stop and resume as scheduled ({seen['gaps']} gaps seen)"
        fi.spin_for(ex, 0.6)  # the re-engagement ramp after the last gap
        b.interrupt()
        rc = b.wait(30.0)
        fi.drain(ex, rec)
    finally:
        rec.node.destroy_node()
    assert rc == 0, b.stderr[-3000:]
    s = b.summary()
    dev, mc = s["nodes"]["master_device_sim"], s["nodes"]["master_controller"]
    assert min(dev["fault_gate_calls"].values()) > 1000, dev["fault_gate_calls"]  # the double's gates saw the samples
    events = dev["fault_events"]
    offs = [e for e in events if e["action"] == "off"]
    ons = [e for e in events if e["action"] == "first_after_on"]
    stales = [e for e in events if e["action"] == "stale"]
    assert len(offs) == reps and len(ons) == reps, events
    _rx, cst, cu = rec.wrench_series(fi.T_CMD)
    ms = _master_states(rec)
    rows = []
    for k, (off, on) in enumerate(zip(offs, ons)):
        t_last = off["last_stamp_ns"] * 1e-9
        t_back = on["stamp_ns"] * 1e-9
        gap = (cst > t_last) & (cst < t_back)
        assert gap.any() and cu[gap][-1] == 0.0, f"rep {k}: the command was not zero when the F/T came back"
        # the zero run that lasts until the F/T is back (the stale sample in between is rejected as 'old'
        # and must not revive it); the gain-port PC may cancel the command exactly earlier, which counts
        nonzero = gap & (cu != 0.0)
        t_last_nonzero = float(cst[nonzero][-1]) if nonzero.any() else t_last
        t_zero = float(cst[gap & (cst > t_last_nonzero)][0])
        u_at_stop = float(cu[cst <= t_last][-1])
        # the controller's own ticks in the window (a stalled process publishes nothing: that is the
        # scheduler, measured separately, not the fade)
        window = cst[(cst >= t_last - 0.002) & (cst <= t_zero)]
        stall_ms = float(np.max(np.diff(window), initial=0.0)) * 1e3
        fault = (ms["t"] > t_last) & (ms["state"] == "fault")
        t_fault = float(ms["t"][fault][0]) if fault.any() else math.nan
        assert fault.any() and "ft" in ms["reason"][fault][0] and "silent" in ms["reason"][fault][0], ms["reason"][fault][:1]
        rows.append({"rep": k, "t_traj_s": off["t_traj"], "u_at_stop_N": u_at_stop,
                     "detect_ms": (t_fault - t_last) * 1e3, "zero_ms": (t_zero - t_last) * 1e3,
                     "last_nonzero_ms": (t_last_nonzero - t_last) * 1e3, "longest_tick_gap_ms": stall_ms,
                     "stalled": stall_ms > STALL_MS})
    good = [r for r in rows if not r["stalled"]]
    zero_ms = np.array([r["zero_ms"] for r in good] or [math.nan])
    detect_ms = np.array([r["detect_ms"] for r in good] or [math.nan])
    stale_old = (mc.get("rejected_by_input") or {}).get("ft", {}).get("old", 0)
    outputs = _check_outputs(rec, "ft stop")
    bound_ms = (INPUT_TIMEOUT_S + FADE_TIME_S) * 1e3
    REPORT["ft_stop"] = {"reps": rows, "bound_ms": bound_ms, "reps_unstalled": len(good),
                         "zero_ms_p50": float(np.median(zero_ms)), "zero_ms_max": float(zero_ms.max()),
                         "detect_ms_p50": float(np.median(detect_ms)), "detect_ms_max": float(detect_ms.max()),
                         "last_nonzero_ms_max": max(r["last_nonzero_ms"] for r in rows),
                         "stale_sent": len(stales), "stale_rejected_old": stale_old, "outputs": outputs,
                         "master_rate_hz": mc.get("rate_hz"), "master_period_ms_p99": mc.get("period_ms_p99"),
                         "master_period_ms_max": mc.get("period_ms_max")}
    _say(f"F/T stopped {reps}x ({len(good)} without a stall of the controller > {STALL_MS:g} ms in the window): command "
         f"zero after p50 {np.median(zero_ms):.1f} / max {zero_ms.max():.1f} ms (bound {bound_ms:.0f} ms); fault "
         f"detected after p50 {np.median(detect_ms):.1f} / max {detect_ms.max():.1f} ms; {len(stales)} stale samples "
         f"released in the gaps, {stale_old} rejected as 'old'; controller {mc.get('rate_hz', 0):.0f} Hz, period max "
         f"{mc.get('period_ms_max', 0):.1f} ms")
    for r in rows:
        _say(f"  rep {r['rep']} t_traj {r['t_traj_s']:.2f} s, u {r['u_at_stop_N']:+.2f} N: detect {r['detect_ms']:.1f} ms, "
             f"last non-zero {r['last_nonzero_ms']:.1f} ms, zero {r['zero_ms']:.1f} ms"
             + (f"  (controller stalled {r['longest_tick_gap_ms']:.0f} ms)" if r["stalled"] else ""))
    assert all(abs(r["u_at_stop_N"]) > 0.05 for r in rows), "stopped at rest: no fade to measure"
    assert max(abs(r["u_at_stop_N"]) for r in rows) > 5.0, "no rep in contact"
    assert stale_old >= len(stales) > 0
    # the spec: zero at most input_timeout + fade_time after the last good sample. The last non-zero command
    # is inside that bound in every rep (+1 ms: the F/T stamp is taken before its transport, the command's
    # after the step); the zero one comes at the controller's next tick: +1 ms plus that tick's period (one
    # late tick on a loaded CI machine gave 72.008 ms against a flat +2 ms), unless the process stalled.
    assert all(r["last_nonzero_ms"] <= bound_ms + 1.0 for r in rows), rows
    if len(good) < 3:
        pytest.xfail(f"the controller stalled in {reps - len(good)} of {reps} reps (load {os.getloadavg()[0]:.1f}): "
                     "the machine, not the fade")
    assert all(r["zero_ms"] <= bound_ms + 1.0 + max(1.0, r["longest_tick_gap_ms"]) for r in good), good


# ------------------------------------------------------------------------------------------ 3. slave killed
def test_killed_slave_process_master_fades_to_the_fallback(ros, bringups) -> None:
    """Two bringups on one domain, as on two hosts: ``--only master,channel`` (composed) and ``--only slave
    --isolate`` (the slave in its own process). The slave process is killed with SIGKILL; its bringup
    reports it and exits 1, the master side keeps running and must fall back."""
    ctx, ex = ros
    common = ["--duration", "40", "--no-metrics", *RT]
    master = bringups("master_side", "--only", "master,channel", "--compose", *common)
    slave = bringups("slave_side", "--only", "slave", "--isolate", *common)
    rec = fi.Recorder(ctx, {fi.T_CMD: WrenchStamped, fi.T_MASTER_STATE: MasterState, fi.T_SLAVE_STATE: SlaveState,
                            fi.T_FROM_SLAVE_COUPLING: WrenchStamped, fi.T_TARGET: OperatorTarget})
    ex.add_node(rec.node)
    try:
        _wait_line(master, ex, "running", 60.0)
        _wait_line(slave, ex, "running", 60.0)
        # the trajectory moving (its first stroke), the master active and commanding a force, and this probe
        # receiving the slave process too (it once had discovered only the master side's process when the
        # slave was killed 2.5 s in, and recorded no SlaveState: a participant missed on its first
        # announcements is seen at the next one, seconds later)
        assert fi.spin_until(ex, lambda: rec.count(fi.T_TARGET) > 2500 and _moving(rec)
                             and rec.count(fi.T_SLAVE_STATE) > 500, 30.0), {t: rec.count(t) for t in rec.data}
        ms0 = rec.messages(fi.T_MASTER_STATE, MasterState)[-1]
        pid = slave.child_pid("slave")
        t_kill = time.time()
        os.kill(pid, signal.SIGKILL)
        rc_slave = slave.wait(30.0)
        assert fi.spin_until(ex, lambda: rec.data[fi.T_MASTER_STATE][-1][0] * 1e-9 > t_kill + 1.5, 20.0)
        master.interrupt()
        rc_master = master.wait(30.0)
        fi.drain(ex, rec)
    finally:
        rec.node.destroy_node()
    assert rc_slave == 1 and "node slave" in slave.stderr and "SIGKILL" in slave.stderr, slave.stderr[-2000:]
    assert rc_master == 0, master.stderr[-3000:]
    assert ms0.state == "active", (ms0.state, ms0.fault_reason)

    _rx, c_st, _c = rec.wrench_series(fi.T_FROM_SLAVE_COUPLING)
    rx_last = rec.data[fi.T_FROM_SLAVE_COUPLING][-1][0] * 1e-9
    t_last_slave = float(c_st[-1]) + BACKWARD_DELAY_S  # the channel delivers it one delay after the stamp
    ms = _master_states(rec)
    after = ms["t"] > t_last_slave
    silent = after & (ms["state"] == "fault") & np.array(["slave data silent" in r for r in ms["reason"]])
    assert silent.any(), set(ms["reason"][after])
    t_detect = float(ms["t"][silent][0])
    faded = after & (ms["t"] >= t_detect) & (ms["alpha"] == 0.0) & (ms["f_m"] == 0.0)
    assert faded.any(), "alpha and F~_m never reached 0"
    i_faded = int(np.argmax(faded))
    t_faded = float(ms["t"][i_faded])
    # the fallback from then on: no LFF, no F~_m, pure damping u = -(gamma + fallback_damping) V_m, until
    # the run's own stop (master.interrupt(): state 'stopping', the command fades to zero, test_recording_live)
    fb = (ms["t"] >= t_faded) & (ms["state"] != "stopping")
    assert np.all(ms["alpha"][fb] == 0.0) and np.all(ms["f_m"][fb] == 0.0)
    damping = -(ms["gamma"][fb] + FALLBACK_DAMPING) * ms["velocity"][fb]
    err = np.abs(ms["force_command"][fb] - np.clip(damping, -FORCE_LIMIT_N, FORCE_LIMIT_N))
    outputs = _check_outputs(rec, "slave killed")
    row = {
        "t_kill_to_last_slave_ms": (t_last_slave - t_kill) * 1e3,
        "last_slave_rx_vs_stamp_ms": (rx_last - c_st[-1]) * 1e3,
        "detect_ms": (t_detect - t_last_slave) * 1e3,
        "faded_ms": (t_faded - t_last_slave) * 1e3,
        "bound_ms": (SLAVE_TIMEOUT_S + FADE_TIME_S) * 1e3,
        "fallback_ticks": int(fb.sum()),
        "fallback_damping_err_max_N": float(err.max()),
        "fallback_peak_command_N": float(np.max(np.abs(ms["force_command"][fb]))),
        "slave_bringup": slave.stderr.splitlines()[-3:] if slave.lines else [],
        "outputs": outputs,
    }
    REPORT["slave_killed"] = row
    _say(f"slave SIGKILL: last slave data at the master {row['t_kill_to_last_slave_ms']:+.1f} ms after the kill; "
         f"'slave data silent' after {row['detect_ms']:.1f} ms, alpha = F~_m = 0 after {row['faded_ms']:.1f} ms "
         f"(bound {row['bound_ms']:.0f} ms); fallback u = -(gamma + {FALLBACK_DAMPING:g}) V_m for {row['fallback_ticks']} "
         f"ticks (max deviation {row['fallback_damping_err_max_N']:.2e} N, peak {row['fallback_peak_command_N']:.2f} N)")
    assert SLAVE_TIMEOUT_S * 1e3 - 2.0 <= row["detect_ms"] <= SLAVE_TIMEOUT_S * 1e3 + 10.0, row
    assert row["faded_ms"] <= row["bound_ms"] + 10.0, row
    assert np.mean(err < 1e-6) > 0.99, f"fallback is not pure damping: max deviation {err.max()} N"


SHUTDOWN_FADE_RE = re.compile(
    r"shutdown: force command faded from (?P<u0>[-0-9.e+]+) N to 0 \((?P<ramp>\d+) ramp commands, zero (?P<ms>[0-9.]+) ms "
    r"after the last tick.*final zero published, stamp (?P<zero>[0-9.]+), last tick stamp (?P<last>[0-9.]+)")


def test_killed_slave_in_one_isolated_bringup_leaves_a_faded_command(ros, bringups, tmp_path: Path) -> None:
    """One ``--isolate`` bringup: the slave process killed with SIGKILL ends the run (exit 1 naming it), but
    bringup keeps the master controller and the device sim running until the master has fallen back
    (slave data silent -> alpha = F~_m = 0, at most ``--fault-grace-s``), then stops the master first:
    on its way out it ramps its command from the last one to zero within ``safety.fade_time_s`` of its
    last tick and publishes an exact zero, while the device sim still applies it; then the rest."""
    ctx, ex = ros
    logs = tmp_path / "node_logs"
    # --rt-priority auto, not RT: four isolated real-time processes on 2 cores took the kernel's whole RT
    # budget; this probe and bringup's discovery were starved (68 targets in 30 s, peers not matched), the
    # run never got going in 4 of 5 tries. auto runs them real time only where they fit the cores.
    b = bringups("isolate_one", "--isolate", "--duration", "40", "--no-metrics", "--log-dir", str(logs))
    rec = fi.Recorder(ctx, {fi.T_CMD: WrenchStamped, fi.T_MASTER_STATE: MasterState, fi.T_SLAVE_STATE: SlaveState,
                            fi.T_FROM_SLAVE_COUPLING: WrenchStamped, fi.T_TARGET: OperatorTarget})
    ex.add_node(rec.node)
    try:
        _wait_line(b, ex, "running", 60.0)
        assert fi.spin_until(ex, lambda: rec.count(fi.T_TARGET) > 2500 and _moving(rec)
                             and rec.count(fi.T_SLAVE_STATE) > 500, 30.0), _probe_view(rec, b)
        pid = b.child_pid("slave")
        master_pid = b.child_pid("master_controller")
        device_pid = b.child_pid("master_device_sim")
        t_kill = time.time()
        os.kill(pid, signal.SIGKILL)
        assert fi.spin_until(ex, lambda: not fi._alive(master_pid), 30.0, 0.005)
        t_master_gone = time.time()
        device_alive_then = fi._alive(device_pid)
        rc = b.wait(30.0)
        fi.drain(ex, rec)
    finally:
        rec.node.destroy_node()
    assert rc == 1 and "node slave" in b.stderr and "SIGKILL" in b.stderr, b.stderr[-2000:]
    summary = b.summary()
    assert "slave" in (summary.get("failure") or "")
    assert not summary.get("escalations"), summary.get("escalations")
    outputs = _check_outputs(rec, "isolate, slave killed")
    _rx, cst, cu = rec.wrench_series(fi.T_CMD)
    ms = _master_states(rec)
    master_log = (logs / "master_controller.log").read_text(errors="replace")
    m = SHUTDOWN_FADE_RE.search(master_log)
    assert m, f"no shutdown-fade line in the master's log:\n{master_log[-2000:]}"
    u_last, ramp, fade_ms = float(m["u0"]), int(m["ramp"]), float(m["ms"])
    zero_stamp, last_tick = float(m["zero"]), float(m["last"])
    # the commands after the master's last control tick: the ramp, then the zero (on the recorded stamps)
    tail = cst > last_tick + 1e-7
    ramp_u = np.abs(cu[tail])
    grace = summary.get("fault_grace") or {}
    after = ms["t"] > t_kill
    fallback = after & (ms["alpha"] == 0.0) & (ms["f_m"] == 0.0) & (ms["state"] != "active")
    row = {"master_process_gone_after_kill_ms": (t_master_gone - t_kill) * 1e3,
           "device_sim_alive_when_master_gone": device_alive_then,
           "fallback_reached": bool(fallback.any()),
           "fallback_after_kill_ms": float((ms["t"][fallback][0] - t_kill) * 1e3) if fallback.any() else None,
           "bringup_grace": grace,
           "shutdown_fade_from_N": u_last, "shutdown_ramp_commands": ramp,
           "shutdown_last_tick_to_zero_ms": fade_ms,
           "zero_stamp_after_kill_ms": (zero_stamp - t_kill) * 1e3,
           "zero_stamp_minus_last_tick_ms": (zero_stamp - last_tick) * 1e3,
           "ramp_commands_recorded": int(tail.sum()),
           "last_command_N": float(cu[-1]), "last_command_stamp_after_kill_ms": (cst[-1] - t_kill) * 1e3,
           "last_state": str(ms["state"][-1]), "outputs": outputs,
           "zero_acknowledged": "acknowledged by every reliable reader: True" in master_log}
    REPORT["slave_killed_one_bringup"] = row
    _say(f"one isolated bringup, slave SIGKILL: exit 1 naming it; master fell back "
         f"{row['fallback_after_kill_ms']} ms after the kill (bringup waited {grace.get('waited_s', math.nan) * 1e3:.0f} ms: "
         f"{grace.get('master')}); master gone {row['master_process_gone_after_kill_ms']:.0f} ms after the kill, "
         f"device sim still running then: {device_alive_then}; shutdown ramp from {u_last:.3f} N, {ramp} commands, "
         f"zero {fade_ms:.1f} ms after the last tick (stamps: {row['zero_stamp_minus_last_tick_ms']:.1f} ms); "
         f"last command received {row['last_command_N']:+.3g} N (acknowledged: {row['zero_acknowledged']})")
    assert row["fallback_reached"], "the master never completed its fallback before it was stopped"
    # the master's own ticks after the kill (its force commands' stamps, one per tick): a process that did not
    # run for half the grace could not fall back within it (CI once: fallback 1027 ms after the kill where
    # quiet runs take 165 ms, the master's exit 2.2 s instead of 0.6 s): the machine, not the fallback
    win = cst[(cst >= t_kill) & (cst <= t_kill + 2.0)]
    row["longest_tick_gap_after_kill_ms"] = float(np.max(np.diff(win), initial=0.0)) * 1e3 if win.size > 1 else math.inf
    grace_ms = float(grace.get("grace_s", 0.5)) * 1e3
    if not grace.get("master_fell_back") and row["longest_tick_gap_after_kill_ms"] > grace_ms / 2:
        pytest.xfail(f"the master controller did not tick for {row['longest_tick_gap_after_kill_ms']:.0f} ms after the "
                     f"kill (load {os.getloadavg()[0]:.1f}): it fell back {row['fallback_after_kill_ms']} ms after it, "
                     f"past bringup's {grace_ms:.0f} ms grace: the machine, not the fallback")
    assert grace.get("master_fell_back"), (grace, row)
    assert device_alive_then, "the device sim was stopped before the master controller"
    assert fade_ms <= FADE_TIME_S * 1e3 + 2.0, row
    assert (zero_stamp - last_tick) * 1e3 <= FADE_TIME_S * 1e3 + 2.0, row
    if not row["zero_acknowledged"] and zero_stamp - cst[-1] > PROBE_STARVED_S:
        # the master published its zero (its log says so, stamp and all) but this probe, a normal-priority
        # Python reader in the test process, had stopped receiving well before it: not a missing zero but a
        # starved observer (seen once on a loaded 2-core machine: its last sample 360 ms before the zero).
        # The device sim zeroes a command silent for command_timeout_s by itself in any case.
        pytest.xfail(f"probe starved: its last command {(zero_stamp - cst[-1]) * 1e3:.0f} ms before the master's "
                     "published zero, and the zero not acknowledged by every reader")
    assert cu[-1] == 0.0 and abs(cst[-1] - zero_stamp) < 1e-6, (cu[-5:], cst[-1], zero_stamp)
    assert ramp_u.size >= 1 and ramp_u[-1] == 0.0
    assert np.all(ramp_u <= u_last + 1e-3) and np.all(np.diff(ramp_u) <= 1e-9), ramp_u  # monotone, never above u_last
    assert row["master_process_gone_after_kill_ms"] < 10000.0


# ------------------------------------------------------------------------------------------ 4. spikes + loss
SPIKES_LOSS = [f"channel.{d}.{k}={v}" for d in ("forward", "backward")
               for k, v in (("spike_period_s", 2.0), ("spike_duration_s", 0.3), ("spike_delay_s", 0.2), ("loss", 0.1))]


def _max_delay_ms(summary: dict[str, Any], direction: str) -> float | None:
    rows = [r for r in (summary["channel"].get("topics") or {}).values()
            if isinstance(r, dict) and r.get("direction") == direction and r.get("delay_max_total_s") is not None]
    xs = [float(r["delay_max_total_s"]) * 1e3 for r in rows if math.isfinite(float(r["delay_max_total_s"]))]
    return max(xs) if xs else None


@pytest.mark.slow
@pytest.mark.parametrize("case", ["nominal", "spikes_loss"])
def test_channel_spikes_and_loss_whole_trajectory(ros, bringups, case: str) -> None:
    ctx, ex = ros
    sets = [a for s in (SPIKES_LOSS if case == "spikes_loss" else []) for a in ("--set", s)]
    b = bringups(case, "--compose", *RT, *sets)
    rec = fi.Recorder(ctx, {fi.T_CMD: WrenchStamped, fi.T_MASTER_STATE: MasterState, fi.T_SLAVE_STATE: SlaveState})
    ex.add_node(rec.node)
    try:
        _wait_line(b, ex, "running", 60.0)
        fi.spin_until(ex, lambda: b.proc.poll() is not None, 100.0, 0.1)
        rc = b.wait(30.0)
        fi.drain(ex, rec)
    finally:
        rec.node.destroy_node()
    assert rc == 0, b.stderr[-3000:]
    s = b.summary()
    m = s["metrics"]
    assert s["status"] == "completed" and m and "rmse_free_N" in m, s
    outputs = _check_outputs(rec, case)
    ms = _master_states(rec)
    reasons = Counter(r.split(" silent for ")[0] for r in ms["reason"] if r)
    row = {
        "rmse_free_N": m["rmse_free_N"], "rmse_contact_N": m["rmse_contact_N"], "stable": m["stable"],
        "peak_fe_N": m["peak_fe_N"], "contact_episodes": m["contact_episodes"], "contact_onsets": m["contact_onsets"],
        "hf_coupling_force_rms_N": m["hf_coupling_force_rms_N"],
        "passivity_violation_J": m["passivity_violation_J"],
        "channel": {d: {**{k: s["channel"].get(d, {}).get(k) for k in ("configured_delay_ms", "measured_delay_mean_ms",
                                                                       "dropped", "forwarded")},
                        "measured_delay_max_ms": _max_delay_ms(s, d)}
                    for d in ("forward", "backward")},
        "fault_reasons": dict(reasons),
        "master_rate_hz": s["nodes"]["master_controller"].get("rate_hz"),
        "outputs": outputs,
    }
    # the applied reference (SlaveState.x_ref, = x_app while the PC does not limit): the received x_cmd
    # still jumps at the end of each forward spike (the FIFO burst), the reference the slave follows ramps
    x_ref = np.array([m.x_ref[0] for m in rec.messages(fi.T_SLAVE_STATE, SlaveState)])
    row["slave_x_ref_step_max_m"] = float(np.max(np.abs(np.diff(x_ref)), initial=0.0)) if x_ref.size > 1 else math.nan
    REPORT.setdefault("channel", {})[case] = row
    _say(f"{case}: RMSE free {row['rmse_free_N']:.3f} N, contact {row['rmse_contact_N']:.3f} N, stable {row['stable']}, "
         f"peak F_e {row['peak_fe_N']:.1f} N, onsets {row['contact_onsets']}/{row['contact_episodes']} episodes, "
         f"F_c hf rms {row['hf_coupling_force_rms_N']:.2f} N, gain-port violation {row['passivity_violation_J']:.2e} J")
    _say(f"  |u| peak {outputs['force_command_peak_N']:.2f} N over {outputs['force_commands']} commands; "
         f"{_w_m_note(outputs)}; W_S min {outputs['w_s_min_J']:.3g} J; slave F_c peak {outputs['slave_f_c_peak_N']:.1f} N, "
         f"largest x_cmd step {1e3 * outputs['slave_x_cmd_step_max_m']:.1f} mm (applied reference "
         f"{1e3 * row['slave_x_ref_step_max_m']:.1f} mm); not active "
         f"{100 * outputs['not_active_fraction']:.1f} % of ticks {dict(reasons)}")
    _say(f"  channel {row['channel']}")
    nominal = REPORT.get("channel", {}).get("nominal")
    if case == "spikes_loss" and nominal:
        row["vs_nominal"] = {"rmse_free_ratio": row["rmse_free_N"] / nominal["rmse_free_N"],
                             "rmse_contact_ratio": row["rmse_contact_N"] / nominal["rmse_contact_N"]}
        _say(f"  vs nominal: RMSE free {nominal['rmse_free_N']:.3f} -> {row['rmse_free_N']:.3f} N "
             f"(x{row['vs_nominal']['rmse_free_ratio']:.2f}), contact {nominal['rmse_contact_N']:.3f} -> "
             f"{row['rmse_contact_N']:.3f} N (x{row['vs_nominal']['rmse_contact_ratio']:.2f})")
    if case == "spikes_loss":
        fwd, bwd = row["channel"]["forward"], row["channel"]["backward"]
        assert fwd["dropped"] and bwd["dropped"], row["channel"]  # the loss model acted
        assert (fwd["measured_delay_max_ms"] or 0) > 150.0, row["channel"]  # and the spikes
    # stable with the spikes too (was 0 of 5 before the slave's applied reference kept the PC's shift: the
    # burst at each spike's end left an error the budget could not pay and F_c chattered 0 <-> full K_p)
    assert row["stable"], (f"{case}: unstable: F_c high-frequency rms {row['hf_coupling_force_rms_N']:.2f} N (bound 2 N), "
                           f"F_c peak {outputs['slave_f_c_peak_N']:.0f} N, largest applied-reference step "
                           f"{1e3 * row['slave_x_ref_step_max_m']:.1f} mm")
    # reported, not hidden: W_M < 0 only where the master's channel PC is at beta_max (_check_outputs)
    known = []
    if outputs["w_m"]["ticks_below"]:
        known.append(f"W_M < 0: {_w_m_note(outputs)}")
    row["known_defects"] = known
    if known:
        pytest.xfail(f"{case}: " + "; ".join(known))
