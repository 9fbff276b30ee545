#!/usr/bin/env python3
"""lff's bag writer (:class:`lff_bringup.bag.BagWriter`, PyPI ``mcap``) against the pinned ``rosbags``
rosbag2 writer (``rosbags.rosbag2.Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)``), ROS-free.

What it measures, on the same pre-serialized WrenchStamped payloads:

1. speed: microseconds a message (``--messages``, default 300k, one topic, time includes ``close()``), with
   chunk compression none and zstd, lff's writer with and without its fast chunk builder;
2. ``kill -9``: a child process writes at ``--rate`` Hz (paced on the wall clock) for ``--seconds`` and is
   killed with SIGKILL; a shared counter says how many messages it had handed to the writer. What the file
   still holds is counted with the ``mcap`` stream reader (complete, CRC-checked chunks, as ``lff-bag
   recover`` reads them), and ``lff_bringup.bag.recover`` is run on the killed bag. Writers: lff's
   (``flush_period_s`` 0.5, the recorder's default), rosbags as is, and rosbags with its private storage
   poked every 0.5 s (``writer.storage.close_chunk()`` + ``writer.storage.bio.flush()``: what a wrapper
   would have to do, since rosbags has no public flush);
3. what each writer's closed bag gives the existing checks: ``lff_bringup.bag.check_bag`` problems, the file
   name, channel metadata keys, the ``rosbag2`` metadata record keys, publish time and sequence;
4. lff's own message types: RIHS01 hashes rosbags computes from the ``.msg`` text (registered with
   ``get_types_from_msg``) against the rosidl ``<Name>.json`` hashes of the installed lff_interfaces.

Run (from the repo root):
``VENV=/work/main/.venv PYTHONPATH=src nice -n 10 scripts/venv_exec.sh python benchmarks/bench_bag_writer.py
[--messages 300000] [--rate 1000] [--seconds 5]``
"""

from __future__ import annotations

import argparse
import ctypes
import multiprocessing as mp
import os
import shutil
import signal
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src"))

from lff_bringup.bag import BagError, BagWriter, MessageDefinitionSource, check_bag, qos_dict, recover  # noqa: E402

TOPIC = "/lff/master/ft_wrench"
TYPE = "geometry_msgs/msg/WrenchStamped"
LFF_MSGS = ("MasterState", "SlaveState", "OperatorTarget", "PortEnergy", "ChannelStats")


def _store() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def _payloads(store: Any, n: int = 1000) -> list[bytes]:
    T = store.types
    V = T["geometry_msgs/msg/Vector3"]
    out = []
    for i in range(n):
        m = T[TYPE](T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](i, i * 1000), "handle"),
                    T["geometry_msgs/msg/Wrench"](V(float(i), -1.0, 0.5), V(0.0, 0.0, 2.0 * i)))
        out.append(bytes(store.serialize_cdr(m, TYPE)))
    return out


def _rosbags_qos() -> Any:
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    inf = QosTime(9223372036, 854775807)
    return Qos(QosHistory.UNKNOWN, 0, QosReliability.RELIABLE, QosDurability.VOLATILE, inf, inf,
               QosLiveliness.AUTOMATIC, inf, False)


class _Lff:
    name = "lff BagWriter"

    def __init__(self, bag: Path, compression: str, fast: bool = True, flush_period_s: float = 0.5) -> None:
        self.w = BagWriter(bag, compression=compression, fast=fast, flush_period_s=flush_period_s)
        self.cid = self.w.add_topic(TOPIC, TYPE, offered_qos_profiles=[qos_dict()])

    def write(self, t: int, data: bytes) -> None:
        self.w.write(self.cid, t, data)

    def tick(self) -> None:
        self.w.tick()

    def close(self) -> None:
        self.w.close()


