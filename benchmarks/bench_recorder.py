#!/usr/bin/env python3
"""Recorder cost and completeness: CPU of the ``lff_recorder`` process with N topics at 1 kHz, messages lost.

Starts the recorder (``python -m lff_bringup.bag.recorder_node``, ``all_lff``) and publisher processes (each
publishes its share of the N topics, WrenchStamped / PortEnergy / Twist in turn, sequence numbers in the
payload, with the graph's publisher QoS, CONTROL_PUB_QOS: RELIABLE KEEP_LAST 10, unless ``--pub-depth``),
waits for matching, publishes for ``--duration`` s, waits for every sample to be acknowledged, stops the
recorder with SIGINT and reads the bag back.

CPU: user+system time of the recorder process over the publishing window (from /proc) / wall time, in %
of one core; the writer thread's own CPU is in the recorder log. Lost: published - recorded per topic.

Run: ``.venv/bin/python benchmarks/bench_recorder.py [--topics 15] [--duration 10] [--publishers 3]``
(``make bench`` runs it with the defaults). Needs the ROS wheels; uses ROS_DOMAIN_ID (or one from the pid).
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src"))


def _publisher(first: int, count: int, rate: float, duration: float, depth: int, prefix: str) -> None:
    import rclpy
    from geometry_msgs.msg import Twist, WrenchStamped
    from rclpy.duration import Duration
    from rclpy.node import Node
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    from lff_common.qos import CONTROL_PUB_QOS
    from lff_interfaces.msg import PortEnergy

    qos = CONTROL_PUB_QOS if depth <= 0 else QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                                                        reliability=ReliabilityPolicy.RELIABLE)
    rclpy.init()
    node = Node(f"bench_pub_{first}", start_parameter_services=False)
    pubs = []
    for i in range(first, first + count):
        kind = i % 3
        cls, name = ((WrenchStamped, "w"), (PortEnergy, "e"), (Twist, "t"))[kind]
        pubs.append((kind, node.create_publisher(cls, f"{prefix}/{name}{i}", qos)))
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline and not all(p.get_subscription_count() > 0 for _, p in pubs):
        time.sleep(0.02)
    print("MATCHED", flush=True)
    while sys.stdin.readline().strip() != "GO":
        pass
    w, e, tw = WrenchStamped(), PortEnergy(), Twist()
    e.energy_in, e.energy_out, e.position = [0.0], [0.0], [0.0]
    n = int(rate * duration)
    t_next = time.monotonic()
    for seq in range(n):
        for kind, p in pubs:
            if kind == 0:
                w.header.stamp.sec = seq
                p.publish(w)
            elif kind == 1:
                e.seq = seq
                p.publish(e)
            else:
                tw.linear.x = float(seq)
                p.publish(tw)
        t_next += 1.0 / rate
        d = t_next - time.monotonic()
        if d > 0:
            time.sleep(d)
    acked = all(p.wait_for_all_acked(Duration(seconds=10.0)) for _, p in pubs)
    print(f"DONE {n} {int(acked)}", flush=True)
    node.destroy_node()
    rclpy.shutdown()


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--topics", type=int, default=15)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--publishers", type=int, default=3, help="publisher processes sharing the topics")
    ap.add_argument("--pub-depth", type=int, default=0, help="publisher KEEP_LAST depth (0: CONTROL_PUB_QOS)")
    ap.add_argument("--compression", default="zstd", choices=("zstd", "lz4", "none"))
    ap.add_argument("--publisher", nargs=6, help=argparse.SUPPRESS)  # child mode
    a = ap.parse_args(argv)
    if a.publisher:
        first, count, rate, duration, depth, prefix = a.publisher
        _publisher(int(first), int(count), float(rate), float(duration), int(depth), prefix)
        return 0

    env = dict(os.environ)
    dom = env.get("ROS_DOMAIN_ID", "")
    env["ROS_DOMAIN_ID"] = dom if dom.isdigit() and 1 <= int(dom) <= 101 else str(os.getpid() % 101 + 1)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO / "src"), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env["PYTHONUNBUFFERED"] = "1"
    tmp = Path(tempfile.mkdtemp(prefix="bench_recorder_"))
    bag = tmp / "bag"
    prefix = f"/lff/bench_{os.getpid()}"
    procs: list[subprocess.Popen] = []
    try:
        rec_log = open(tmp / "recorder.log", "wb")
        rec = subprocess.Popen([sys.executable, "-m", "lff_bringup.bag.recorder_node", "--ros-args", "-p", f"bag:={bag}",
                                "-p", "all_lff:=true", "-p", f"compression:={a.compression}",
                                "-p", "parameter_timeout_s:=1.0"],
                               env=env, stdout=rec_log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        procs.append(rec)
        share = [a.topics // a.publishers + (1 if i < a.topics % a.publishers else 0) for i in range(a.publishers)]
        first = 0
        pubs = []
        for count in share:
            if count == 0:
                continue
            p = subprocess.Popen([sys.executable, __file__, "--publisher", str(first), str(count), str(a.rate),
                                  str(a.duration), str(a.pub_depth), prefix],
                                 env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
            procs.append(p)
            pubs.append(p)
            first += count
        for p in pubs:
            line = p.stdout.readline()
            if "MATCHED" not in line:
                print(f"publisher did not match: {line!r}", file=sys.stderr)
                return 1
        c0, t0 = _cpu_s(rec.pid), time.monotonic()
        for p in pubs:
            p.stdin.write("GO\n")
            p.stdin.flush()
        done = [p.stdout.readline().split() for p in pubs]
        c1, t1 = _cpu_s(rec.pid), time.monotonic()
        for p in pubs:
            p.wait(timeout=30)
        rec.send_signal(signal.SIGINT)
        rec.wait(timeout=60)
        rec_log.close()
        published = int(done[0][1])
        acked = all(d[2] == "1" for d in done)

        from lff_bringup.bag import BagReader, check_bag

        reader = BagReader(bag)
        counts = {t: reader.topics[t]["count"] for t in reader.topics if t.startswith(prefix)}
        lost = {t: published - c for t, c in counts.items() if c != published}
        cpu = 100.0 * (c1 - c0) / (t1 - t0)
        log_tail = [ln for ln in (tmp / "recorder.log").read_text(errors="replace").splitlines() if "finalised" in ln]
        print(f"recorder: {len(counts)} topics x {a.rate:.0f} Hz for {a.duration:.0f} s "
              f"({published} messages per topic, publisher depth {a.pub_depth or 'CONTROL_PUB_QOS (10)'})")
        print(f"recorder CPU: {cpu:.1f} % of one core ({cpu / max(len(counts), 1):.2f} % per 1 kHz topic)")
        print(f"recorded {sum(counts.values())} of {published * len(counts)}; all acked by the recorder: {acked}; "
              f"lost: {lost or 'none'}")
        print(f"bag check: {check_bag(bag) or 'ok'}")
        if log_tail:
            print(log_tail[-1].split("]: ", 1)[-1])
        return 0
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait(timeout=10)
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    raise SystemExit(main())
