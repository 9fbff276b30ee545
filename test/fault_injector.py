"""Fault injection into the running lff graph (issue 6): what test/test_fault_injection.py uses, and a
small CLI to do the same by hand against a graph started with ``lff-bringup``.

Pieces (all rclpy; none of them creates its own executor except the CLI):

- :class:`FaultInjector` (a node): publishes malformed samples on the graph's input topics, interleaved
  with the real traffic: NaN, +-Inf, huge values, stamps seconds old, in the future or going backwards,
  a wrong ``frame_id``, truncated CDR bytes; on the master's inputs from the device
  (``/lff/master/ft_wrench``, ``/lff/master/device_twist``), the slave data the master receives
  (``/lff/master/from_slave/{wrench, coupling_wrench, energy}``) and the master data the slave receives
  (``/lff/slave/from_master/{twist, energy}``). It counts what it sent per kind; :data:`KINDS` says which
  validator of which node must reject each kind, and with which reason.
- :class:`FaultyDeviceSim`: the real ``master_device_sim`` with a switch on its outputs, for
  ``LFF_BRINGUP_NODE_CLASSES=master_device_sim=fault_injector:FaultyDeviceSim`` (``test/`` on
  ``PYTHONPATH``). ``LFF_FAULT_DEVICE="ft:off@2.0,ft:stale@2.15,ft:on@2.3"`` stops the F/T stream at
  trajectory time 2.0 s, publishes one withheld (by then 150 ms old) sample at 2.15 s and resumes at 2.3 s
  (``twist`` likewise). Every switch is logged with the stamp of the last sample that went out; the
  events are in ``stats()["fault_events"]`` (so in bringup's summary.json).
- :class:`Recorder`: raw subscriptions that keep (receive time, bytes) per topic, decoded after the run.
- :class:`Bringup`: ``python -m lff_bringup.bringup`` as a subprocess in its own session, stderr read by
  a thread, bounded waits, kill of its process tree and a /proc check that nothing is left.

CLI (against a running graph on the same ROS_DOMAIN_ID)::

    python test/fault_injector.py [--per-kind 10] [--rate 50] [--kinds ft_nan,twist_inf,...] [--list]

prints what was sent as JSON. See docs/safety_report.md.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
TEST_DIR = Path(__file__).resolve().parent

DEVICE_FAULT_ENV = "LFF_FAULT_DEVICE"
DEVICE_CLASS = "master_device_sim=fault_injector:FaultyDeviceSim"

T_FT = "/lff/master/ft_wrench"
T_TWIST = "/lff/master/device_twist"
T_CMD = "/lff/master/force_command"
T_MASTER_STATE = "/lff/master/state"
T_SLAVE_STATE = "/lff/slave/state"
T_FROM_SLAVE_WRENCH = "/lff/master/from_slave/wrench"
T_FROM_SLAVE_COUPLING = "/lff/master/from_slave/coupling_wrench"
T_FROM_SLAVE_ENERGY = "/lff/master/from_slave/energy"
T_FROM_MASTER_TWIST = "/lff/slave/from_master/twist"
T_FROM_MASTER_ENERGY = "/lff/slave/from_master/energy"
T_TARGET = "/lff/operator/target"

# frames the graph expects (config defaults)
FT_FRAME = "lff_handle_ft"
SLAVE_FRAME = "lff_slave"
MASTER_FRAME = "lff_master"


# --------------------------------------------------------------------------------------------- kinds
@dataclass(frozen=True)
class Kind:
    """One kind of malformed sample: where it goes and what must reject it.

    topic: where it is published; node/input: the validator that must count it (``stats()["rejected_by_input"]
    [input]`` of ``node``); reason: the reason it must be counted under; what: a description.
    """

    name: str
    topic: str
    node: str
    input: str
    reason: str
    what: str


KINDS: dict[str, Kind] = {
    k.name: k
    for k in (
        # handle F/T (WrenchStamped, frame lff_handle_ft, ft.max_abs 1000 N, safety.max_age_s 50 ms)
        Kind("ft_nan", T_FT, "master_controller", "ft", "non_finite", "F_h = NaN"),
        Kind("ft_pinf", T_FT, "master_controller", "ft", "non_finite", "F_h = +Inf"),
        Kind("ft_ninf", T_FT, "master_controller", "ft", "non_finite", "F_h = -Inf"),
        Kind("ft_huge", T_FT, "master_controller", "ft", "limit", "F_h = 1e9 N"),
        Kind("ft_huge_neg", T_FT, "master_controller", "ft", "limit", "F_h = -1e9 N"),
        # a stamp seconds old is also older than the last accepted sample of a live stream: 'backwards'
        Kind("ft_old", T_FT, "master_controller", "ft", "backwards", "stamp 5 s in the past"),
        Kind("ft_future", T_FT, "master_controller", "ft", "future", "stamp 2 s in the future"),
        Kind("ft_backwards", T_FT, "master_controller", "ft", "backwards", "stamp 30 ms behind the live stream"),
        Kind("ft_frame", T_FT, "master_controller", "ft", "frame", "frame_id 'world'"),
        Kind("ft_truncated", T_FT, "master_controller", "ft", "malformed", "CDR bytes cut short"),
        # device twist (Twist, no header; safety.max_velocity 5 m/s)
        Kind("twist_nan", T_TWIST, "master_controller", "twist", "non_finite", "V_m = NaN"),
        Kind("twist_pinf", T_TWIST, "master_controller", "twist", "non_finite", "V_m = +Inf"),
        Kind("twist_ninf", T_TWIST, "master_controller", "twist", "non_finite", "V_m = -Inf"),
        Kind("twist_huge", T_TWIST, "master_controller", "twist", "limit", "V_m = 1e9 m/s"),
        Kind("twist_truncated", T_TWIST, "master_controller", "twist", "malformed", "CDR bytes cut short"),
        # slave data received by the master (frame lff_slave, safety.max_slave_force 1000 N)
        Kind("fe_nan", T_FROM_SLAVE_WRENCH, "master_controller", "slave_wrench", "non_finite", "F_e = NaN"),
        Kind("fe_inf", T_FROM_SLAVE_WRENCH, "master_controller", "slave_wrench", "non_finite", "F_e = +Inf"),
        Kind("fe_huge", T_FROM_SLAVE_WRENCH, "master_controller", "slave_wrench", "limit", "F_e = 1e9 N"),
        Kind("fe_frame", T_FROM_SLAVE_WRENCH, "master_controller", "slave_wrench", "frame", "frame_id 'lff_master'"),
        Kind("fc_nan", T_FROM_SLAVE_COUPLING, "master_controller", "slave_coupling", "non_finite", "F_c = NaN"),
        Kind("fc_huge", T_FROM_SLAVE_COUPLING, "master_controller", "slave_coupling", "limit", "F_c = -1e9 N"),
        Kind("es_nan", T_FROM_SLAVE_ENERGY, "master_controller", "slave_energy", "non_finite", "E_in^S = NaN"),
        Kind("es_negative", T_FROM_SLAVE_ENERGY, "master_controller", "slave_energy", "negative", "E_in^S = -5 J"),
        Kind("es_huge", T_FROM_SLAVE_ENERGY, "master_controller", "slave_energy", "implausible", "E_in^S = 1e9 J"),
        # well-formed (live energy, position and stamp) but seq 1e9 ahead: beyond the plausible jump
        Kind("es_seq", T_FROM_SLAVE_ENERGY, "master_controller", "slave_energy", "seq", "seq 1e9 ahead, else valid"),
        # master data received by the slave (frame lff_master; safety.max_velocity 5 m/s, max_position 10 m)
        Kind("vcmd_nan", T_FROM_MASTER_TWIST, "slave", "master_twist", "non_finite", "v_cmd = NaN"),
        Kind("vcmd_huge", T_FROM_MASTER_TWIST, "slave", "master_twist", "limit", "v_cmd = 1e9 m/s"),
        Kind("em_nan", T_FROM_MASTER_ENERGY, "slave", "master_energy", "non_finite", "E_in^M = NaN"),
        Kind("em_negative", T_FROM_MASTER_ENERGY, "slave", "master_energy", "negative", "E_in^M = -5 J"),
        Kind("em_huge", T_FROM_MASTER_ENERGY, "slave", "master_energy", "implausible", "E_in^M = 1e9 J"),
        Kind("xcmd_huge", T_FROM_MASTER_ENERGY, "slave", "master_position", "limit", "x_cmd = 1e9 m"),
        Kind("em_seq", T_FROM_MASTER_ENERGY, "slave", "master_energy", "seq", "seq 1e9 ahead, else valid"),
    )
}

SEQ_AHEAD = 1000
SEQ_BOGUS = 10**9  # the *_seq kinds: far beyond any plausible jump (lff_common.safety.SeqWindow)
FUTURE_S = 0.3

FT_KINDS = [k for k in KINDS if KINDS[k].input in ("ft", "twist")]
SLAVE_PATH_KINDS = [k for k in KINDS if KINDS[k].input.startswith("slave_")]
FORWARD_KINDS = [k for k in KINDS if KINDS[k].node == "slave"]


def _now_ns() -> int:
    return time.time_ns()


def _split(ns: int) -> tuple[int, int]:
    return divmod(int(ns), 1_000_000_000)


# --------------------------------------------------------------------------------------------- injector
class FaultInjector:
    """A node that publishes the :data:`KINDS` of malformed samples, one every ``1/rate_hz`` s, cycling
    through ``kinds`` ``per_kind`` times each, interleaved with the real traffic on the same topics.

    It listens to the real streams it imitates (F/T, the slave data the master receives, the master data
    the slave receives) to stamp its samples like them (``backwards``: behind the live stream) and to give
    energy packets a ``seq`` the receiver does not drop as out of order (the newest seen + :data:`SEQ_AHEAD`)."""

    def __init__(self, context: Any, kinds: Sequence[str], per_kind: int, rate_hz: float = 50.0,
                 node_name: str = "lff_fault_injector") -> None:
        from geometry_msgs.msg import Twist, WrenchStamped
        from rclpy.node import Node

        from lff_common.msg_convert import PortEnergyPacker, TwistPacker, WrenchStampedPacker
        from lff_common.qos import CONTROL_PUB_QOS, CONTROL_SUB_QOS
        from lff_interfaces.msg import PortEnergy

        unknown = [k for k in kinds if k not in KINDS]
        if unknown:
            raise ValueError(f"unknown kinds {unknown}; known: {', '.join(KINDS)}")
        self.node = Node(node_name, context=context, start_parameter_services=False)
        self.kinds = list(kinds)
        self.per_kind = int(per_kind)
        self.sent: Counter[str] = Counter()
        self.log: list[tuple[int, str]] = []  # (wall ns, kind)
        self.skipped: Counter[str] = Counter()  # a kind that needed a live stream not seen yet
        types = {T_FT: WrenchStamped, T_TWIST: Twist, T_FROM_SLAVE_WRENCH: WrenchStamped,
                 T_FROM_SLAVE_COUPLING: WrenchStamped, T_FROM_SLAVE_ENERGY: PortEnergy,
                 T_FROM_MASTER_TWIST: Twist, T_FROM_MASTER_ENERGY: PortEnergy}
        needed = {KINDS[k].topic for k in self.kinds}
        self.pubs = {t: self.node.create_publisher(types[t], t, CONTROL_PUB_QOS) for t in sorted(needed)}
        self._pack = {
            "ft": WrenchStampedPacker(FT_FRAME), "world": WrenchStampedPacker("world"),
            "slave": WrenchStampedPacker(SLAVE_FRAME), "master_frame": WrenchStampedPacker(MASTER_FRAME),
            "twist": TwistPacker(), "es": PortEnergyPacker(SLAVE_FRAME, 1), "em": PortEnergyPacker(MASTER_FRAME, 1),
        }
        # the live streams (newest stamp / seq / energy seen)
        self.live: dict[str, dict[str, Any]] = {}
        from lff_common.msg_convert import parse_port_energy, parse_wrench_stamped

        def plausible(x: Sequence[float], bound: float) -> bool:
            return bool(x) and all(math.isfinite(v) and 0.0 <= abs(v) <= bound for v in x)

        def watch(topic: str, cls: Any, energy: bool) -> None:
            # only real-looking samples count (our own malformed ones come back on the same topic)
            def cb(data: bytes) -> None:
                try:
                    if energy:
                        stamp, frame, seq, e_in, _o, x = parse_port_energy(data)
                        prev = self.live.get(topic)
                        if prev is not None:
                            prev["seq"] = max(prev["seq"], seq)
                        if frame in (SLAVE_FRAME, MASTER_FRAME) and plausible(e_in, 1e6) and min(e_in) >= 0.0 \
                                and plausible(x, 10.0) and abs(time.time() - stamp) < 1.0:
                            seq_max = max(seq, prev["seq"]) if prev is not None else seq
                            self.live[topic] = {"stamp": stamp, "seq": seq_max, "e_in": e_in, "x": x}
                    else:
                        stamp, frame, f = parse_wrench_stamped(data, 1)
                        prev = self.live.get(topic)
                        if frame == FT_FRAME and plausible(f, 1000.0) and abs(time.time() - stamp) < 0.05 \
                                and (prev is None or stamp > prev["stamp"]):
                            self.live[topic] = {"stamp": stamp, "f": f}
                except Exception:  # noqa: BLE001  (truncated samples of our own)
                    pass
            self.node.create_subscription(cls, topic, cb, CONTROL_SUB_QOS, raw=True)

        if T_FT in needed:
            watch(T_FT, WrenchStamped, False)
        if T_FROM_SLAVE_ENERGY in needed:
            watch(T_FROM_SLAVE_ENERGY, PortEnergy, True)
        if T_FROM_MASTER_ENERGY in needed:
            watch(T_FROM_MASTER_ENERGY, PortEnergy, True)
        self._plan = [k for _ in range(self.per_kind) for k in self.kinds]
        self._i = 0
        self._timer = None
        self._rate_hz = float(rate_hz)

    # ------------------------------------------------------------------ API
    @property
    def done(self) -> bool:
        return self._i >= len(self._plan)

    @property
    def total(self) -> int:
        return sum(self.sent.values())

    def matched(self) -> bool:
        return all(p.get_subscription_count() > 0 for p in self.pubs.values())

    def start(self) -> None:
        if self._timer is None:
            self._timer = self.node.create_timer(1.0 / self._rate_hz, self._on_timer)

    def stop(self) -> None:
        if self._timer is not None:
            self._timer.cancel()

    def again(self, per_kind: int | None = None) -> None:
        """Queue another round (``per_kind`` of each kind) and go on publishing."""
        self._plan += [k for _ in range(per_kind or self.per_kind) for k in self.kinds]
        if self._timer is not None:
            self._timer.reset()
        else:
            self.start()

    def destroy(self) -> None:
        self.stop()
        self.node.destroy_node()

    def expected(self) -> dict[tuple[str, str, str], int]:
        """{(node, input, reason): number sent} for what was sent so far."""
        out: Counter[tuple[str, str, str]] = Counter()
        for name, n in self.sent.items():
            k = KINDS[name]
            out[(k.node, k.input, k.reason)] += n
        return dict(out)

    # ------------------------------------------------------------------ publishing
    def _on_timer(self) -> None:
        # retry a kind that needs a live stream until it is seen (bounded by the caller's wait)
        if self.done:
            self.stop()
            return
        name = self._plan[self._i]
        data = self.build(name)
        if data is None:
            self.skipped[name] += 1
            return
        self.pubs[KINDS[name].topic].publish(data)
        self.sent[name] += 1
        self.log.append((_now_ns(), name))
        self._i += 1

    def build(self, name: str) -> bytes | None:
        """Serialized bytes of one malformed sample of kind ``name`` (None: a live stream it imitates has
        not been seen yet)."""
        now = _now_ns()
        sec, nsec = _split(now)
        p = self._pack
        nan, inf = math.nan, math.inf
        live_ft = self.live.get(T_FT)
        good_f = float(live_ft["f"][0]) if live_ft else 0.0
        if name == "ft_nan":
            return p["ft"].pack(sec, nsec, [nan])
        if name == "ft_pinf":
            return p["ft"].pack(sec, nsec, [inf])
        if name == "ft_ninf":
            return p["ft"].pack(sec, nsec, [-inf])
        if name == "ft_huge":
            return p["ft"].pack(sec, nsec, [1e9])
        if name == "ft_huge_neg":
            return p["ft"].pack(sec, nsec, [-1e9])
        if name == "ft_old":
            return p["ft"].pack(*_split(now - 5_000_000_000), [good_f])
        if name == "ft_future":
            return p["ft"].pack(*_split(now + 2_000_000_000), [good_f])
        if name == "ft_backwards":
            if live_ft is None:
                return None
            return p["ft"].pack(*_split(int(live_ft["stamp"] * 1e9) - 30_000_000), [good_f])
        if name == "ft_frame":
            return p["world"].pack(sec, nsec, [good_f])
        if name == "ft_truncated":
            return p["ft"].pack(sec, nsec, [good_f])[:-20]
        if name == "twist_nan":
            return p["twist"].pack([nan])
        if name == "twist_pinf":
            return p["twist"].pack([inf])
        if name == "twist_ninf":
            return p["twist"].pack([-inf])
        if name == "twist_huge":
            return p["twist"].pack([1e9])
        if name == "twist_truncated":
            return p["twist"].pack([0.0])[:-12]
        if name == "fe_nan":
            return p["slave"].pack(sec, nsec, [nan])
        if name == "fe_inf":
            return p["slave"].pack(sec, nsec, [inf])
        if name == "fe_huge":
            return p["slave"].pack(sec, nsec, [1e9])
        if name == "fe_frame":
            return p["master_frame"].pack(sec, nsec, [1.0])
        if name == "fc_nan":
            return p["slave"].pack(sec, nsec, [nan])
        if name == "fc_huge":
            return p["slave"].pack(sec, nsec, [-1e9])
        if name.startswith("es_") or name.startswith("em_") or name == "xcmd_huge":
            topic = T_FROM_SLAVE_ENERGY if name.startswith("es_") else T_FROM_MASTER_ENERGY
            live = self.live.get(topic)
            if live is None:
                return None
            packer = p["es"] if name.startswith("es_") else p["em"]
            e_good = float(live["e_in"][0]) if live["e_in"] else 0.0
            x_good = float(live["x"][0]) if live["x"] else 0.0
            # well ahead of the receiver, so it is checked and not dropped as out of order even when this
            # process runs late behind the (real-time) graph; a rejected packet does not move the receiver's seq
            if name.endswith("_seq"):  # everything valid but the seq; stamped now (ahead of the delayed live stream)
                return packer.pack(sec, nsec, int(live["seq"]) + SEQ_BOGUS, [e_good], [0.0], [x_good])
            seq = int(live["seq"]) + SEQ_AHEAD
            energy = {"nan": nan, "negative": -5.0, "huge": 1e9}[name.split("_", 1)[1]] if name != "xcmd_huge" else e_good
            x = 1e9 if name == "xcmd_huge" else x_good
            if name.endswith("_nan"):  # the value check comes first: stamped now, like a fresh packet
                return packer.pack(sec, nsec, seq, [energy], [0.0], [x])
            # rejected after the stamp checks (negative, implausible, x_cmd): stamped ahead by FUTURE_S (inside
            # the 1 s max age), so the reason is the value however late this process runs, and the receiver's
            # stamp reference must not move to it (the live stream, behind, would be rejected as backwards)
            return packer.pack(*_split(now + int(FUTURE_S * 1e9)), seq, [energy], [0.0], [x])
        if name in ("vcmd_nan", "vcmd_huge"):
            return p["twist"].pack([nan if name == "vcmd_nan" else 1e9])
        raise ValueError(name)


# --------------------------------------------------------------------------------------------- device double
def parse_schedule(text: str) -> list[tuple[float, str, str]]:
    """``"ft:off@2.0,ft:on@2.3"`` -> [(2.0, "ft", "off"), (2.3, "ft", "on")] sorted by time."""
    out = []
    for item in filter(None, (s.strip() for s in text.replace(";", ",").split(","))):
        what, _, at = item.partition("@")
        stream, _, action = what.partition(":")
        if stream not in ("ft", "twist") or action not in ("off", "on", "stale") or not at:
            raise ValueError(f"{DEVICE_FAULT_ENV}: bad item {item!r} (STREAM:off|on|stale@T_TRAJ_S, STREAM ft|twist)")
        out.append((float(at), stream, action))
    return sorted(out)


def _device_base() -> type:
    from lff_master.master_device_sim_node import MasterDeviceSimNode

    return MasterDeviceSimNode


class _GatedHandle:
    """The gate's stand-in for the publisher's rcl handle: nodes that publish bytes through
    ``publisher.handle.publish_raw`` (lff_common.node_support.raw_publish) go through the gate too."""

    def __init__(self, gate: "_Gate", handle: Any) -> None:
        self._gate = gate
        self._handle = handle

    def publish_raw(self, data: bytes) -> None:
        self._gate.publish(data)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._handle, name)


class _Gate:
    """Stands in for one publisher of the device sim: passes, withholds or (stale) releases samples."""

    def __init__(self, owner: Any, stream: str, pub: Any) -> None:
        self._owner = owner
        self.stream = stream
        self.pub = pub
        self.open = True
        self.last_data: bytes | None = None
        self.last_ns = 0
        self.withheld: bytes | None = None
        self.dropped = 0
        self.calls = 0
        self.first_after_open = False
        self._raw = getattr(pub.handle, "publish_raw", None) or pub.publish

    def __getattr__(self, name: str) -> Any:
        return getattr(self.pub, name)

    @property
    def handle(self) -> Any:
        return _GatedHandle(self, self.pub.handle)

    def publish(self, data: Any) -> None:
        self.calls += 1
        self._owner._fault_due()
        if not self.open:
            self.dropped += 1
            if self.withheld is None:
                self.withheld = data
            return
        if isinstance(data, bytes | bytearray):
            self._raw(data)
        else:
            self.pub.publish(data)
        self.last_data = data
        self.last_ns = _now_ns()
        if self.first_after_open:
            self.first_after_open = False
            self._owner._fault_note(self.stream, "first_after_on", stamp_ns=self.stamp_ns(data))

    def stamp_ns(self, data: Any) -> int:
        if self.stream != "ft" or not isinstance(data, bytes | bytearray):
            return self.last_ns
        from lff_common.msg_convert import parse_wrench_stamped

        stamp, _frame, _f = parse_wrench_stamped(bytes(data), 1)
        return int(round(stamp * 1e9))


def _make_faulty_device() -> type:
    base = _device_base()

    class FaultyDeviceSim(base):  # type: ignore[misc, valid-type]
        """``master_device_sim`` whose F/T and twist outputs follow the ``LFF_FAULT_DEVICE`` schedule
        (trajectory time, see :func:`parse_schedule`)."""

        def __init__(self, **kwargs: Any) -> None:
            self._gates: dict[str, _Gate] = {}
            self._schedule = parse_schedule(os.environ.get(DEVICE_FAULT_ENV, ""))
            self._sched_i = 0
            self.fault_events: list[dict[str, Any]] = []
            super().__init__(**kwargs)
            missing = {"ft", "twist"} - set(self._gates)
            if missing:
                raise RuntimeError(f"FaultyDeviceSim: no publisher seen for {missing}")
            self.get_logger().info(f"fault schedule: {self._schedule}")

        def create_publisher(self, msg_type: Any, topic: str, *args: Any, **kwargs: Any) -> Any:
            pub = super().create_publisher(msg_type, topic, *args, **kwargs)
            stream = {T_FT: "ft", T_TWIST: "twist"}.get(topic)
            if stream is None:
                return pub
            gate = _Gate(self, stream, pub)
            self._gates[stream] = gate
            return gate

        def _fault_note(self, stream: str, action: str, **extra: Any) -> None:
            ev = {"stream": stream, "action": action, "t_traj": self.trajectory_time_s, "wall_ns": _now_ns(), **extra}
            self.fault_events.append(ev)

        def _fault_due(self) -> None:
            if not self.started:
                return
            t = self.trajectory_time_s
            while self._sched_i < len(self._schedule) and self._schedule[self._sched_i][0] <= t:
                _at, stream, action = self._schedule[self._sched_i]
                self._sched_i += 1
                gate = self._gates[stream]
                if action == "off" and gate.open:
                    gate.open = False
                    gate.withheld = None
                    last = gate.stamp_ns(gate.last_data) if gate.last_data is not None else 0
                    self._fault_note(stream, "off", last_stamp_ns=last)
                    self.get_logger().warning(f"fault injection: {stream} stopped at t_traj {t:.3f} s")
                elif action == "on" and not gate.open:
                    gate.open = True
                    gate.first_after_open = True
                    self._fault_note(stream, "on")
                    self.get_logger().info(f"fault injection: {stream} resumed at t_traj {t:.3f} s")
                elif action == "stale" and not gate.open and gate.withheld is not None:
                    data, gate.withheld = gate.withheld, None
                    gate.pub.publish(data)  # bytes (the device sim serialises its samples itself)
                    self._fault_note(stream, "stale", stamp_ns=gate.stamp_ns(data))

        def stats(self) -> dict[str, Any]:
            d = super().stats()
            d["fault_events"] = list(self.fault_events)
            d["fault_dropped"] = {k: g.dropped for k, g in self._gates.items()}
            # 0 while the device sim published: it no longer sends through the publisher it created
            d["fault_gate_calls"] = {k: g.calls for k, g in self._gates.items()}
            return d

    return FaultyDeviceSim


def __getattr__(name: str) -> Any:  # the class is built on first use: importing this module needs no rclpy
    if name == "FaultyDeviceSim":
        cls = _make_faulty_device()
        globals()[name] = cls
        return cls
    raise AttributeError(name)


# --------------------------------------------------------------------------------------------- recorder
class Recorder:
    """Raw, reliable, deep subscriptions: every message of each topic with its receive time (wall ns)."""

    def __init__(self, context: Any, topics: dict[str, Any], node_name: str = "lff_fault_recorder") -> None:
        from rclpy.node import Node

        from lff_common.qos import RECORDER_SUB_QOS

        self.node = Node(node_name, context=context, start_parameter_services=False)
        self.data: dict[str, list[tuple[int, bytes]]] = {t: [] for t in topics}
        for topic, cls in topics.items():
            buf = self.data[topic]
            self.node.create_subscription(cls, topic, lambda b, buf=buf: buf.append((time.time_ns(), b)),
                                          RECORDER_SUB_QOS, raw=True)

    def count(self, topic: str) -> int:
        return len(self.data[topic])

    def messages(self, topic: str, cls: Any) -> list[Any]:
        from rclpy.serialization import deserialize_message

        return [deserialize_message(b, cls) for _t, b in self.data[topic]]

    def wrench_series(self, topic: str) -> tuple[Any, Any, Any]:
        """(receive time [s], stamp [s], force.x) arrays of a WrenchStamped topic."""
        import numpy as np

        from lff_common.msg_convert import parse_wrench_stamped

        rx, st, fx = [], [], []
        for t, b in self.data[topic]:
            try:
                stamp, _frame, f = parse_wrench_stamped(b, 1)
            except ValueError:
                continue
            rx.append(t * 1e-9)
            st.append(stamp)
            fx.append(f[0])
        return np.array(rx), np.array(st), np.array(fx)

    def destroy(self) -> None:
        self.node.destroy_node()


def spin_for(executor: Any, seconds: float) -> None:
    """Let the EventsExecutor run ``seconds`` (its C++ loop; no Python per event)."""
    from rclpy.task import Future

    executor.spin_until_future_complete(Future(), timeout_sec=max(seconds, 0.0))


def drain(executor: Any, rec: "Recorder", quiet_s: float = 0.5, timeout_s: float = 15.0) -> None:
    """Spin until no message arrived for ``quiet_s`` (the reliable readers' queues are empty; this
    process may run well behind a real-time graph), bounded by ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    last, t_last = -1, time.monotonic()
    while time.monotonic() < deadline:
        n = sum(len(v) for v in rec.data.values())
        if n != last:
            last, t_last = n, time.monotonic()
        elif time.monotonic() - t_last >= quiet_s:
            return
        spin_for(executor, 0.05)


