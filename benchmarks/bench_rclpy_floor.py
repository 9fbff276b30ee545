#!/usr/bin/env python3
"""The rclpy/Fast DDS floor of the lff graph's traffic: the composed layout with no control math.

Four nodes in one process on one EventsExecutor, with the topic structure of the real graph at 1 kHz:
the same timers (device sim, master, slave, channel delivery), the same publications per tick with the
real message types (canned serialized bytes, published through the rcl handle's ``publish_raw`` as the
nodes do) and the same raw subscriptions (the channel republishes each of its 7 relayed topics on arrival;
the other callbacks only keep the bytes). Nothing else runs in the callbacks, so what this measures is
what rclpy and DDS alone cost, and the best on-time fraction any Python node code could reach in the
default layout on this machine.

``python benchmarks/bench_rclpy_floor.py [--duration S] [--executor events|single]``. Prints per timer:
rate, period p50/p99/max, ticks later than 1.5 ms; the process CPU in cores; the issue-3 targets that
apply (>= 99.9 % on time, p99 period jitter <= 0.2 ms, <= 1.2 cores).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import time
from pathlib import Path
from typing import Any

import numpy as np

LATE_S = 1.5e-3


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=10.0, help="measured run time [s]")
    ap.add_argument("--executor", choices=("events", "single"), default="events")
    ap.add_argument("--json", type=Path, default=None, help="also write the worst timer's numbers here (bench_graph)")
    args = ap.parse_args()
    os.environ.setdefault("ROS_DOMAIN_ID", str(os.getpid() % 100 + 1))

    import rclpy
    from geometry_msgs.msg import Twist, WrenchStamped
    from lff_interfaces.msg import MasterState, OperatorTarget, PortEnergy, SlaveState
    from rclpy.context import Context
    from rclpy.serialization import serialize_message
    from rclpy.task import Future

    from lff_channel.params import DEFAULT_TOPICS
    from lff_common.qos import CONTROL_PUB_QOS, CONTROL_SUB_QOS, RELAY_SUB_QOS

    ctx = Context()
    rclpy.init(context=ctx)
    if args.executor == "events":
        from rclpy.experimental import EventsExecutor

        ex: Any = EventsExecutor(context=ctx)
    else:
        from rclpy.executors import SingleThreadedExecutor

        ex = SingleThreadedExecutor(context=ctx)

    types = {"twist": Twist, "wrench": WrenchStamped, "coupling_wrench": WrenchStamped, "energy": PortEnergy}
    canned = {t: serialize_message(t()) for t in (Twist, WrenchStamped, PortEnergy, MasterState, SlaveState, OperatorTarget)}
    ticks: dict[str, list[float]] = {}
    nodes = []
    keep: list[Any] = []

    def node(name: str) -> Any:
        n = rclpy.create_node(name, context=ctx)
        nodes.append(n)
        ex.add_node(n)
        return n

    def sink(_raw: bytes) -> None:
        keep.append(_raw) if len(keep) < 1 else None

    def make_timer(n: Any, name: str, pubs: list[tuple[Any, bytes]]) -> None:
        buf: list[float] = []
        ticks[name] = buf
        handles = [(p.handle, data) for p, data in pubs]
        pc = time.perf_counter

        def tick() -> None:
            buf.append(pc())
            for h, data in handles:
                h.publish_raw(data)

        n.create_timer(1e-3, tick)

    def pub(n: Any, mtype: Any, topic: str) -> tuple[Any, bytes]:
        return n.create_publisher(mtype, topic, CONTROL_PUB_QOS), canned[mtype]

    (fwd_in, fwd_out), (bwd_in, bwd_out) = DEFAULT_TOPICS["forward"], DEFAULT_TOPICS["backward"]
    kind = lambda topic: topic.rsplit("/", 1)[1]  # noqa: E731

    dev = node("master_device_sim")
    dev.create_subscription(WrenchStamped, "/lff/master/force_command", sink, CONTROL_SUB_QOS, raw=True)
    make_timer(dev, "master_device_sim", [pub(dev, WrenchStamped, "/lff/master/ft_wrench"),
                                          pub(dev, Twist, "/lff/master/device_twist"),
                                          pub(dev, OperatorTarget, "/lff/operator/target")])
    master = node("master_controller")
    for mtype, topic in ((WrenchStamped, "/lff/master/ft_wrench"), (Twist, "/lff/master/device_twist"),
                         (WrenchStamped, bwd_out[1]), (WrenchStamped, bwd_out[2]), (PortEnergy, bwd_out[3])):
        master.create_subscription(mtype, topic, sink, CONTROL_SUB_QOS, raw=True)
    make_timer(master, "master_controller", [pub(master, WrenchStamped, "/lff/master/force_command")]
               + [pub(master, types[kind(t)], t) for t in fwd_in] + [pub(master, MasterState, "/lff/master/state")])
    slave = node("slave")
    for t in fwd_out:
        slave.create_subscription(types[kind(t)], t, sink, CONTROL_SUB_QOS, raw=True)
    make_timer(slave, "slave", [pub(slave, types[kind(t)], t) for t in bwd_in] + [pub(slave, SlaveState, "/lff/slave/state")])
    chan = node("channel")
    for src, dst in list(zip(fwd_in, fwd_out)) + list(zip(bwd_in, bwd_out)):
        p = chan.create_publisher(types[kind(src)], dst, CONTROL_PUB_QOS)
        chan.create_subscription(types[kind(src)], src, lambda raw, h=p.handle: h.publish_raw(raw), RELAY_SUB_QOS, raw=True)
    make_timer(chan, "channel_delivery", [])

    spin = (lambda s: ex.spin_until_future_complete(Future(), timeout_sec=s)) if args.executor == "events" \
        else (lambda s: ex.spin_once(timeout_sec=s))
    t_end = time.monotonic() + 2.0
    while time.monotonic() < t_end:  # discovery and warm-up
        spin(0.05)
    for buf in ticks.values():
        buf.clear()
    cpu0, w0 = _cpu_s(), time.monotonic()
    t_end = w0 + args.duration
    while time.monotonic() < t_end:
        spin(0.05)
    cores = (_cpu_s() - cpu0) / (time.monotonic() - w0)
    for n in nodes:
        n.destroy_node()
    ex.shutdown()
    ctx.try_shutdown()

    print(f"rclpy floor: 4 nodes, one process, {args.executor} executor, {args.duration:.0f} s, "
          f"load average before {os.getloadavg()[0]:.2f}, {os.cpu_count()} cores")
    print(f"{'timer':20s} {'rate Hz':>8s} {'p50 ms':>7s} {'p99 ms':>7s} {'max ms':>7s} {'late %':>7s}")
    worst_late, worst_jit = 0.0, 0.0
    for name, buf in ticks.items():
        per = np.diff(np.asarray(buf))
        if per.size < 2:
            print(f"{name:20s} (no ticks)")
            continue
        late = float(np.mean(per > LATE_S))
        p99 = float(np.percentile(per, 99))
        worst_late, worst_jit = max(worst_late, late), max(worst_jit, abs(p99 - 1e-3))
        print(f"{name:20s} {per.size / per.sum():8.1f} {1e3 * np.median(per):7.3f} {1e3 * p99:7.3f} "
              f"{1e3 * per.max():7.2f} {100 * late:7.3f}")
    print(f"process CPU: {cores:.2f} cores")
    if args.json is not None:
        rates = [len(b) / max(1e-9, b[-1] - b[0]) for b in ticks.values() if len(b) > 2]
        args.json.write_text(json.dumps({"late_fraction": worst_late, "p99_jitter_ms": 1e3 * worst_jit,
                                         "rate_hz_min": min(rates) if rates else None, "cpu_cores": cores}))
    for label, ok, val in (("ticks on time >= 99.9 % (worst timer)", 1 - worst_late >= 0.999, f"{100 * (1 - worst_late):.3f} %"),
                           ("p99 period jitter <= 0.2 ms", worst_jit <= 0.2e-3, f"{1e3 * worst_jit:.3f} ms"),
                           ("<= 1.2 cores", cores <= 1.2, f"{cores:.2f} cores")):
        print(f"  [{'PASS' if ok else 'MISS'}] {label:40s} {val}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