class _Rosbags:
    name = "rosbags Writer"

    def __init__(self, bag: Path, compression: str, store: Any, poke_s: float | None = None) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

        self.w = Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP)
        if compression == "zstd":
            self.w.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self.w.open()
        self.conn = self.w.add_connection(TOPIC, TYPE, typestore=store, offered_qos_profiles=[_rosbags_qos()])
        self.poke_s = poke_s
        self._last = time.monotonic()

    def write(self, t: int, data: bytes) -> None:
        self.w.write(self.conn, t, data)

    def tick(self) -> None:
        # rosbags has no public flush: the chunk closes at 1 MiB and the file is an unflushed BufferedWriter.
        if self.poke_s is not None and time.monotonic() - self._last >= self.poke_s:
            st = self.w.storage
            if st.chunk.bio.tell():
                st.close_chunk()
            st.bio.flush()
            self._last = time.monotonic()

    def close(self) -> None:
        self.w.close()


def _make(kind: str, bag: Path, compression: str, store: Any) -> Any:
    if kind == "lff":
        return _Lff(bag, compression)
    if kind == "lff-stock":
        return _Lff(bag, compression, fast=False)
    if kind == "rosbags":
        return _Rosbags(bag, compression, store)
    if kind == "rosbags-poked":
        return _Rosbags(bag, compression, store, poke_s=0.5)
    raise ValueError(kind)


def bench_speed(kind: str, n: int, compression: str, payloads: list[bytes], store: Any, tmp: Path) -> float:
    bag = tmp / f"speed_{kind}_{compression}"
    t0 = 1_700_000_000_000_000_000
    start = time.perf_counter()
    w = _make(kind, bag, compression, store)
    k = len(payloads)
    for i in range(n):
        w.write(t0 + i * 100_000, payloads[i % k])
    w.close()
    us = (time.perf_counter() - start) / n * 1e6
    shutil.rmtree(bag)
    return us


def _child(kind: str, bag: str, rate: float, counter: Any, ready: Any) -> None:
    store = _store()
    payloads = _payloads(store, 200)
    w = _make(kind, Path(bag), "zstd", store)
    ready.set()
    t0 = time.monotonic()
    i = 0
    while True:
        due = int((time.monotonic() - t0) * rate)
        while i < due:
            w.write(time.time_ns(), payloads[i % 200])
            i += 1
            counter.value = i
        w.tick()
        time.sleep(0.0005)


def _count_stream(path: Path) -> int:
    """Messages in the complete chunks of a (possibly truncated) MCAP, read like lff's recover reads it."""
    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    n = 0
    with open(path, "rb") as f:
        try:
            for rec in StreamReader(f, validate_crcs=True).records:
                if isinstance(rec, Message):
                    n += 1
        except Exception:  # noqa: BLE001 - the truncated tail ends the stream
            pass
    return n


def bench_kill(kind: str, rate: float, seconds: float, tmp: Path) -> dict[str, Any]:
    bag = tmp / f"kill_{kind}"
    ctx = mp.get_context("spawn")
    counter = ctx.Value(ctypes.c_long, 0, lock=False)
    ready = ctx.Event()
    p = ctx.Process(target=_child, args=(kind, str(bag), rate, counter, ready))
    p.start()
    ready.wait(30)
    time.sleep(seconds)
    os.kill(p.pid, signal.SIGKILL)
    p.join()
    written = int(counter.value)
    files = sorted(bag.glob("*.mcap"))
    size = files[0].stat().st_size if files else 0
    kept = _count_stream(files[0]) if files else 0
    try:
        rep = recover(bag, backup=True)
        rec = f"recover: {rep.action}, {rep.message_count} messages kept"
    except BagError as exc:
        rec = f"recover: BagError {exc}"
    except Exception as exc:  # noqa: BLE001 - report whatever recover does with it
        rec = f"recover: {type(exc).__name__} {exc}"
    return {"written": written, "kept": kept, "lost": written - kept, "lost_s": (written - kept) / rate,
            "bytes": size, "file": files[0].name if files else "-", "recover": rec}


