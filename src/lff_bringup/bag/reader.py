"""The fast bag reader: :class:`BagReader` and :func:`read_bag` decode CDR payloads straight into numpy
columns; ROS-free (numpy, ``mcap`` records, ``rosbags`` types).

Columns are named ``field.sub``, vectorised over all messages of a topic (field offsets follow the CDR
alignment rules per message, so strings and sequences of varying length are fine); types it cannot
vectorise (sequences of strings or of messages) fall back to the ``rosbags`` deserializer. It reads
finalised bags from their chunk indexes and unfinished ones (after a crash) by scanning.

Why hand-written: ``rosbags``' readers (``AnyReader``) read these bags, but decode one message at a time;
``benchmarks/bench_bag_read.py`` measures this reader against decoding one by one with the rosbags
deserializer: 100k messages of the graph's heavy topics (5 topics, zstd) read cold in 0.16 s
(634k msg/s, warm 0.14 s), against 2.5 s decoding them one by one with ``deserialize_cdr`` (40k msg/s):
~16x, measured here with the split modules.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lff_bringup.bag.mcap_files import _MSG_HEADER, _decompress, _iter_records, _mcap_files, _summary
from lff_bringup.bag.metadata import BagError

__all__ = ["BagReader", "RawMessages", "read_bag", "decode_columns"]


class _NotVectorizable(Exception):
    pass


_NP_TYPES: dict[str, tuple[str, int]] = {
    "bool": ("u1", 1), "byte": ("u1", 1), "char": ("u1", 1), "int8": ("i1", 1), "uint8": ("u1", 1),
    "int16": ("<i2", 2), "uint16": ("<u2", 2), "int32": ("<i4", 4), "uint32": ("<u4", 4),
    "int64": ("<i8", 8), "uint64": ("<u8", 8), "float32": ("<f4", 4), "float64": ("<f8", 8),
}
_MAX_VEC_STRING = 512
_DECODE_BATCH = 200_000  # messages per padded matrix (bounds memory to ~batch x message size)


def _concat(parts: list[np.ndarray]) -> np.ndarray:
    if len(parts) == 1:
        return parts[0]
    if any(p.dtype == object for p in parts) or len({p.shape[1:] for p in parts}) > 1:
        out = np.empty(sum(len(p) for p in parts), dtype=object)
        i = 0
        for p in parts:
            for row in p:
                out[i] = row
                i += 1
        return out
    return np.concatenate(parts)


class _CdrColumns:
    """Vectorised CDR (little-endian, XCDR1/plain) decoding of N messages of one type into columns.

    The type is compiled once into a flat list of field operations. All messages are copied into one
    zero-padded matrix (a row per message, bytes after the 4-byte encapsulation header), then the operations
    run on groups of rows that share one field offset: a field is a column slice of the group's rows. Where
    a string length or sequence count differs between messages, the group splits by that value (few distinct
    values) or continues with per-row offsets (many). Offsets follow the CDR alignment rules (primitives
    aligned to their size, string lengths and sequence counts to 4, an empty primitive sequence not aligned).
    """

    _SPLIT_MAX = 16

    def __init__(self, blob: bytes, start: np.ndarray, size: np.ndarray, typestore: Any) -> None:
        self.n = int(start.size)
        self.limit = size.astype(np.int64) - 4
        width = int(self.limit.max(initial=0))
        # one padded row per message: slicing a memoryview per message and joining is far cheaper than a
        # fancy-index gather of N x width bytes
        mv = memoryview(blob)
        s4 = (start.astype(np.int64) + 4).tolist()
        lim = self.limit.tolist()
        if self.n and int(self.limit.min()) == width:
            joined = b"".join([mv[a:a + width] for a in s4])
        else:
            pad = bytes(width)
            parts: list[Any] = []
            for a, n in zip(s4, lim):
                parts.append(mv[a:a + n])
                if n < width:
                    parts.append(pad[: width - n])
            joined = b"".join(parts)
        self.m = np.frombuffer(joined, dtype=np.uint8).reshape(self.n, width) if width else np.zeros((self.n, 0), np.uint8)
        self.width = width
        self.ts = typestore
        self.ops: list[tuple[Any, ...]] = []
        self.pieces: dict[str, list[tuple[np.ndarray | None, np.ndarray]]] = {}

    # -- compile -----------------------------------------------------------------
    def compile(self, typename: str, prefix: str = "") -> None:
        for fname, desc in self.ts.fielddefs[typename][1]:
            name = f"{prefix}{fname}"
            kind = int(desc[0])
            if kind == 2:  # NAME
                self.compile(desc[1], name + ".")
            elif kind == 1:  # BASE
                base = desc[1][0]
                if base == "string":
                    self.ops.append(("str", name))
                elif base in _NP_TYPES:
                    self.ops.append(("prim", name, base))
                else:
                    raise _NotVectorizable(base)
            elif kind == 3:  # fixed ARRAY
                sub, length = desc[1]
                if int(sub[0]) == 1 and sub[1][0] in _NP_TYPES:
                    self.ops.append(("arr", name, sub[1][0], int(length)))
                elif int(sub[0]) == 2:
                    for i in range(length):
                        self.compile(sub[1], f"{name}.{i}.")
                else:
                    raise _NotVectorizable("array of strings")
            elif kind == 4:  # SEQUENCE
                sub = desc[1][0]
                if int(sub[0]) == 1 and sub[1][0] in _NP_TYPES:
                    self.ops.append(("seq", name, sub[1][0]))
                else:
                    raise _NotVectorizable("sequence of strings or messages")
            else:  # pragma: no cover
                raise _NotVectorizable(str(desc))

    # -- run ---------------------------------------------------------------------
    def _take(self, rows: np.ndarray | None, p: Any, nbytes: int) -> np.ndarray:
        """Bytes [p, p+nbytes) of each row (p an int or one offset per row)."""
        lim = self.limit if rows is None else self.limit[rows]
        if np.any(p + nbytes > lim):
            raise _NotVectorizable("field beyond message end")
        if isinstance(p, (int, np.integer)):
            block = self.m[:, p:p + nbytes] if rows is None else self.m[rows, p:p + nbytes]
            return np.ascontiguousarray(block)
        rr = np.arange(self.n) if rows is None else rows
        return self.m[rr[:, None], p[:, None] + np.arange(nbytes)]

    @staticmethod
    def _align(p: Any, a: int) -> Any:
        return p if a <= 1 else (p + (a - 1)) & -a

    def _emit(self, name: str, rows: np.ndarray | None, vals: np.ndarray) -> None:
        self.pieces.setdefault(name, []).append((rows, vals))

    def run(self) -> dict[str, np.ndarray]:
        if self.n:
            self._run(None, 0, 0)
        else:
            for op in self.ops:
                self.pieces[op[1]] = []
        return self._assemble()

    def _count(self, rows: np.ndarray | None, p: Any) -> tuple[Any, np.ndarray]:
        p = self._align(p, 4)
        c = self._take(rows, p, 4).view("<u4").reshape(-1).astype(np.int64)
        return p + 4, c

    def _run(self, rows: np.ndarray | None, p: Any, k: int) -> None:
        nrows = self.n if rows is None else rows.size
        while k < len(self.ops):
            op = self.ops[k]
            kind, name = op[0], op[1]
            if kind == "prim" or kind == "arr":
                dt, sz = _NP_TYPES[op[2]]
                count = 1 if kind == "prim" else op[3]
                p = self._align(p, sz)
                raw = self._take(rows, p, sz * count)
                vals = raw.view(dt).reshape(nrows) if kind == "prim" else raw.view(dt).reshape(nrows, count)
                self._emit(name, rows, vals.astype(bool) if op[2] == "bool" else vals)
                p = p + sz * count
                k += 1
                continue
            # string or sequence: a length per row
            p, c = self._count(rows, p)
            uniq = np.unique(c)
            if uniq.size == 1:
                lengths: Any = int(uniq[0])
            elif uniq.size <= self._SPLIT_MAX and isinstance(p, (int, np.integer)):
                rr = np.arange(self.n) if rows is None else rows
                for u in uniq:
                    sel = c == u
                    sub = rr[sel]
                    self._one_var(op, sub, p, int(u))
                    self._run(sub, self._after(op, p, int(u)), k + 1)
                return
            else:
                lengths = c
            if isinstance(lengths, int):
                self._one_var(op, rows, p, lengths)
                p = self._after(op, p, lengths)
            else:
                self._ragged_var(op, rows, p, lengths)
                p = self._after(op, p, lengths)
            k += 1

    def _after(self, op: tuple[Any, ...], p: Any, length: Any) -> Any:
        if op[0] == "str":
            return p + length
        dt, sz = _NP_TYPES[op[2]]
        if isinstance(length, (int, np.integer)):
            return (self._align(p, sz) if length else p) + sz * length
        return np.where(length > 0, self._align(p, sz), p) + sz * length

    def _one_var(self, op: tuple[Any, ...], rows: np.ndarray | None, p: Any, length: int) -> None:
        nrows = self.n if rows is None else rows.size
        if op[0] == "str":
            if length < 1:
                raise _NotVectorizable("bad string length")
            if length == 1:
                self._emit(op[1], rows, np.full(nrows, "", dtype="U1"))
                return
            if length - 1 > _MAX_VEC_STRING:
                raise _NotVectorizable("long string")
            raw = self._take(rows, p, length - 1)
            self._emit(op[1], rows, _decode_strings(raw.view(f"S{length - 1}").reshape(nrows)))
            return
        dt, sz = _NP_TYPES[op[2]]
        if length == 0:
            self._emit(op[1], rows, np.zeros((nrows, 0), dtype=np.dtype(dt)))
            return
        q = self._align(p, sz)
        vals = self._take(rows, q, sz * length).view(dt).reshape(nrows, length)
        self._emit(op[1], rows, vals.astype(bool) if op[2] == "bool" else vals)

    def _ragged_var(self, op: tuple[Any, ...], rows: np.ndarray | None, p: Any, lengths: np.ndarray) -> None:
        rr = np.arange(self.n) if rows is None else rows
        p = np.broadcast_to(np.asarray(p, dtype=np.int64), lengths.shape)
        if op[0] == "str":
            if np.any(lengths < 1):
                raise _NotVectorizable("bad string length")
            longest = int(lengths.max()) - 1
            if longest > _MAX_VEC_STRING:
                raise _NotVectorizable("long string")
            if longest == 0:
                self._emit(op[1], rows, np.full(rr.size, "", dtype="U1"))
                return
            lim = self.limit[rr]
            if np.any(p + lengths - 1 > lim):
                raise _NotVectorizable("string beyond message end")
            cols = np.minimum(p[:, None] + np.arange(longest), self.width - 1)
            raw = self.m[rr[:, None], cols]
            raw = np.where(np.arange(longest)[None, :] < (lengths - 1)[:, None], raw, 0).astype(np.uint8)
            self._emit(op[1], rows, _decode_strings(np.ascontiguousarray(raw).view(f"S{longest}").reshape(rr.size)))
            return
        dt, sz = _NP_TYPES[op[2]]
        q = np.where(lengths > 0, self._align(p, sz), p)
        if np.any(q + lengths * sz > self.limit[rr]):
            raise _NotVectorizable("sequence beyond message end")
        vals = np.empty(rr.size, dtype=object)
        for i in range(rr.size):
            o = int(q[i])
            vals[i] = self.m[rr[i], o:o + sz * int(lengths[i])].copy().view(dt)
        self._emit(op[1], rows, vals)

    def _assemble(self) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {}
        for name, pieces in self.pieces.items():
            if len(pieces) == 1 and pieces[0][0] is None:
                out[name] = pieces[0][1]
                continue
            if not pieces:
                out[name] = np.zeros(0)
                continue
            vals = [v for _, v in pieces]
            shapes = {v.shape[1:] for v in vals}
            kinds = {v.dtype.kind for v in vals}
            if len(shapes) == 1 and "O" not in kinds:
                if kinds <= {"U"}:
                    dtype = np.dtype(f"U{max(max(v.dtype.itemsize // 4, 1) for v in vals)}")
                else:
                    dtype = np.result_type(*vals)
                res = np.empty((self.n,) + next(iter(shapes)), dtype=dtype)
            else:
                res = np.empty(self.n, dtype=object)
                fixed = []
                for rows, v in pieces:
                    if v.dtype != object and v.ndim > 1:
                        obj = np.empty(v.shape[0], dtype=object)
                        obj[:] = list(v)
                        v = obj
                    fixed.append((rows, v))
                pieces = fixed
            for rows, v in pieces:
                res[slice(None) if rows is None else rows] = v
            out[name] = res
        return out


def _decode_strings(raw: np.ndarray) -> np.ndarray:
    """Bytes (``S`` dtype) to ``U``: decode each distinct value once."""
    if raw.size == 0:
        return np.zeros(0, dtype="U1")
    uniq, inv = np.unique(raw, return_inverse=True)
    dec = np.array([u.decode("utf-8", "replace") for u in uniq.tolist()] or [""])
    return dec[inv.reshape(-1)]


def _flatten_obj(obj: Any, prefix: str, out: dict[str, list[Any]]) -> None:
    slots = getattr(obj, "__dataclass_fields__", None)
    if slots is None:
        out.setdefault(prefix.rstrip("."), []).append(obj)
        return
    for name in slots:
        if name == "__msgtype__":
            continue
        val = getattr(obj, name)
        if hasattr(val, "__dataclass_fields__"):
            _flatten_obj(val, f"{prefix}{name}.", out)
        else:
            out.setdefault(f"{prefix}{name}", []).append(val)


@dataclass
class RawMessages:
    """Serialized messages of one topic, in log-time order."""

    topic: str
    type: str
    log_time: np.ndarray  # int64 ns
    publish_time: np.ndarray  # int64 ns
    buf: np.ndarray  # uint8 view of blob
    blob: bytes  # all chunks' records (the messages' bytes are inside)
    start: np.ndarray  # int64 offset of each message's data in buf
    size: np.ndarray  # int64 length of each message's data

    def __len__(self) -> int:
        return int(self.log_time.size)

    def data(self, i: int) -> bytes:
        o = int(self.start[i])
        return self.blob[o:o + int(self.size[i])]


class BagReader:
    """Fast reader of a bag directory or a single ``.mcap`` file into numpy.

    ``reader.topics``: ``{topic: {"type", "count", "definition"}}``. :meth:`arrays` returns, per topic, a dict
    of columns named by field path (``header.stamp.sec``, ``wrench.force.x``; primitive arrays become 2-D),
    plus ``log_time`` (receive time, int64 ns). A bag without a summary (crashed recorder) is read by a
    chunk scan (complete chunks only).
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.files = _mcap_files(self.path)
        self._channels: dict[tuple[int, int], Any] = {}  # (file index, channel id) -> Channel
        self._schemas: dict[tuple[int, int], Any] = {}
        self._chunks: list[tuple[int, Any]] = []  # (file index, ChunkIndex) when indexed
        self._summaries: list[Any] = []
        self._unindexed: list[int] = []
        self.topics: dict[str, dict[str, Any]] = {}
        for fi, p in enumerate(self.files):
            s = _summary(p)
            self._summaries.append(s)
            if s is None or not all(ci.message_index_offsets for ci in s.chunk_indexes):
                self._unindexed.append(fi)
                self._scan_file(fi)
                continue
            for cid, ch in s.channels.items():
                self._channels[(fi, cid)] = ch
            for sid, sc in s.schemas.items():
                self._schemas[(fi, sid)] = sc
            for ci in s.chunk_indexes:
                self._chunks.append((fi, ci))
            counts = s.statistics.channel_message_counts if s.statistics else {}
            for cid, ch in s.channels.items():
                self._add_topic(fi, ch, int(counts.get(cid, 0)))
        self._typestore: Any = None
        self._raw_cache: dict[str, RawMessages] = {}
        self._blob: bytes | None = None
        self._buf = np.zeros(0, np.uint8)

    def _add_topic(self, fi: int, ch: Any, count: int) -> None:
        sc = self._schemas.get((fi, ch.schema_id))
        e = self.topics.setdefault(ch.topic, {"type": sc.name if sc else "", "count": 0,
                                              "definition": sc.data.decode("utf-8", "replace") if sc else "",
                                              "channels": []})
        e["count"] += count
        e["channels"].append((fi, ch.id))

    # -- unindexed files: one sequential scan ----------------------------------
    def _scan_file(self, fi: int) -> None:
        state: dict[str, Any] = {"good_end": 0, "error": ""}
        msgs: dict[int, list[Any]] = {}
        for rec, _ in _iter_records(self.files[fi], state):
            kind = type(rec).__name__
            if kind == "Schema":
                self._schemas[(fi, rec.id)] = rec
            elif kind == "Channel":
                if (fi, rec.id) not in self._channels:
                    self._channels[(fi, rec.id)] = rec
                    self._add_topic(fi, rec, 0)
            elif kind == "Message":
                msgs.setdefault(rec.channel_id, []).append(rec)
        self._scanned = getattr(self, "_scanned", {})
        for cid, recs in msgs.items():
            self._scanned[(fi, cid)] = recs
            ch = self._channels.get((fi, cid))
            if ch is not None:
                self.topics[ch.topic]["count"] += len(recs)

    # -- raw -------------------------------------------------------------------
    def _load(self) -> None:
        """Decompress every indexed chunk once into one blob; collect scanned messages after it."""
        if self._blob is not None:
            return
        parts: list[bytes] = []
        base = 0
        self._chunk_base: list[int] = []
        handles: dict[int, Any] = {}
        try:
            for fi, ci in self._chunks:
                fh = handles.get(fi)
                if fh is None:
                    fh = handles[fi] = open(self.files[fi], "rb")
                data = self._chunk_records(fh, ci)
                self._chunk_base.append(base)
                parts.append(data)
                base += len(data)
            # message indexes: {(file, channel): [(chunk number, entries)]}
            self._index: dict[tuple[int, int], list[tuple[int, np.ndarray]]] = {}
            for k, (fi, ci) in enumerate(self._chunks):
                fh = handles[fi]
                for cid, off in ci.message_index_offsets.items():
                    fh.seek(off)
                    _op, _length, _chan, nbytes = struct.unpack("<BQHI", fh.read(15))
                    entries = np.frombuffer(fh.read(nbytes), dtype="<u8").reshape(-1, 2)
                    self._index.setdefault((fi, cid), []).append((k, entries))
        finally:
            for fh in handles.values():
                fh.close()
        self._scan_base: dict[tuple[int, int], tuple[int, np.ndarray]] = {}
        for key, recs in getattr(self, "_scanned", {}).items():
            sizes = np.fromiter((len(r.data) for r in recs), dtype=np.int64, count=len(recs))
            starts = (np.concatenate(([0], np.cumsum(sizes)[:-1])) if len(recs) else np.zeros(0)).astype(np.int64)
            self._scan_base[key] = (base, starts)
            parts.append(b"".join(r.data for r in recs))
            base += int(sizes.sum())
        self._blob = b"".join(parts)
        self._buf = np.frombuffer(self._blob, dtype=np.uint8)

    def raw(self, topic: str) -> RawMessages:
        """All serialized messages of ``topic`` (log-time order)."""
        if topic in self._raw_cache:
            return self._raw_cache[topic]
        if topic not in self.topics:
            raise BagError(f"topic {topic} not in {self.path} (topics: {', '.join(sorted(self.topics))})")
        self._load()
        arr = self._buf
        lts, pts, sts, szs = [], [], [], []
        for key in self.topics[topic]["channels"]:
            for k, entries in self._index.get(key, []):
                offs = entries[:, 1].astype(np.int64) + self._chunk_base[k]
                if not offs.size:
                    continue
                head = arr[offs[:, None] + np.arange(_MSG_HEADER)]
                rec_len = np.ascontiguousarray(head[:, 1:9]).view("<u8").reshape(-1).astype(np.int64)
                lts.append(np.ascontiguousarray(head[:, 15:23]).view("<u8").reshape(-1).astype(np.int64))
                pts.append(np.ascontiguousarray(head[:, 23:31]).view("<u8").reshape(-1).astype(np.int64))
                sts.append(offs + _MSG_HEADER)
                szs.append(rec_len - (_MSG_HEADER - 9))
            if key in self._scan_base:
                base, starts = self._scan_base[key]
                recs = self._scanned[key]
                n = len(recs)
                lts.append(np.fromiter((r.log_time for r in recs), dtype=np.int64, count=n))
                pts.append(np.fromiter((r.publish_time for r in recs), dtype=np.int64, count=n))
                sts.append(starts + base)
                szs.append(np.fromiter((len(r.data) for r in recs), dtype=np.int64, count=n))
        cat = (lambda xs: np.concatenate(xs) if xs else np.zeros(0, np.int64))
        lt, pt, st, sz = cat(lts), cat(pts), cat(sts), cat(szs)
        order = np.argsort(lt, kind="stable")
        raw = RawMessages(topic, self.topics[topic]["type"], lt[order], pt[order], arr, self._blob, st[order], sz[order])
        self._raw_cache[topic] = raw
        return raw

    @staticmethod
    def _chunk_records(fh: Any, ci: Any) -> bytes:
        fh.seek(ci.chunk_start_offset)
        rec = fh.read(ci.chunk_length)
        # opcode u8, length u64, start u64, end u64, uncompressed size u64, crc u32, compression str, records
        o = 1 + 8 + 8 + 8
        usize, _crc, clen = struct.unpack_from("<QII", rec, o)
        o += 8 + 4 + 4
        compression = rec[o:o + clen].decode()
        o += clen
        (rlen,) = struct.unpack_from("<Q", rec, o)
        o += 8
        return _decompress(compression, rec[o:o + rlen], usize)

    # -- decoding ----------------------------------------------------------------
    def typestore(self) -> Any:
        """A rosbags type store of this bag's types, built from the bag's own schemas (a bag made with another
        version of a message decodes with the definitions it was recorded with); types whose schema is
        missing come from rosbags' Jazzy store."""
        if self._typestore is None:
            from rosbags.typesys import Stores, get_types_from_msg, get_typestore

            types: dict[str, Any] = {}
            missing = False
            for t in self.topics.values():
                if not t["type"]:
                    continue
                try:
                    if not t["definition"]:
                        raise ValueError("empty schema")
                    types.update(get_types_from_msg(t["definition"], t["type"]))
                except Exception:  # noqa: BLE001 - unparsable or empty schema
                    missing = True
            store = get_typestore(Stores.ROS2_JAZZY if missing else Stores.EMPTY)
            if missing:
                types = {k: v for k, v in types.items() if k not in store.fielddefs}
            store.register(types)
            self._typestore = store
        return self._typestore

    def arrays(self, topic: str) -> dict[str, np.ndarray]:
        """Columns of every field of ``topic`` (+ ``log_time``); vectorised, or via rosbags if it must."""
        raw = self.raw(topic)
        store = self.typestore()
        cols: dict[str, np.ndarray]
        if raw.type not in store.fielddefs:
            raise BagError(f"{topic}: no definition of {raw.type} in the bag or rosbags")
        try:
            if len(raw) and (np.any(raw.size < 4) or np.any(raw.buf[raw.start + 1] != 1) or np.any(raw.buf[raw.start] != 0)):
                raise _NotVectorizable("not little-endian plain CDR")
            cols = {}
            for lo in range(0, max(len(raw), 1), _DECODE_BATCH):
                sl = slice(lo, lo + _DECODE_BATCH)
                dec = _CdrColumns(raw.blob, raw.start[sl], raw.size[sl], store)
                dec.compile(raw.type)
                part = dec.run()
                for k, v in part.items():
                    cols.setdefault(k, []).append(v)
            cols = {k: _concat(v) for k, v in cols.items()}
        except _NotVectorizable:
            cols = self._arrays_slow(raw, store)
        cols["log_time"] = raw.log_time
        return cols

    @staticmethod
    def _arrays_slow(raw: RawMessages, store: Any) -> dict[str, np.ndarray]:
        lists: dict[str, list[Any]] = {}
        for i in range(len(raw)):
            msg = store.deserialize_cdr(raw.data(i), raw.type)
            _flatten_obj(msg, "", lists)
        out: dict[str, np.ndarray] = {}
        for k, v in lists.items():
            try:
                arr = np.asarray(v)
                if arr.dtype == object or (arr.ndim > 1 and not np.issubdtype(arr.dtype, np.number)):
                    raise ValueError
                out[k] = arr
            except (ValueError, TypeError):
                obj = np.empty(len(v), dtype=object)
                obj[:] = v
                out[k] = obj
        return out

    def messages(self, topic: str) -> list[Any]:
        """Deserialized messages (rosbags objects) of ``topic``: slow, for low-rate topics."""
        raw = self.raw(topic)
        store = self.typestore()
        return [store.deserialize_cdr(raw.data(i), raw.type) for i in range(len(raw))]


