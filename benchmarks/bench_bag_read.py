#!/usr/bin/env python3
"""Bag reading speed: decoded messages per second of :class:`lff_bringup.bag.reader.BagReader` (ROS-free).

Writes a synthetic bag of the graph's heavy topics (WrenchStamped, Twist, PortEnergy, MasterState,
SlaveState; ``--messages`` in total, default 100k) with the same writer as the recorder, then reads every
topic into numpy columns: cold (first read in this process: type store from the bag's schemas, chunk
decompression, index parsing, decoding) and warm (best of ``--repeat``). For comparison it decodes a
sample of the same messages one by one with the rosbags deserializer and extrapolates.

Run: ``.venv/bin/python benchmarks/bench_bag_read.py [--messages 100000] [--compression zstd|lz4|none]``
(``make bench`` runs it with the defaults). Exit status 1 if the cold read of 100k messages takes >= 1 s.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src"))

from lff_bringup.bag import BagReader, BagWriter, MessageDefinitionSource  # noqa: E402


def _messages(store):
    from rosbags.typesys import get_types_from_msg

    src = MessageDefinitionSource(extra_share_dirs=[REPO / "src"])
    for name in ("MasterState", "SlaveState", "PortEnergy"):
        full = f"lff_interfaces/msg/{name}"
        store.register(get_types_from_msg(src.full_text(full)[1], full))
    T = store.types
    H, Tm, V = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"], T["geometry_msgs/msg/Vector3"]
    a = np.array([0.5])
    b = np.array([True])
    hdr = H(Tm(1, 2), "handle")
    msgs = {
        "/lff/master/ft_wrench": ("geometry_msgs/msg/WrenchStamped",
                                  T["geometry_msgs/msg/WrenchStamped"](hdr, T["geometry_msgs/msg/Wrench"](V(1, 2, 3), V(4, 5, 6)))),
        "/lff/master/device_twist": ("geometry_msgs/msg/Twist", T["geometry_msgs/msg/Twist"](V(1, 0, 0), V(0, 0, 1))),
        "/lff/master/to_slave/energy": ("lff_interfaces/msg/PortEnergy", T["lff_interfaces/msg/PortEnergy"](hdr, 7, a, a, a)),
        "/lff/master/state": ("lff_interfaces/msg/MasterState", T["lff_interfaces/msg/MasterState"](
            hdr, 7, "active", "logistic", "tdpa", *([a] * 13), b, 0, "")),
        "/lff/slave/state": ("lff_interfaces/msg/SlaveState", T["lff_interfaces/msg/SlaveState"](
            hdr, 7, "sim", a, a, a, a, a, a, a, b)),
    }
    return {t: (typ, bytes(store.serialize_cdr(m, typ))) for t, (typ, m) in msgs.items()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--messages", type=int, default=100_000, help="messages in the bag (all topics)")
    ap.add_argument("--compression", default="zstd", choices=("zstd", "lz4", "none"))
    ap.add_argument("--repeat", type=int, default=3, help="warm reads (best is reported)")
    a = ap.parse_args(argv)
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    msgs = _messages(store)
    tmp = Path(tempfile.mkdtemp(prefix="bench_bag_read_"))
    try:
        bag = tmp / "bench"
        t0 = time.perf_counter()
        w = BagWriter(bag, compression=a.compression)
        cids = {t: w.add_topic(t, typ) for t, (typ, _) in msgs.items()}
        per = a.messages // len(msgs)
        items = [(cids[t], data) for t, (_, data) in msgs.items()]
        for i in range(per):
            ts = 1_700_000_000_000_000_000 + i * 1_000_000
            for cid, data in items:
                w.write(cid, ts, data)
        w.close()
        t_write = time.perf_counter() - t0
        total = per * len(msgs)
        size = sum(p.stat().st_size for p in bag.iterdir())

        t0 = time.perf_counter()
        reader = BagReader(bag)
        cols = {t: reader.arrays(t) for t in msgs}
        t_cold = time.perf_counter() - t0
        assert sum(len(c["log_time"]) for c in cols.values()) == total
        t_warm = float("inf")
        for _ in range(max(1, a.repeat)):
            t0 = time.perf_counter()
            reader = BagReader(bag)
            cols = {t: reader.arrays(t) for t in msgs}
            t_warm = min(t_warm, time.perf_counter() - t0)

        # rosbags one message at a time, on a sample
        sample = min(5000, per)
        raw = reader.raw("/lff/master/state")
        t0 = time.perf_counter()
        for i in range(sample):
            store.deserialize_cdr(raw.data(i), raw.type)
        t_rosbags = (time.perf_counter() - t0) / sample
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    print(f"bag: {total} messages on {len(msgs)} topics, {size / 1e6:.1f} MB ({a.compression}), written in "
          f"{t_write:.2f} s ({total / t_write:,.0f} msg/s with the recorder's writer)")
    print(f"read (cold): {t_cold * 1e3:.0f} ms = {total / t_cold:,.0f} msg/s")
    print(f"read (warm, best of {a.repeat}): {t_warm * 1e3:.0f} ms = {total / t_warm:,.0f} msg/s")
    print(f"rosbags deserialize_cdr, one by one (MasterState): {1 / t_rosbags:,.0f} msg/s "
          f"-> {total * t_rosbags:.2f} s for the same bag")
    ok = total < 100_000 or t_cold * 100_000 / total < 1.0
    print("target (100k messages well under 1 s):", "met" if ok else "MISSED")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