def spin_until(executor: Any, cond: Callable[[], bool], timeout_s: float, step_s: float = 0.02) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        spin_for(executor, step_s)
    return cond()


# --------------------------------------------------------------------------------------------- bringup
def domain_busy(domain: int, wait_s: float = 1.5) -> list[str]:
    """Names of the nodes seen on ``domain`` within ``wait_s`` (a private Context; empty: nobody there)."""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    try:
        node = Node(f"lff_domain_probe_{os.getpid()}", context=ctx, start_parameter_services=False)
        time.sleep(wait_s)  # DDS discovery runs in its own threads
        names = [n for n, _ns in node.get_node_names_and_namespaces() if n != node.get_name()]
        node.destroy_node()
        return names
    finally:
        rclpy.try_shutdown(context=ctx)


def domain_id(avoid: Iterable[int] = (*range(55, 61), *range(91, 98)), probe: bool = True) -> int:
    """The runner's ROS_DOMAIN_ID if set; else one derived from the pid (1..101, not in ``avoid``) on which
    no other node is seen (other test runs on this machine pick theirs from their pid too)."""
    env = os.environ.get("ROS_DOMAIN_ID", "")
    if env.isdigit() and 1 <= int(env) <= 101:
        return int(env)
    avoid = set(avoid)
    free = [d for d in range(1, 102) if d not in avoid]
    start = (os.getpid() * 7919) % len(free)
    for k in range(8 if probe else 1):
        d = free[(start + 13 * k) % len(free)]
        if not probe or not domain_busy(d):
            return d
    return free[start]