def read_bag(path: str | os.PathLike[str], topics: Iterable[str] | None = None) -> dict[str, dict[str, np.ndarray]]:
    """``{topic: columns}`` of a bag (every topic when ``topics`` is None; absent topics are skipped)."""
    reader = BagReader(path)
    names = list(reader.topics) if topics is None else [t for t in topics if t in reader.topics]
    return {t: reader.arrays(t) for t in names}


def decode_columns(messages: list[bytes], typename: str, typestore: Any) -> dict[str, np.ndarray]:
    """Columns of serialized messages of one type (the :meth:`BagReader.arrays` decoding for messages that
    are not in a bag, e.g. a live console's batch); vectorised, or one by one via rosbags if it must."""
    sizes = np.fromiter((len(m) for m in messages), dtype=np.int64, count=len(messages))
    starts = np.zeros(len(messages), dtype=np.int64)
    if len(messages) > 1:
        np.cumsum(sizes[:-1], out=starts[1:])
    blob = b"".join(messages)
    buf = np.frombuffer(blob, dtype=np.uint8)
    raw = RawMessages("", typename, np.zeros(len(messages), np.int64), np.zeros(len(messages), np.int64), buf, blob,
                      starts, sizes)
    try:
        if len(raw) and (np.any(sizes < 4) or np.any(buf[starts + 1] != 1) or np.any(buf[starts] != 0)):
            raise _NotVectorizable("not little-endian plain CDR")
        dec = _CdrColumns(blob, starts, sizes, typestore)
        dec.compile(typename)
        return dec.run()
    except _NotVectorizable:
        return BagReader._arrays_slow(raw, typestore)
