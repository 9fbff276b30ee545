"""The bag tap: the serialized bytes the control process publishes, handed to the recorder process through
shared memory, so recording puts no DDS reader on the 1 kHz topics (issue 15, docs/recording.md).

The control process already holds every sample it records as CDR bytes (``publish_raw``). With a tap
installed (:func:`lff_common.node_support.set_publish_tap`), every publisher made with
:func:`~lff_common.node_support.raw_publish` publishes as before and then copies the same bytes into a
single-producer / single-consumer ring in a shared file (``/dev/shm``). The recorder process
(``lff-recorder -p tap:=PATH``) reads the ring and writes the messages into the same bag as the topics it
records over DDS; the topics the tap carries are not subscribed over DDS at all. The bag is the one a DDS
recorder writes (same topics, CDR bytes, offered QoS and type hashes, which the recorder still takes from
the graph's endpoint info; test_recorder.py compares the two), with log time = the publish time.

The producer side (:class:`TapRing`, :meth:`TapRing.put`) costs the control thread a struct pack and one
memory copy per message (~1 us); it never blocks, never waits for the reader: a full ring drops the
message and counts it (``dropped``), so a dead or stalled recorder never stops or slows the loop. The
reader side (:class:`TapReader`) is polled by the recorder's writer thread.

Layout of the file: a header of 16 uint64 in the machine's byte order (:data:`H_MAGIC` ... ), a topic table (JSON lines
``{"i": index, "name": topic, "type": "pkg/msg/Name"}``, appended by the producer before the topic's first
message; its length in the header is updated after the bytes), then the data ring. A record is
``uint32 payload length, uint16 topic index, uint16 0, uint64 log time [ns], payload``, padded to 8 bytes;
a record that does not fit before the end of the ring is preceded by a pad record (topic index
``0xFFFF``) up to the end. Positions are monotonic byte counters; the producer publishes a record by
storing the new write position after the record's bytes (one aligned 8-byte store: the reader on x86-64,
a total-store-order machine, never sees a position ahead of its bytes). ROS-free.
"""

from __future__ import annotations

import json
import mmap
import os
import struct
import tempfile
import time
from collections.abc import Callable, Collection, Iterator
from pathlib import Path
from typing import Any

__all__ = ["TapChain", "TapError", "TapRing", "TapReader", "DEFAULT_CAPACITY", "topic_type_name"]

MAGIC = int.from_bytes(b"LFFTAP01", "little")
(H_MAGIC, H_CAPACITY, H_WRITE, H_READ, H_PUT, H_DROPPED, H_DROPPED_BYTES, H_TABLE_LEN, H_TABLE_CAP, H_CLOSED,
 H_PID, H_READER_PID) = range(12)
HEADER_BYTES = 16 * 8
TABLE_CAP = 256 * 1024
RECORD_HEADER = struct.Struct("<IHHQ")   # payload length, topic index, reserved, log time [ns]
PAD_TOPIC = 0xFFFF
_ZEROS = bytes(4)
DEFAULT_CAPACITY = 64 * 1024 * 1024     # ~25 s of the composed graph's ~2.5 MB/s: a stalled writer's grace


class TapError(RuntimeError):
    """A tap file that cannot be created, opened or understood."""


def topic_type_name(msg_type: type) -> str:
    """``geometry_msgs.msg._wrench_stamped.WrenchStamped`` -> ``geometry_msgs/msg/WrenchStamped``."""
    return f"{msg_type.__module__.split('.')[0]}/msg/{msg_type.__name__}"


def _shm_dir() -> str:
    return "/dev/shm" if os.path.isdir("/dev/shm") and os.access("/dev/shm", os.W_OK) else tempfile.gettempdir()