def graph_env(domain: int, **extra: str) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain)
    env["PYTHONUNBUFFERED"] = "1"
    paths = [str(TEST_DIR), str(REPO / "src")] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    env["PYTHONPATH"] = os.pathsep.join(dict.fromkeys(paths))
    for k in ("LFF_BRINGUP_INJECT_FAULT", "LFF_BRINGUP_NODE_CLASSES", DEVICE_FAULT_ENV):
        env.pop(k, None)
    env.update(extra)
    return env


class Bringup:
    """One ``lff-bringup`` subprocess in its own session; stderr lines collected by a thread."""

    def __init__(self, args: Sequence[str], workdir: Path, domain: int, **env: str) -> None:
        workdir.mkdir(parents=True, exist_ok=True)
        self.summary_path = workdir / "summary.json"
        cmd = [sys.executable, "-m", "lff_bringup.bringup", "--summary", str(self.summary_path), "--quiet", *args]
        self.cmd = cmd
        self.proc = subprocess.Popen(cmd, env=graph_env(domain, **env), cwd=workdir, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.PIPE, text=True, start_new_session=True)
        self.lines: list[str] = []
        self.seen: set[int] = set()
        self.groups: set[int] = {self.proc.pid}
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.lines.append(line.rstrip("\n"))

    @property
    def stderr(self) -> str:
        return "\n".join(self.lines)

    def has_line(self, text: str) -> bool:
        return any(text in line for line in self.lines)

    def snapshot(self) -> list[int]:
        from lff_bringup.bringup.supervisor import descendants

        pids = descendants(self.proc.pid)
        for pid in pids:
            self.seen.add(pid)
            try:
                self.groups.add(os.getpgid(pid))
            except ProcessLookupError:
                pass
        return pids

    def child_pid(self, node: str) -> int:
        """Pid of the isolate-mode child process running ``node``."""
        for pid in self.snapshot():
            try:
                cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            if b"lff_bringup.bringup.graph" in cmd and b"run" in cmd:
                i = cmd.index(b"run")
                if i + 1 < len(cmd) and node.encode() in cmd[i + 1].split(b","):
                    return pid
        raise AssertionError(f"no process for {node} among {self.snapshot()}")

    def wait(self, timeout_s: float) -> int:
        try:
            rc = self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.kill()
            raise AssertionError(f"bringup did not exit within {timeout_s} s\n{self.stderr[-3000:]}") from None
        self._t.join(timeout=5.0)
        return rc

    def interrupt(self) -> None:
        if self.proc.poll() is None:
            self.snapshot()
            self.proc.send_signal(signal.SIGINT)

    def kill(self) -> None:
        for pid in self.snapshot():
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.proc.wait(timeout=10.0)

    def leftovers(self, settle_s: float = 3.0) -> list[int]:
        """Processes of this run still alive after ``settle_s`` (descendants seen, members of their groups)."""
        from lff_bringup.bringup.supervisor import group_members

        def alive() -> list[int]:
            out = [p for p in self.seen if _alive(p)]
            for g in self.groups:
                out += group_members(g)
            return sorted(set(out))

        deadline = time.monotonic() + settle_s
        left = alive()
        while left and time.monotonic() < deadline:
            time.sleep(0.05)
            left = alive()
        return left

    def summary(self) -> dict[str, Any]:
        return json.loads(self.summary_path.read_text())


