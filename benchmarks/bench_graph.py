#!/usr/bin/env python3
"""The live sim graph at 1 kHz in several layouts: per node control-tick period p50/p99/max, fraction of
ticks later than 1.5 ms, CPU % of one core; end to end F/T sample -> force command latency, channel delay
error, lost messages; checked against the targets of issue 3 for the default layout.

Run: ``make bench`` (all benchmarks) or ``.venv/bin/python benchmarks/bench_graph.py [--duration 15]
[--layouts compose,compose-nort,compose+record,compose+dds-record,main-job,main-job-nort,isolate,split,single,
compose+rt,split+rt]`` [--no-probe] [--no-floor]``. Issue 15's check: ``--no-probe --layouts
compose,main-job,main-job-norecord,compose-nort,main-job-nort,compose+dds-record`` prints the late fractions as ratios to the rclpy floor measured first in the same run. Results also go to results/bench/bench_graph.json.

How each number is measured (docs/bringup.md, "Benchmark"):
- tick periods, late fraction, rate: each node's own ``stats()`` (perf_counter at the start of every tick),
  collected by bringup into its summary.json;
- CPU: user+system time of each process over the run phase (after matching) / wall time; in the composed
  layouts one process holds every node, so only the total is separable;
- F/T -> force command latency: a probe node in this benchmark process subscribes the handle F/T wrench
  and the force command; for each F/T sample (header stamp = its publish time at the device sim) the
  first force command stamped after the probe received that sample is the one computed from it; latency =
  that command's arrival at the probe - the F/T stamp (device -> controller -> device, as the device sees
  it; it includes the wait for the controller's next tick, 0..1 ms);
- channel delay error: the probe subscribes an input and the relayed output of each direction
  (WrenchStamped, same header stamp on both sides): applied delay = arrival(out) - arrival(in), error =
  applied - configured (so it includes the two DDS hops to the probe, which cancel to first order);
- lost: messages the probe saw on a channel input (reliable reader) that never came out of the channel
  (the last 100 ms excluded), plus the channel's received - forwarded - dropped-on-purpose counters.
The probe costs CPU in this process (~10 % of a core at 4 x 1 kHz); it is the same for every layout.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]

# lff-bringup's default --rt-priority is auto: SCHED_FIFO 50 for the control threads where permitted (root
# here), else normal scheduling; the "-nort" layouts force normal scheduling for comparison.
LAYOUTS = {
    "compose": ["--compose", "--executor", "events"],
    "compose-nort": ["--compose", "--executor", "events", "--rt-priority", "0"],
    "compose+record": ["--compose", "--executor", "events", "--record", "{record}"],
    "compose+dds-record": ["--compose", "--executor", "events", "--record", "{record}", "--recorder", "process"],
    "main-job": ["--record", "{record}"],  # what `make run` runs (its --duration aside), recorder and metrics included
    "main-job-nort": ["--record", "{record}", "--rt-priority", "0"],
    "main-job-norecord": [],  # the main job without --record: what recording adds is measured against this
    "isolate": ["--isolate", "--executor", "events"],
    "split": ["--split", "--executor", "events"],
    "single": ["--compose", "--executor", "single"],
    "compose+rt": ["--compose", "--executor", "events", "--rt-priority", "50"],
    "split+rt": ["--split", "--executor", "events", "--rt-priority", "50"],
}
TARGETS = {
    "on_time_fraction_min": 0.999,
    "p99_jitter_ms_max": 0.2,
    "delay_error_p99_ms_max": 0.3,
    "lost_max": 0,
    "cpu_cores_max": 1.2,
}
NODES = ("master_device_sim", "master_controller", "channel", "slave")
PROBE_TOPICS = {
    "ft": "/lff/master/ft_wrench",
    "cmd": "/lff/master/force_command",
    "fwd_in": "/lff/master/to_slave/wrench",
    "fwd_out": "/lff/slave/from_master/wrench",
    "bwd_in": "/lff/slave/to_master/wrench",
    "bwd_out": "/lff/master/from_slave/wrench",
}


def _domain() -> int:
    env = os.environ.get("ROS_DOMAIN_ID", "")
    if env.isdigit() and 1 <= int(env) <= 101:
        return int(env)
    return os.getpid() % 100 + 1


class Probe:
    """Raw (serialized) subscriptions: only the arrival time and the 8 header-stamp bytes are kept."""

    def __init__(self, domain: int) -> None:
        import rclpy
        from geometry_msgs.msg import WrenchStamped
        from rclpy.context import Context
        from rclpy.experimental import EventsExecutor
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("lff_bench_probe", context=self.ctx)
        self.ex = EventsExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        reliable = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        best = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.data: dict[str, list[tuple[float, bytes]]] = {k: [] for k in PROBE_TOPICS}
        # reliable readers (the graph's publishers are reliable): a sample missing here is missing upstream
        for key, topic in PROBE_TOPICS.items():
            buf = self.data[key]
            qos = reliable

            def cb(raw: bytes, buf: list = buf) -> None:
                buf.append((time.time(), raw[4:12]))

            self.node.create_subscription(WrenchStamped, topic, cb, qos, raw=True)
        # the channel's own report (1 Hz): applied delay p99 per topic over each report period
        self.channel_reports: list = []
        try:
            from lff_interfaces.msg import ChannelStats

            self.node.create_subscription(ChannelStats, "/lff/channel/stats", self.channel_reports.append, best)
        except ImportError:
            pass

    def spin(self, seconds: float) -> None:
        from rclpy.task import Future

        self.ex.spin_until_future_complete(Future(), timeout_sec=seconds)

    def arrays(self, key: str) -> tuple[np.ndarray, np.ndarray]:
        rows = self.data[key]
        if not rows:
            return np.zeros(0), np.zeros(0)
        arrival = np.array([r[0] for r in rows])
        stamps = np.array([sec + nsec * 1e-9 for sec, nsec in (struct.unpack("<iI", r[1]) for r in rows)])
        return stamps, arrival

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()
        self.ctx.try_shutdown()


def _pct(x: np.ndarray, q: float) -> float | None:
    return float(np.percentile(x, q)) if x.size else None


def probe_metrics(probe: Probe, delays_ms: dict[str, float]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    ft_s, ft_a = probe.arrays("ft")
    cmd_s, cmd_a = probe.arrays("cmd")
    if ft_s.size and cmd_s.size:
        o = np.argsort(cmd_s)
        cmd_s, cmd_a = cmd_s[o], cmd_a[o]
        j = np.searchsorted(cmd_s, ft_a, side="left")
        ok = j < cmd_s.size
        lat = (cmd_a[j[ok]] - ft_s[ok]) * 1e3
        lat = lat[(lat > -1.0) & (lat < 100.0)]
        out["e2e_latency_ms_p50"] = _pct(lat, 50)
        out["e2e_latency_ms_p99"] = _pct(lat, 99)
        out["e2e_samples"] = int(lat.size)
    lost_total = 0
    for d in ("fwd", "bwd"):
        in_s, in_a = probe.arrays(f"{d}_in")
        out_s, out_a = probe.arrays(f"{d}_out")
        if not in_s.size:
            continue
        first = {}
        for s, a in zip(out_s, out_a):
            first.setdefault(s, a)
        matched = np.array([(first[s] - a) for s, a in zip(in_s, in_a) if s in first]) * 1e3
        horizon = in_a.max() - 0.1 - delays_ms[d] * 1e-3
        # the channel subscribes once it has discovered the topic's type: samples published before it
        # matched were never its to relay; count from the first relayed sample on
        begin = (out_a.min() - delays_ms[d] * 1e-3 + 0.01) if out_a.size else horizon
        # a sample the probe saw going in that never came out (excluding the tail still in flight)
        lost = int(sum(1 for s, a in zip(in_s, in_a) if begin < a < horizon and s not in first))
        lost_total += lost
        err = matched - delays_ms[d]
        out[f"{d}_delay_ms_p50"] = _pct(matched, 50)
        out[f"{d}_delay_error_ms_p50"] = _pct(np.abs(err), 50)
        out[f"{d}_delay_error_ms_p99"] = _pct(np.abs(err), 99)
        out[f"{d}_lost_probe"] = lost
        out[f"{d}_seen"] = int(in_s.size)
    out["lost_probe"] = lost_total
    # the channel's applied delay (publish - receive inside the relay, no DDS hops): worst report p99
    worst: dict[str, float] = {}
    for msg in probe.channel_reports[1:]:  # the first report covers the start-up
        for direction, conf, p99 in zip(msg.directions, msg.configured_delay, msg.measured_delay_p99):
            if np.isfinite(p99):
                worst[direction] = max(worst.get(direction, 0.0), abs(p99 - conf) * 1e3)
    for direction, value in worst.items():
        out[f"{direction}_applied_delay_error_ms_p99"] = value
    return out


def run_layout(name: str, duration: float, domain: int, tmp: Path, use_probe: bool) -> dict[str, Any]:
    summary = tmp / f"{name}.summary.json"
    record = tmp / f"{name}.bag"
    args = [a.replace("{record}", str(record)) for a in LAYOUTS[name]]
    metrics = [] if name.startswith("main-job") else ["--no-metrics"]  # make run collects the metrics traces
    cmd = [sys.executable, "-m", "lff_bringup.bringup", "--duration", str(duration), *metrics, "--quiet",
           "--summary", str(summary), *args]
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain)
    log = tmp / f"{name}.log"
    prio = int(args[args.index("--rt-priority") + 1]) if "--rt-priority" in args else (50 if _fifo_permitted() else 0)
    rt = prio > 0
    if rt and use_probe:
        # the probe must not be the starved one: same policy as the graph, one step lower, for the probe's
        # DDS threads (created now) and its callbacks (this thread) during this layout
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio - 1))
    try:
        probe = Probe(domain) if use_probe else None
    except Exception:
        if rt:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        raise
    with open(log, "w") as lf:
        proc = subprocess.Popen(cmd, env=env, stdout=lf, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            deadline = time.monotonic() + duration + 120.0
            while proc.poll() is None and time.monotonic() < deadline:
                if probe is not None:
                    probe.spin(0.1)
                else:
                    time.sleep(0.1)
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGINT)
                proc.wait(timeout=30)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
    if rt and use_probe:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    spath = record / "summary.json" if "--record" in args else summary
    s = json.loads(spath.read_text()) if spath.exists() else None
    if s is None:
        if probe is not None:
            probe.close()
        return {"layout": name, "error": f"no summary (exit {proc.returncode}); log:\n" + log.read_text()[-3000:]}
    delays = {
        "fwd": (s.get("channel", {}).get("forward") or {}).get("configured_delay_ms", 15.0),
        "bwd": (s.get("channel", {}).get("backward") or {}).get("configured_delay_ms", 15.0),
    }
    row: dict[str, Any] = {"layout": name, "exit": proc.returncode, "status": s.get("status"), "run_s": s.get("run_s"),
                           "loadavg_1min_after": os.getloadavg()[0]}
    row["nodes"] = {n: {k: s["nodes"].get(n, {}).get(k) for k in
                        ("rate_hz", "ticks", "period_ms_p50", "period_ms_p99", "period_ms_max", "late_fraction", "cpu_percent")}
                    for n in NODES}
    row["cpu_per_process"] = s.get("cpu_per_process", {})
    row["cpu_cores"] = s.get("cpu_cores")
    ch = s.get("channel", {})
    lost_counters = 0
    for d in ("forward", "backward"):
        c = ch.get(d) or {}
        # at the stop, up to delay x rate messages per topic are legitimately in flight
        in_flight = int(np.ceil(c.get("configured_delay_ms", 0.0) * 1e-3 * 1000.0 + 2)) * len(
            [t for t in (ch.get("topics") or {}).values() if t.get("direction") == d])
        lost_counters += max(0, c.get("received", 0) - c.get("forwarded", 0) - c.get("dropped", 0) - in_flight)
        row[f"{d}_measured_delay_ms_p99_internal"] = c.get("measured_delay_p99_ms")
    row["lost_channel_counters"] = lost_counters
    if probe is not None:
        row.update(probe_metrics(probe, delays))
        probe.close()
    row["lost"] = row.get("lost_probe", 0) + lost_counters
    row["recorder"] = s.get("recorder")
    row["tap"] = s.get("tap")
    if s.get("tap") and (record / "metadata.yaml").is_file():
        # messages the nodes published (through the tap) that are not in the bag
        import yaml

        custom = (yaml.safe_load((record / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
                  .get("custom_data") or {})
        note = json.loads(custom.get("lff.tap", "{}") or "{}")
        row["bag_lost"] = int(s["tap"]["published"]) - int(note.get("read", 0))
    return row


def run_floor(duration: float, domain: int, tmp: Path) -> dict[str, Any]:
    """bench_rclpy_floor.py (the same traffic, no node code) in this run, for the ratios."""
    out = tmp / "floor.json"
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain)
    subprocess.run([sys.executable, str(REPO / "benchmarks" / "bench_rclpy_floor.py"), "--duration", str(duration),
                    "--json", str(out)], env=env, check=True, stdout=subprocess.DEVNULL, timeout=duration + 120)
    return json.loads(out.read_text())


def _worst(row: dict[str, Any], key: str, fn: Any = max) -> float | None:
    xs = [row["nodes"][n].get(key) for n in NODES if row["nodes"][n].get("ticks")]
    xs = [x for x in xs if isinstance(x, (int, float))]
    return fn(xs) if xs else None


def _fifo_permitted() -> bool:
    """Whether lff-bringup's ``--rt-priority auto`` will choose SCHED_FIFO here."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except OSError:
        return False
    return True