class TapRing:
    """The producer: creates the tap file; :meth:`register` a topic, :meth:`put` its messages.

    One thread puts (the composed graph's executor thread); :meth:`wrap` is what
    ``raw_publish`` calls with a tap installed. ``only``: the topics to tap (default all); the others'
    publishers are left unwrapped, at no cost (the console's tap carries the three state topics)."""

    def __init__(self, path: str | os.PathLike[str] | None = None, *, capacity: int = DEFAULT_CAPACITY,
                 only: Collection[str] | None = None) -> None:
        self.only = frozenset(only) if only is not None else None
        if capacity < 1 << 16 or capacity % 8:
            raise TapError(f"tap capacity {capacity}: must be a multiple of 8 and >= 64 KiB")
        self.path = Path(path) if path is not None else Path(_shm_dir()) / f"lff-tap-{os.getpid()}-{time.time_ns()}"
        size = HEADER_BYTES + TABLE_CAP + capacity
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o600)
        except OSError as exc:
            raise TapError(f"cannot create the tap file {self.path}: {exc}") from exc
        try:
            os.ftruncate(fd, size)
            # pages allocated and mapped now, not by a page fault in the control thread's first pass
            os.posix_fallocate(fd, 0, size)
            flags = mmap.MAP_SHARED | getattr(mmap, "MAP_POPULATE", 0)
            self._mm = mmap.mmap(fd, size, flags=flags)
        except OSError as exc:
            os.close(fd)
            self.path.unlink(missing_ok=True)
            raise TapError(f"cannot size the tap file {self.path} to {size} bytes: {exc}") from exc
        else:
            os.close(fd)
        self._buf = memoryview(self._mm)
        # the header as machine words: an item of a cast memoryview is a plain int, several times cheaper
        # per put than a numpy scalar (the reader, in the same machine, maps the same words)
        self._hdr = self._buf[:HEADER_BYTES].cast("Q")
        self._data = self._buf[HEADER_BYTES + TABLE_CAP:]
        self.capacity = capacity
        self._table_len = 0
        self.topics: dict[str, int] = {}
        hdr = self._hdr
        hdr[H_CAPACITY] = capacity
        hdr[H_TABLE_CAP] = TABLE_CAP
        hdr[H_PID] = os.getpid()
        hdr[H_MAGIC] = MAGIC  # last: a reader that sees the magic sees the rest
        self._w = 0
        self._put = 0
        self._dropped = 0
        self.closed = False

    # -- topics ----------------------------------------------------------------
    def register(self, name: str, type_name: str) -> int:
        """The topic's index (appended to the table on first use)."""
        if name in self.topics:
            return self.topics[name]
        idx = len(self.topics)
        if idx >= PAD_TOPIC:
            raise TapError("too many tapped topics")
        line = (json.dumps({"i": idx, "name": name, "type": type_name}) + "\n").encode()
        end = self._table_len + len(line)
        if end > TABLE_CAP:
            raise TapError(f"tap topic table full ({TABLE_CAP} bytes)")
        self._buf[HEADER_BYTES + self._table_len:HEADER_BYTES + end] = line
        self._table_len = end
        self._hdr[H_TABLE_LEN] = end
        self.topics[name] = idx
        return idx

    def wrap(self, publisher: Any, publish: Callable[[bytes], None]) -> Callable[[bytes], None]:
        """``publish`` followed by a copy into the ring (the publish first: the loop's output never waits
        for the bag)."""
        if self.only is not None and publisher.topic_name not in self.only:
            return publish
        idx = self.register(publisher.topic_name, topic_type_name(publisher.msg_type))
        put = self.put
        now = time.time_ns

        def publish_and_tap(data: bytes) -> None:
            publish(data)
            put(idx, now(), data)

        return publish_and_tap

    # -- messages --------------------------------------------------------------
    def put(self, topic: int, log_time_ns: int, data: bytes) -> bool:
        """Copy one message into the ring; False (and counted) when it does not fit. Never blocks.

        The payload is zero-padded to a multiple of 4 bytes, as the DDS transport delivers serialized
        messages (a recorder subscribed over DDS gets a 305-byte MasterState as 308 bytes): the tap's bag
        holds the bytes a DDS recording holds."""
        n0 = len(data)
        n = (n0 + 3) & ~3
        size = (RECORD_HEADER.size + n + 7) & ~7
        cap = self.capacity
        w = self._w
        off = w % cap
        tail = cap - off
        need = size if size <= tail else tail + size
        self._put += 1
        if self.closed or need > cap - (w - self._hdr[H_READ]):
            self._dropped += 1
            self._hdr[H_DROPPED] = self._dropped
            self._hdr[H_DROPPED_BYTES] += n0
            self._hdr[H_PUT] = self._put
            return False
        buf = self._data
        if size > tail:  # pad to the end, the record starts at 0
            RECORD_HEADER.pack_into(buf, off, tail - RECORD_HEADER.size, PAD_TOPIC, 0, 0)
            w += tail
            off = 0
        RECORD_HEADER.pack_into(buf, off, n, topic, 0, log_time_ns)
        start = off + RECORD_HEADER.size
        buf[start:start + n0] = data
        if n != n0:
            buf[start + n0:start + n] = _ZEROS[:n - n0]
        self._w = w = w + size
        self._hdr[H_WRITE] = w  # publishes the record
        self._hdr[H_PUT] = self._put
        return True

    # -- status / end ----------------------------------------------------------
    @property
    def published(self) -> int:
        """Messages offered to the tap (written + dropped)."""
        return self._put

    @property
    def dropped(self) -> int:
        return self._dropped

    def stats(self) -> dict[str, Any]:
        w, r = int(self._hdr[H_WRITE]), self._hdr[H_READ]
        return {"path": str(self.path), "capacity_bytes": self.capacity, "published": self._put,
                "dropped": self._dropped, "dropped_bytes": self._hdr[H_DROPPED_BYTES],
                "unread_bytes": w - r, "topics": len(self.topics)}

    def close(self) -> None:
        """No more messages (the reader drains what is left, then ends)."""
        self.closed = True
        self._hdr[H_CLOSED] = 1

    def unlink(self) -> None:
        try:
            self.path.unlink()
        except FileNotFoundError:
            pass


