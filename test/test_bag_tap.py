"""The bag tap's shared-memory ring (ROS-free): every record comes out as it went in, in order, across the
ring's wrap; a full ring drops and counts instead of blocking; the topic table; bad files are refused."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest

from lff_bringup.bag.tap import TapChain, TapError, TapReader, TapRing, topic_type_name


def _ring(tmp_path: Path, capacity: int = 1 << 16) -> TapRing:
    return TapRing(tmp_path / "tap", capacity=capacity)


def test_records_round_trip_in_order_across_the_wrap(tmp_path: Path) -> None:
    ring = _ring(tmp_path)
    a = ring.register("/lff/master/state", "lff_interfaces/msg/MasterState")
    b = ring.register("/lff/master/force_command", "geometry_msgs/msg/WrenchStamped")
    assert (a, b) == (0, 1) and ring.register("/lff/master/state", "x") == 0
    reader = TapReader(ring.path)
    assert reader.refresh_topics() == {0: ("/lff/master/state", "lff_interfaces/msg/MasterState"),
                                       1: ("/lff/master/force_command", "geometry_msgs/msg/WrenchStamped")}
    rng = np.random.default_rng(1)
    sent, got = [], []
    for i in range(20_000):  # ~3 MB through a 64 KiB ring: it wraps ~50 times
        data = rng.bytes(int(rng.integers(0, 400)))
        rec = (i % 2, 1_000_000 + i, data)
        assert ring.put(*rec)
        sent.append((*rec[:2], data + bytes(-len(data) % 4)))  # zero-padded to 4 bytes, as DDS delivers it
        if i % 50 == 49:
            got.extend(reader.read())
    got.extend(reader.read())
    assert got == sent
    assert reader.pending == 0 and ring.dropped == 0 and ring.published == 20_000
    assert reader.stats()["published"] == 20_000


def test_a_full_ring_drops_and_counts_without_blocking(tmp_path: Path) -> None:
    ring = _ring(tmp_path)
    idx = ring.register("/t", "std_msgs/msg/String")
    reader = TapReader(ring.path)  # a reader that never reads: a stalled recorder
    payload = b"x" * 1000
    t0 = time.perf_counter()
    ok = [ring.put(idx, i, payload) for i in range(1000)]
    elapsed = time.perf_counter() - t0
    kept = sum(ok)
    assert 0 < kept < 1000 and ring.dropped == 1000 - kept and not any(ok[kept:])
    assert reader.stats()["dropped"] == ring.dropped and reader.stats()["dropped_bytes"] == ring.dropped * 1000
    assert elapsed < 1.0  # never waits for the reader (1000 puts, no sleep anywhere)
    out = list(reader.read(10_000))
    assert [t for _i, t, _d in out] == list(range(kept)) and all(d == payload for _i, _t, d in out)
    assert ring.put(idx, 5000, payload)  # space again once read


def test_close_is_seen_by_the_reader_and_stops_the_producer(tmp_path: Path) -> None:
    ring = _ring(tmp_path)
    idx = ring.register("/t", "std_msgs/msg/String")
    reader = TapReader(ring.path)
    assert ring.put(idx, 1, b"a") and not reader.closed
    ring.close()
    assert reader.closed and not ring.put(idx, 2, b"b")
    assert list(reader.read()) == [(idx, 1, b"a\0\0\0")]
    reader.close()
    ring.unlink()
    assert not ring.path.exists()


def test_bad_files_are_refused(tmp_path: Path) -> None:
    with pytest.raises(TapError, match="cannot open"):
        TapReader(tmp_path / "missing")
    junk = tmp_path / "junk"
    junk.write_bytes(os.urandom(4096))
    with pytest.raises(TapError, match="bad magic"):
        TapReader(junk)
    with pytest.raises(TapError, match="multiple of 8"):
        TapRing(tmp_path / "odd", capacity=(1 << 16) + 3)
    ring = _ring(tmp_path)
    with pytest.raises(TapError, match="cannot create"):
        TapRing(ring.path)  # never overwrites a live tap


def test_topic_type_name() -> None:
    class WrenchStamped:  # what rosidl generates: the class in pkg.msg._module
        __module__ = "geometry_msgs.msg._wrench_stamped"

    assert topic_type_name(WrenchStamped) == "geometry_msgs/msg/WrenchStamped"


class _Pub:
    """What TapRing.wrap reads of an rclpy publisher: its topic name and message type."""

    def __init__(self, topic_name: str, msg_type: type) -> None:
        self.topic_name, self.msg_type = topic_name, msg_type


def test_a_chain_of_taps_publishes_once_and_copies_into_each_ring_only_its_topics(tmp_path: Path) -> None:
    """The recorder's tap (every topic) and the console's (``only`` the state topics) on the same publishers."""

    class MasterState:  # (a type named like the message: topic_type_name reads module and name)
        __module__ = "lff_interfaces.msg._master_state"

    class WrenchStamped:
        __module__ = "geometry_msgs.msg._wrench_stamped"

    bag = TapRing(tmp_path / "bag")
    console = TapRing(tmp_path / "console", only={"/lff/master/state"})
    chain = TapChain(bag, None, console)
    published: list[tuple[str, bytes]] = []
    state = chain.wrap(_Pub("/lff/master/state", MasterState), lambda d: published.append(("state", d)))
    def cmd_publish(d: bytes) -> None:
        published.append(("cmd", d))

    cmd = chain.wrap(_Pub("/lff/master/force_command", WrenchStamped), cmd_publish)
    state(b"s1__")
    cmd(b"c1__")
    state(b"s2__")
    assert published == [("state", b"s1__"), ("cmd", b"c1__"), ("state", b"s2__")]  # once each, in order
    rb, rc = TapReader(bag.path), TapReader(console.path)
    assert rb.refresh_topics() == {0: ("/lff/master/state", "lff_interfaces/msg/MasterState"),
                                   1: ("/lff/master/force_command", "geometry_msgs/msg/WrenchStamped")}
    assert [(t, d) for t, _, d in rb.read()] == [(0, b"s1__"), (1, b"c1__"), (0, b"s2__")]
    assert rc.refresh_topics() == {0: ("/lff/master/state", "lff_interfaces/msg/MasterState")}
    assert [(t, d) for t, _, d in rc.read()] == [(0, b"s1__"), (0, b"s2__")]
    # a topic the console's tap does not carry is not wrapped at all: the function handed in comes back
    assert console.wrap(_Pub("/lff/master/force_command", WrenchStamped), cmd_publish) is cmd_publish
    for r in (rb, rc):
        r.close()
    for ring in (bag, console):
        ring.close()
        ring.unlink()