def ratio_report(rows: list[dict[str, Any]], floor: dict[str, Any]) -> list[dict[str, Any]]:
    """Issue 15's targets, as ratios to the floor measured in this run: recorded main job late <= 1.5x the
    floor, rate >= 995 Hz, no gap > 20 ms, 0 messages lost in the bag; the default layout unrecorded late
    <= 1.3x; recording adds <= 0.1 core to the control process."""
    by = {r["layout"]: r for r in rows if "error" not in r}
    fl = max(float(floor["late_fraction"]), 1e-6)
    out: list[dict[str, Any]] = []

    def add(what: str, value: Any, target: str, ok: bool | None) -> None:
        out.append({"target": what, "value": value, "limit": target, "pass": ok})

    # judged: the defaults a user gets (scheduling auto); the -nort rows and the DDS recorder are comparisons
    for name, limit in (("compose", 1.3), ("main-job", 1.5), ("compose-nort", 1.3), ("main-job-nort", 1.5),
                        ("compose+dds-record", None)):
        r = by.get(name)
        if r is None:
            continue
        judged = name in ("compose", "main-job")
        recorded = name != "compose" and name != "compose-nort"
        late = _worst(r, "late_fraction") or 0.0
        add(f"{name}: worst-node late / floor", round(late / fl, 2), f"<= {limit}" if judged else "(comparison)",
            (late / fl <= limit) if judged else None)
        if recorded:
            rate = _worst(r, "rate_hz", min)
            gap = _worst(r, "period_ms_max")
            add(f"{name}: slowest node rate [Hz]", None if rate is None else round(rate, 1), ">= 995",
                None if rate is None or not judged else rate >= 995.0)
            add(f"{name}: longest tick gap [ms]", None if gap is None else round(gap, 1), "<= 20",
                None if gap is None or not judged else gap <= 20.0)
            # the same job and scheduling, unrecorded (main-job-norecord collects the metrics traces as main-job does)
            base = by.get("compose-nort") if name.endswith("-nort") else (
                by.get("main-job-norecord") or by.get("compose") if name == "main-job" else by.get("compose"))
            if base is not None and r.get("cpu_cores") is not None and base.get("cpu_cores") is not None:
                extra = float(r["cpu_cores"]) - float(base["cpu_cores"])
                add(f"{name}: control process CPU over unrecorded [cores]", round(extra, 3), "<= 0.1",
                    extra <= 0.1 if judged else None)
        if name.startswith("main-job"):
            add(f"{name}: messages published but not in the bag", r.get("bag_lost"), "0",
                r.get("bag_lost") == 0 if r.get("bag_lost") is not None else False)
    return out