class TapChain:
    """Several taps on the same publishers (the recorder's and the console's, each with its own ring and
    reader): each wraps the function the one before returned, so a message is published once and then
    copied into each ring in turn. ``None`` entries are skipped."""

    def __init__(self, *taps: TapRing | None) -> None:
        self.taps = [t for t in taps if t is not None]

    def wrap(self, publisher: Any, publish: Callable[[bytes], None]) -> Callable[[bytes], None]:
        for tap in self.taps:
            publish = tap.wrap(publisher, publish)
        return publish


class TapReader:
    """The consumer (the recorder's writer thread): the topic table and the records, in order."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        try:
            fd = os.open(self.path, os.O_RDWR)
        except OSError as exc:
            raise TapError(f"cannot open the tap file {self.path}: {exc}") from exc
        try:
            size = os.fstat(fd).st_size
            if size < HEADER_BYTES:
                raise TapError(f"{self.path} is not a tap file ({size} bytes)")
            self._mm = mmap.mmap(fd, size)
        finally:
            os.close(fd)
        self._buf = memoryview(self._mm)
        self._hdr = self._buf[:HEADER_BYTES].cast("Q")  # native words: one machine, one byte order
        if int(self._hdr[H_MAGIC]) != MAGIC:
            raise TapError(f"{self.path} is not a tap file (bad magic)")
        self.capacity = int(self._hdr[H_CAPACITY])
        table_cap = int(self._hdr[H_TABLE_CAP])
        if size != HEADER_BYTES + table_cap + self.capacity:
            raise TapError(f"{self.path}: size {size} does not match its header")
        self._table = self._buf[HEADER_BYTES:HEADER_BYTES + table_cap]
        self._data = self._buf[HEADER_BYTES + table_cap:]
        self._table_read = 0
        self.topics: dict[int, tuple[str, str]] = {}
        self._r = int(self._hdr[H_READ])
        self._hdr[H_READER_PID] = os.getpid()

    def refresh_topics(self) -> dict[int, tuple[str, str]]:
        """Read table lines appended since the last call; returns the new ones (index -> (name, type))."""
        end = int(self._hdr[H_TABLE_LEN])
        new: dict[int, tuple[str, str]] = {}
        if end > self._table_read:
            chunk = bytes(self._table[self._table_read:end])
            for line in chunk.splitlines():
                entry = json.loads(line)
                new[int(entry["i"])] = (str(entry["name"]), str(entry["type"]))
            self._table_read = end
            self.topics.update(new)
        return new

    def read(self, max_records: int = 4096) -> Iterator[tuple[int, int, bytes]]:
        """Up to ``max_records`` records ``(topic index, log time ns, bytes)``; frees their space."""
        hdr = self._hdr
        w = int(hdr[H_WRITE])
        r = self._r
        cap = self.capacity
        buf = self._data
        unpack = RECORD_HEADER.unpack_from
        hsize = RECORD_HEADER.size
        count = 0
        try:
            while r < w and count < max_records:
                off = r % cap
                n, topic, _res, t_ns = unpack(buf, off)
                size = (hsize + n + 7) & ~7
                if topic == PAD_TOPIC:
                    r += cap - off
                    continue
                start = off + hsize
                data = bytes(buf[start:start + n])
                r += size
                count += 1
                yield topic, t_ns, data
        finally:
            self._r = r
            hdr[H_READ] = r

    @property
    def closed(self) -> bool:
        """The producer is done (and everything it wrote is read once :attr:`pending` is 0)."""
        return bool(self._hdr[H_CLOSED])

    @property
    def pending(self) -> int:
        return int(self._hdr[H_WRITE]) - self._r

    def stats(self) -> dict[str, int]:
        hdr = self._hdr
        return {"published": int(hdr[H_PUT]), "dropped": int(hdr[H_DROPPED]),
                "dropped_bytes": int(hdr[H_DROPPED_BYTES]), "unread_bytes": self.pending}

    def close(self) -> None:
        self._hdr.release()
        self._table.release()
        self._data.release()
        self._buf.release()
        self._mm.close()