def _alive(pid: int) -> bool:
    try:
        st = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return st != "Z"


# --------------------------------------------------------------------------------------------- CLI
def main(argv: Sequence[str] | None = None) -> int:
    import argparse

    p = argparse.ArgumentParser(description="inject malformed samples into a running lff graph")
    p.add_argument("--kinds", default=",".join(KINDS), help="comma list (default: all)")
    p.add_argument("--per-kind", type=int, default=10)
    p.add_argument("--rate", type=float, default=50.0, help="samples per second")
    p.add_argument("--timeout", type=float, default=60.0)
    p.add_argument("--list", action="store_true", help="list the kinds and exit")
    a = p.parse_args(argv)
    if a.list:
        for k in KINDS.values():
            print(f"{k.name:16s} {k.topic:38s} -> {k.node}.{k.input} [{k.reason}]: {k.what}")
        return 0
    import rclpy
    from rclpy.context import Context
    from rclpy.experimental import EventsExecutor

    ctx = Context()
    rclpy.init(context=ctx)
    ex = EventsExecutor(context=ctx)
    inj = FaultInjector(ctx, [k for k in a.kinds.split(",") if k], a.per_kind, a.rate)
    ex.add_node(inj.node)
    try:
        if not spin_until(ex, inj.matched, 30.0):
            print("no subscriber on " + ", ".join(t for t, pub in inj.pubs.items() if pub.get_subscription_count() == 0),
                  file=sys.stderr)
            return 3
        # the writer sees the reader before the reader has matched the writer: samples sent at once can be lost
        spin_for(ex, 1.0)
        inj.start()
        spin_until(ex, lambda: inj.done, a.timeout)
        print(json.dumps({"sent": dict(inj.sent), "skipped": dict(inj.skipped),
                          "expected": {".".join(k): v for k, v in inj.expected().items()}}, indent=1))
        return 0 if inj.done else 1
    finally:
        ex.shutdown()
        inj.destroy()
        rclpy.try_shutdown(context=ctx)


if __name__ == "__main__":
    sys.exit(main())