def check_targets(row: dict[str, Any]) -> list[tuple[str, bool, str]]:
    out = []
    ctl = [row["nodes"][n] for n in NODES if row["nodes"][n].get("ticks")]
    late = max((n.get("late_fraction") or 0.0) for n in ctl) if ctl else 1.0
    out.append(("ticks on time >= 99.9 % (worst node)", 1.0 - late >= TARGETS["on_time_fraction_min"], f"{100 * (1 - late):.3f} %"))
    jit = max(((n.get("period_ms_p99") or 99.0) - 1.0) for n in ctl) if ctl else 99.0
    out.append(("p99 period jitter <= 0.2 ms (worst node)", jit <= TARGETS["p99_jitter_ms_max"], f"{jit:.3f} ms"))
    derr = max(row.get("fwd_delay_error_ms_p99") or 99.0, row.get("bwd_delay_error_ms_p99") or 99.0)
    out.append(("channel delay error p99 <= 0.3 ms (end to end)", derr <= TARGETS["delay_error_p99_ms_max"], f"{derr:.3f} ms"))
    aerr = max(row.get("forward_applied_delay_error_ms_p99") or 99.0, row.get("backward_applied_delay_error_ms_p99") or 99.0)
    out.append(("  same, applied inside the channel", aerr <= TARGETS["delay_error_p99_ms_max"], f"{aerr:.3f} ms"))
    out.append(("0 lost", row.get("lost", 1) <= TARGETS["lost_max"], str(row.get("lost"))))
    cpu = row.get("cpu_cores") or 99.0
    out.append(("whole graph <= 1.2 cores", cpu <= TARGETS["cpu_cores_max"], f"{cpu:.2f} cores"))
    return out