def closed_bag_facts(kind: str, store: Any, payloads: list[bytes], tmp: Path) -> dict[str, Any]:
    from mcap.reader import make_reader

    bag = tmp / f"facts_{kind}"
    w = _make(kind, bag, "zstd", store)
    for i in range(100):
        w.write(1_700_000_000_000_000_000 + i * 1_000_000, payloads[i])
    w.close()
    path = sorted(bag.glob("*.mcap"))[0]
    with open(path, "rb") as f:
        r = make_reader(f)
        summary = r.get_summary()
        ch = next(iter(summary.channels.values()))
        md = [m for m in r.iter_metadata() if m.name == "rosbag2"]
        msgs = [m for _, _, m in r.iter_messages()]
    with open(path, "rb") as f:
        from mcap.records import Chunk
        from mcap.stream_reader import StreamReader

        crcs = [rec.uncompressed_crc for rec in StreamReader(f, emit_chunks=True).records
                if isinstance(rec, Chunk)]
    return {
        "file": path.name,
        "check_bag": check_bag(bag),
        "channel metadata": sorted(ch.metadata),
        "rosbag2 record keys": sorted(md[0].metadata) if md else [],
        "sequence set": any(m.sequence for m in msgs),
        "chunks": len(crcs),
        "chunk CRCs set": bool(crcs) and all(crcs),
    }


def custom_type_hashes() -> list[tuple[str, str, str]]:
    import json

    from rosbags.typesys import get_types_from_msg

    store = _store()
    src = MessageDefinitionSource(extra_share_dirs=[REPO / "src"])
    out = []
    for name in LFF_MSGS:
        full = f"lff_interfaces/msg/{name}"
        text = (REPO / "src" / "lff_interfaces" / "msg" / f"{name}.msg").read_text()
        store.register(get_types_from_msg(text, full))
        ours = src.type_hash(full)
        rosidl = ""
        for share in [Path(sys.prefix) / "share"]:
            p = share / "lff_interfaces" / "msg" / f"{name}.json"
            if p.is_file():
                for h in json.loads(p.read_text()).get("type_hashes", []):
                    if h.get("type_name") == full:
                        rosidl = h["hash_string"]
        out.append((name, str(store.hash_rihs01(full)), rosidl or ours))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--messages", type=int, default=300_000)
    ap.add_argument("--rate", type=float, default=1000.0, help="kill -9 test: messages a second")
    ap.add_argument("--seconds", type=float, default=5.0, help="kill -9 test: run time before SIGKILL")
    ap.add_argument("--skip-kill", action="store_true")
    args = ap.parse_args(argv)

    store = _store()
    payloads = _payloads(store)
    tmp = Path(tempfile.mkdtemp(prefix="bench_bag_writer_"))
    try:
        print(f"speed, {args.messages} WrenchStamped ({len(payloads[0])} B CDR), us a message incl. close:")
        for compression in ("none", "zstd"):
            for kind in ("lff", "lff-stock", "rosbags"):
                us = bench_speed(kind, args.messages, compression, payloads, store, tmp)
                print(f"  {kind:14s} {compression:5s} {us:6.2f} us/msg")
        if not args.skip_kill:
            print(f"kill -9 after {args.seconds} s at {args.rate:.0f} Hz (zstd):")
            for kind in ("lff", "rosbags", "rosbags-poked"):
                r = bench_kill(kind, args.rate, args.seconds, tmp)
                print(f"  {kind:14s} written {r['written']:6d}  readable {r['kept']:6d}  lost {r['lost']:6d}"
                      f" ({r['lost_s']:.2f} s)  file {r['file']} {r['bytes']} B;  {r['recover']}")
        print("closed bag, what the existing checks and tests see:")
        for kind in ("lff", "rosbags"):
            for k, v in closed_bag_facts(kind, store, payloads, tmp).items():
                print(f"  {kind:8s} {k}: {v}")
        print("lff_interfaces RIHS01: rosbags from the .msg text vs rosidl json:")
        for name, theirs, ref in custom_type_hashes():
            print(f"  {name:15s} {'match' if theirs == ref else 'DIFFER'} {theirs}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