def _f(v: Any, fmt: str = ".3f") -> str:
    return format(v, fmt) if isinstance(v, (int, float)) else "-"


def print_table(rows: list[dict[str, Any]]) -> None:
    print(f"\n{'layout':15s} {'node':18s} {'rate Hz':>8s} {'p50 ms':>7s} {'p99 ms':>7s} {'max ms':>7s} {'late %':>7s} {'CPU %':>6s}")
    for r in rows:
        if "error" in r:
            print(f"{r['layout']:15s} ERROR {r['error'][:400]}")
            continue
        for n in NODES:
            x = r["nodes"][n]
            cpu = x.get("cpu_percent")
            print(f"{r['layout']:15s} {n:18s} {_f(x.get('rate_hz'), '8.1f')} {_f(x.get('period_ms_p50'), '7.3f')} "
                  f"{_f(x.get('period_ms_p99'), '7.3f')} {_f(x.get('period_ms_max'), '7.2f')} "
                  f"{_f(None if x.get('late_fraction') is None else 100 * x['late_fraction'], '7.3f')} {_f(cpu, '6.1f')}")
    print(f"\n{'layout':15s} {'CPU cores':>9s} {'F/T->cmd p50':>12s} {'p99':>6s} {'fwd err p50':>11s} {'p99':>6s} "
          f"{'bwd err p50':>11s} {'p99':>6s} {'lost':>5s} {'applied err p99 fwd/bwd':>24s} {'load':>5s}")
    for r in rows:
        if "error" in r:
            continue
        print(f"{r['layout']:15s} {_f(r.get('cpu_cores'), '9.2f')} {_f(r.get('e2e_latency_ms_p50'), '12.3f')} "
              f"{_f(r.get('e2e_latency_ms_p99'), '6.3f')} {_f(r.get('fwd_delay_error_ms_p50'), '11.3f')} "
              f"{_f(r.get('fwd_delay_error_ms_p99'), '6.3f')} {_f(r.get('bwd_delay_error_ms_p50'), '11.3f')} "
              f"{_f(r.get('bwd_delay_error_ms_p99'), '6.3f')} {r.get('lost', '-'):>5} "
              f"{_f(r.get('forward_applied_delay_error_ms_p99'), '11.3f')} / {_f(r.get('backward_applied_delay_error_ms_p99'), '.3f')}"
              f"{_f(r.get('loadavg_1min_after'), '8.2f')}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=15.0, help="run time per layout [s] (after matching)")
    ap.add_argument("--layouts", default=",".join(LAYOUTS), help=f"comma separated, of {', '.join(LAYOUTS)}")
    ap.add_argument("--no-probe", action="store_true", help="no latency/delay/loss probe (tick and CPU numbers only)")
    ap.add_argument("--no-floor", action="store_true", help="do not run the rclpy floor first (no ratio table)")
    ap.add_argument("--out", type=Path, default=REPO / "results" / "bench" / "bench_graph.json")
    ap.add_argument("--strict", action="store_true", help="exit 1 when the default layout misses a target")
    a = ap.parse_args()
    layouts = [x.strip() for x in a.layouts.split(",") if x.strip()]
    bad = [x for x in layouts if x not in LAYOUTS]
    if bad:
        ap.error(f"unknown layout(s) {bad}")
    if "compose+record" in layouts:
        from lff_bringup.bringup.plan import _recorder_kind

        if not _recorder_kind():
            print("compose+record skipped: no recorder (lff_bringup.bag.recorder_node) installed")
            layouts.remove("compose+record")
    domain = _domain()
    print(f"bench_graph: {a.duration:g} s per layout, ROS_DOMAIN_ID={domain}, {os.cpu_count()} cores, layouts "
          f"{', '.join(layouts)}; load average before: {os.getloadavg()[0]:.2f} (other work on the machine skews "
          "every number: compare layouts of one run)")
    rows = []
    floor = None
    with tempfile.TemporaryDirectory(prefix="lff-bench-") as tmp:
        if not a.no_floor:
            print("  running the rclpy floor (bench_rclpy_floor.py) ...", flush=True)
            floor = run_floor(a.duration, domain, Path(tmp))
        for name in layouts:
            print(f"  running {name} ...", flush=True)
            rows.append(run_layout(name, a.duration, domain, Path(tmp), not a.no_probe))
    print_table(rows)
    ratios: list[dict[str, Any]] = []
    if floor is not None:
        print(f"\nrclpy floor (same run): worst timer late {100 * floor['late_fraction']:.3f} %, "
              f"slowest {floor['rate_hz_min']:.1f} Hz, {floor['cpu_cores']:.2f} cores")
        print("targets (issue 15), as ratios to the floor of this run:")
        for t in ratio_report(rows, floor):
            flag = {True: "PASS", False: "MISS", None: "    "}[t["pass"]]
            print(f"  [{flag}] {t['target']:55s} {str(t['value']):>8s}   {t['limit']}")
            ratios.append(t)
    default = next((r for r in rows if r["layout"] == "compose" and "error" not in r), None)
    failed = False
    if default is not None:
        print("\ntargets (issue 3), default layout (compose, EventsExecutor, no recording):")
        for label, ok, value in check_targets(default):
            failed |= not ok
            print(f"  [{'PASS' if ok else 'MISS'}] {label:45s} {value}")
        default["targets"] = [{"target": t, "pass": ok, "value": v} for t, ok, v in check_targets(default)]
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps({"duration_s": a.duration, "floor": floor, "ratios": ratios, "rows": rows},
                                indent=2, default=str) + "\n")
    print(f"\nwritten {a.out}")
    if any("error" in r for r in rows):
        return 1
    return 1 if (a.strict and failed) else 0


if __name__ == "__main__":
    sys.exit(main())
