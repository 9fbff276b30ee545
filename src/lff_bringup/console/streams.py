"""What the console computes from the state topics; ROS-free (numpy, the bag reader's CDR decoder).

- :class:`StreamDecoder`: serialized ``MasterState`` / ``SlaveState`` / ``OperatorTarget`` (a batch of
  CDR byte strings, as a raw subscription hands them over) into float64 columns, vectorised
  (:func:`lff_bringup.bag.reader.decode_columns`), ``ChannelStats`` one by one (1 Hz);
- :class:`TickStats`: a node's loop as the stamps of its per-tick topic show it: rate, late ticks (a
  period over 1.5 nominal periods, the nodes' own definition), missed periods, and samples that did not
  reach the console (gaps in ``seq``);
- :class:`RunningRmse`: the Fig. 15 number so far, RMSE(F_e - F_h) per trajectory phase: the slave's F_e
  interpolated at the master's tick times, the phase from the operator target (``free`` / ``contact``;
  ``all`` without a target, e.g. on hardware), only while the trajectory runs;
- :class:`Batcher`: samples in, one batch frame out every ~33 ms with every sample since the last one
  (:func:`lff_bringup.console.protocol.pack_batch`), and the status the panels show.

Only the first axis of the per-DoF arrays is sent (n_dof 1 is the paper's x axis; for 6 DoF the console
shows force/linear x).
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..bag.reader import decode_columns
from .protocol import pack_batch

__all__ = [
    "FIELDS",
    "MASTER",
    "MASTER_STATES",
    "SLAVE",
    "STREAM_TYPES",
    "TARGET",
    "Batcher",
    "RunningRmse",
    "StreamDecoder",
    "TickStats",
    "channel_summary",
    "lff_typestore",
]

MASTER, SLAVE, TARGET = "m", "s", "d"
STREAM_TYPES = {
    MASTER: "lff_interfaces/msg/MasterState",
    SLAVE: "lff_interfaces/msg/SlaveState",
    TARGET: "lff_interfaces/msg/OperatorTarget",
}
CHANNEL_STATS_TYPE = "lff_interfaces/msg/ChannelStats"
MASTER_STATES = ("waiting", "ready", "active", "fault", "estop", "stopping")

# browser field -> message field, per stream (the order is the frame's order)
FIELDS: dict[str, dict[str, str]] = {
    MASTER: {"seq": "seq", "state": "state", "alpha": "alpha", "alpha_dot": "alpha_dot", "gamma": "gamma",
             "p_obs": "p_obs", "e_gain": "e_obs_gain", "w_m": "e_obs_channel", "beta": "beta", "f_h": "f_h",
             "f_e": "f_e", "f_m": "f_m", "u": "force_command", "x_m": "position", "v_m": "velocity",
             "pc": "pc_active", "rej": "rejected_samples"},
    SLAVE: {"seq": "seq", "x_cmd": "x_cmd", "x_ref": "x_ref", "x_s": "position", "v_s": "velocity", "f_c": "f_c",
            "f_e": "f_e", "w_s": "e_obs_channel", "pc": "pc_active"},
    TARGET: {"x_d": "position", "v_d": "velocity", "phase": "phase", "traj_t": "trajectory_time"},
}
PHASES = ("free", "contact")
LATE_FACTOR = 1.5  # a tick is late when its period exceeds 1.5 nominal periods (lff_common.node_support)
F_REF_N = 20.0     # nRMSE = RMSE / 20 N (docs/reproduction.md)


def lff_typestore() -> Any:
    """A rosbags type store with the Jazzy types and lff_interfaces' installed definitions."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    from ..bag.metadata import MessageDefinitionSource

    store = get_typestore(Stores.ROS2_JAZZY)
    source = MessageDefinitionSource()
    types: dict[str, Any] = {}
    for name in (*STREAM_TYPES.values(), CHANNEL_STATS_TYPE, "lff_interfaces/msg/PortEnergy"):
        _, text = source.full_text(name)
        types.update({k: v for k, v in get_types_from_msg(text, name).items() if k not in store.fielddefs})
    store.register(types)
    return store


def _first_axis(col: np.ndarray, n: int) -> np.ndarray:
    """Column of a per-DoF array field -> its first entry per message (NaN where the array is empty)."""
    if col.dtype != object:
        col = np.asarray(col)
        if col.ndim == 1:
            return col.astype(np.float64)
        if col.shape[1] == 0:
            return np.full(n, math.nan)
        return col[:, 0].astype(np.float64)
    return np.array([float(r[0]) if len(r) else math.nan for r in col], dtype=np.float64)


def _strings(col: np.ndarray) -> np.ndarray:
    """A string column (bytes or str, any dtype) as a ``U`` array, each distinct value decoded once."""
    col = np.asarray(col)
    if col.size == 0:
        return np.zeros(0, dtype="U1")
    if col.dtype.kind == "U":
        return col
    uniq, inv = np.unique(col.astype("S") if col.dtype == object and all(isinstance(v, bytes) for v in col) else col,
                          return_inverse=True)
    dec = np.array([u.decode("utf-8", "replace") if isinstance(u, bytes) else str(u) for u in uniq.tolist()])
    return dec[inv.reshape(-1)]


def _codes(names: np.ndarray, table: Sequence[str]) -> np.ndarray:
    """Index of each name in ``table`` (-1 when absent), as float64."""
    uniq, inv = np.unique(names, return_inverse=True)
    codes = np.array([table.index(u) if u in table else -1 for u in uniq.tolist()], dtype=np.float64)
    return codes[inv.reshape(-1)] if codes.size else np.zeros(0)


class StreamDecoder:
    """Serialized state messages -> ``(t [s, header stamp], {field: float64 column}, {text fields})``."""

    def __init__(self, typestore: Any | None = None) -> None:
        self.store = typestore if typestore is not None else lff_typestore()
        self._layouts: dict[tuple[str, int], list[tuple[dict[str, tuple[str, int, int]], list[tuple[int, int]]]]] = {}
        self._seq_cache: dict[str, frozenset[str]] = {}

    def from_columns(self, stream: str, cols: Mapping[str, np.ndarray]) -> tuple[np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]]:
        """The same from bag-reader columns (``--bag``)."""
        n = int(np.asarray(cols["header.stamp.sec"]).size)
        t = np.asarray(cols["header.stamp.sec"], dtype=np.float64) + np.asarray(cols["header.stamp.nanosec"], dtype=np.float64) * 1e-9
        fields: dict[str, np.ndarray] = {}
        text: dict[str, np.ndarray] = {}
        for out, src in FIELDS[stream].items():
            col = cols[src]
            if stream == MASTER and out == "state":
                names = _strings(col)
                text["state"] = names
                fields[out] = _codes(names, MASTER_STATES)
            elif stream == TARGET and out == "phase":
                fields[out] = (_strings(col) == "contact").astype(np.float64)
            else:
                fields[out] = _first_axis(np.asarray(col), n)
        if stream == MASTER:
            text["fault_reason"] = _strings(np.asarray(cols["fault_reason"]))
            text["gain_schedule"] = _strings(np.asarray(cols["gain_schedule"]))
            text["passivity_method"] = _strings(np.asarray(cols["passivity_method"]))
        return t, fields, text

    def decode(self, stream: str, messages: list[bytes]) -> tuple[np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]]:
        cols = self._by_layout(stream, messages)
        if cols is None:
            cols = decode_columns(messages, STREAM_TYPES[stream], self.store)
        return self.from_columns(stream, cols)

    # -- fast path: a batch whose messages all have one layout (the usual case: same n_dof, same strings'
    # lengths) is decoded with one 2-D view; the layout is found by walking the first message once and
    # checked on every message (each string length and sequence count at its offset must be the same) --
    def _walk(self, typename: str, data: bytes, p: int, prefix: str, leaves: dict[str, tuple[str, int, int]],
              prefixes: list[tuple[int, int]]) -> int:
        from ..bag.reader import _NP_TYPES

        for fname, desc in self.store.fielddefs[typename][1]:
            name = prefix + fname
            kind = int(desc[0])
            if kind == 2:
                p = self._walk(desc[1], data, p, name + ".", leaves, prefixes)
            elif kind == 1 and desc[1][0] == "string":
                p = (p + 3) & -4
                (n,) = struct.unpack_from("<I", data, p)
                prefixes.append((p, n))
                leaves[name] = ("str", p + 4, n)
                p += 4 + n
            elif kind == 1 and desc[1][0] in _NP_TYPES:
                dt, size = _NP_TYPES[desc[1][0]]
                p = (p + size - 1) & -size
                leaves[name] = (dt, p, 1)
                p += size
            elif kind == 4 and int(desc[1][0][0]) == 1 and desc[1][0][1][0] in _NP_TYPES:
                dt, size = _NP_TYPES[desc[1][0][1][0]]
                p = (p + 3) & -4
                (n,) = struct.unpack_from("<I", data, p)
                prefixes.append((p, n))
                p += 4
                if n:
                    p = (p + size - 1) & -size
                leaves[name] = (dt, p, n)
                p += size * n
            else:
                raise ValueError(f"{typename}.{fname}: no fixed layout")
        return p

    def _by_layout(self, stream: str, messages: list[bytes]) -> dict[str, np.ndarray] | None:
        """The fast path for a batch of a few layouts (a state or phase string changing length mid-batch):
        each group of one message size decoded with its layout, the rows put back in arrival order."""
        sizes = [len(m) for m in messages]
        first = sizes[0] if sizes else 0
        if all(n == first for n in sizes):
            return self._same_layout(stream, messages)
        groups: dict[int, list[int]] = {}
        for i, n in enumerate(sizes):
            groups.setdefault(n, []).append(i)
        if len(groups) > 8:
            return None
        parts = []
        for idx in groups.values():
            cols = self._same_layout(stream, [messages[i] for i in idx])
            if cols is None:
                return None
            parts.append((idx, cols))
        order = np.argsort(np.concatenate([np.asarray(idx) for idx, _ in parts]), kind="stable")
        out: dict[str, np.ndarray] = {}
        for name in parts[0][1]:
            try:
                out[name] = np.concatenate([cols[name] for _, cols in parts])[order]
            except (ValueError, KeyError):  # per-DoF arrays of different lengths: the general path
                return None
        return out

    def _same_layout(self, stream: str, messages: list[bytes]) -> dict[str, np.ndarray] | None:
        """Messages of one size: rows split by layout (the length prefixes found by walking a row), each
        subset decoded with 2-D views, put back in order; None when a row cannot be walked."""
        size = len(messages[0])
        if size < 4 or messages[0][:2] != b"\x00\x01":
            return None
        m = np.frombuffer(b"".join(messages), dtype=np.uint8).reshape(len(messages), size)[:, 4:]
        known = self._layouts.setdefault((stream, size), [])
        remaining = np.arange(len(messages))
        parts: list[tuple[np.ndarray, dict[str, np.ndarray]]] = []
        while remaining.size:
            rows = m[remaining]
            layout = next((lay for lay in known if self._matches(rows[:1], lay[1])[0]), None)
            if layout is None:
                try:
                    leaves: dict[str, tuple[str, int, int]] = {}
                    prefixes: list[tuple[int, int]] = []
                    if self._walk(STREAM_TYPES[stream], rows[0].tobytes(), 0, "", leaves, prefixes) > size - 4:
                        return None
                except (ValueError, struct.error):
                    return None
                layout = (leaves, prefixes)
                known.append(layout)
                if len(known) > 8:
                    known.pop(0)
            ok = self._matches(rows, layout[1])
            parts.append((remaining[ok], self._columns(rows[ok], layout[0], stream)))
            remaining = remaining[~ok]
        if len(parts) == 1:
            return parts[0][1]
        order = np.argsort(np.concatenate([idx for idx, _ in parts]), kind="stable")
        out: dict[str, np.ndarray] = {}
        for name in parts[0][1]:
            try:
                out[name] = np.concatenate([cols[name] for _, cols in parts])[order]
            except (ValueError, KeyError):
                return None
        return out

    @staticmethod
    def _matches(rows: np.ndarray, prefixes: list[tuple[int, int]]) -> np.ndarray:
        ok = np.ones(rows.shape[0], dtype=bool)
        for off, n in prefixes:
            if off + 4 > rows.shape[1]:
                return np.zeros(rows.shape[0], dtype=bool)
            ok &= np.ascontiguousarray(rows[:, off:off + 4]).view("<u4")[:, 0] == n
        return ok

    def _columns(self, rows: np.ndarray, leaves: dict[str, tuple[str, int, int]], stream: str) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {}
        seqs = self._seq_fields(stream)
        for name, (dt, off, n) in leaves.items():
            if dt == "str":
                if n > 1:
                    out[name] = np.ascontiguousarray(rows[:, off:off + n - 1]).view(f"S{n - 1}")[:, 0]
                else:
                    out[name] = np.full(rows.shape[0], b"", dtype="S1")
            else:
                width = np.dtype(dt).itemsize
                vals = np.ascontiguousarray(rows[:, off:off + width * n]).view(dt)
                out[name] = vals if name in seqs else vals[:, 0]
        return out

    def _seq_fields(self, stream: str) -> frozenset[str]:
        got = self._seq_cache.get(stream)
        if got is None:
            got = frozenset(f for f, d in self.store.fielddefs[STREAM_TYPES[stream]][1] if int(d[0]) == 4)
            self._seq_cache[stream] = got
        return got

    def channel_stats(self, data: bytes) -> Any:
        return self.store.deserialize_cdr(data, CHANNEL_STATS_TYPE)


def channel_summary(msg: Any) -> dict[str, Any]:
    """Per direction: configured and measured delay [s], received / forwarded / dropped, loss [1]."""
    out: dict[str, Any] = {}
    for i, direction in enumerate(list(msg.directions)):
        d = out.setdefault(direction, {"configured": [], "mean": [], "p99": [], "received": 0, "forwarded": 0,
                                       "dropped": 0})
        d["configured"].append(float(msg.configured_delay[i]))
        if float(msg.measured_delay_mean[i]) > 0:
            d["mean"].append(float(msg.measured_delay_mean[i]))
            d["p99"].append(float(msg.measured_delay_p99[i]))
        d["received"] += int(msg.received[i])
        d["forwarded"] += int(msg.forwarded[i])
        d["dropped"] += int(msg.dropped[i])
    for d in out.values():
        for key in ("configured", "mean", "p99"):
            vals = d[key]
            d[key] = (max(vals) if key == "p99" else sum(vals) / len(vals)) if vals else None
        d["loss"] = d["dropped"] / d["received"] if d["received"] else 0.0
    return out


class TickStats:
    """A node's tick timing as seen from the stamps of the topic it publishes once per tick."""

    def __init__(self, period_s: float = 1e-3, window_s: float = 1.0) -> None:
        self.period = float(period_s)
        self.window = float(window_s)
        self.samples = 0
        self.intervals = 0
        self.late = 0
        self.missed = 0
        self.seq_gaps = 0
        self._last_t = math.nan
        self._last_seq: int | None = None
        self._recent = np.zeros(0)
        self._recent_late = np.zeros(0, dtype=bool)
        self.arrived = math.nan  # time.monotonic() of the newest batch with samples

    def update(self, t: np.ndarray, seq: np.ndarray | None = None) -> None:
        if t.size == 0:
            return
        self.arrived = time.monotonic()
        self.samples += int(t.size)
        tt = np.concatenate(([self._last_t], t)) if math.isfinite(self._last_t) else t
        dt = np.diff(tt)
        late = dt > LATE_FACTOR * self.period
        self.intervals += int(dt.size)
        self.late += int(late.sum())
        self.missed += int(np.maximum(np.rint(dt / self.period) - 1, 0).sum()) if dt.size else 0
        self._last_t = float(t[-1])
        if seq is not None and seq.size:
            s = seq.astype(np.int64)
            ss = np.concatenate(([self._last_seq], s)) if self._last_seq is not None else s
            steps = np.diff(ss)
            self.seq_gaps += int(np.maximum(steps - 1, 0).sum())
            self._last_seq = int(s[-1])
        # the last window of stamps (rate, recent late fraction)
        self._recent = np.concatenate((self._recent, t))
        self._recent_late = np.concatenate((self._recent_late, late[-t.size:] if late.size >= t.size else
                                            np.concatenate((np.zeros(t.size - late.size, bool), late))))
        keep = self._recent > self._last_t - self.window
        self._recent = self._recent[keep]
        self._recent_late = self._recent_late[keep]

    def summary(self) -> dict[str, Any]:
        n = self._recent.size
        span = float(self._recent[-1] - self._recent[0]) if n > 1 else 0.0
        return {
            "samples": self.samples,
            "rate_hz": (n - 1) / span if span > 0 else None,
            "late": self.late,
            "late_fraction": self.late / self.intervals if self.intervals else None,
            "late_recent": float(self._recent_late.mean()) if n else None,
            "missed": self.missed,
            "seq_gaps": self.seq_gaps,
            "silent_s": (time.monotonic() - self.arrived) if math.isfinite(self.arrived) else None,
        }


class RunningRmse:
    """RMSE(F_e - F_h) per phase over the samples seen so far (paper Fig. 15), updated batch by batch.

    A master sample is used once the slave and the target streams have passed its time (so F_e is
    interpolated, never extrapolated); without any target sample the phase is ``all``."""

    NO_TARGET_AFTER_S = 2.0

    def __init__(self, tail_s: float = 2.0) -> None:
        self.tail_s = tail_s
        self.sum_sq: dict[str, float] = {}
        self.count: dict[str, int] = {}
        self._m_t = np.zeros(0)
        self._m_fh = np.zeros(0)
        self._s_t = np.zeros(0)
        self._s_fe = np.zeros(0)
        self._d_t = np.zeros(0)
        self._d_phase = np.zeros(0)
        self._d_tt = np.zeros(0)
        self.has_target = False
        self._no_target = False

    def reset(self) -> None:
        self.__init__(self.tail_s)  # type: ignore[misc]

    def add(self, master: tuple[np.ndarray, np.ndarray] | None = None, slave: tuple[np.ndarray, np.ndarray] | None = None,
            target: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> None:
        if master is not None and master[0].size:
            self._m_t = np.concatenate((self._m_t, master[0]))
            self._m_fh = np.concatenate((self._m_fh, master[1]))
        if slave is not None and slave[0].size:
            self._s_t = np.concatenate((self._s_t, slave[0]))
            self._s_fe = np.concatenate((self._s_fe, slave[1]))
        if target is not None and target[0].size:
            self.has_target = True
            self._d_t = np.concatenate((self._d_t, target[0]))
            self._d_phase = np.concatenate((self._d_phase, target[1]))
            self._d_tt = np.concatenate((self._d_tt, target[2]))
        self._consume()

    def _consume(self) -> None:
        if self._m_t.size == 0 or self._s_t.size < 2:
            return
        if not self.has_target and not self._no_target:
            if self._m_t[-1] - self._m_t[0] < self.NO_TARGET_AFTER_S:
                return  # a target may still come (it starts with the device sim): wait before calling it "all"
            self._no_target = True
        horizon = self._s_t[-1]
        if self.has_target:
            horizon = min(horizon, self._d_t[-1])
        ready = self._m_t <= horizon
        if not ready.any():
            return
        t = self._m_t[ready]
        fh = self._m_fh[ready]
        inside = t >= self._s_t[0]
        t, fh = t[inside], fh[inside]
        if t.size:
            fe = np.interp(t, self._s_t, self._s_fe)
            err2 = (fe - fh) ** 2
            if self.has_target:
                idx = np.clip(np.searchsorted(self._d_t, t, side="right") - 1, 0, self._d_t.size - 1)
                running = self._d_tt[idx] >= 0.0
                phase = self._d_phase[idx]
                for code, name in enumerate(PHASES):
                    sel = running & (phase == code) & np.isfinite(err2)
                    self._acc(name, err2[sel])
            else:
                self._acc("all", err2[np.isfinite(err2)])
        self._m_t, self._m_fh = self._m_t[~ready], self._m_fh[~ready]
        cut = horizon - self.tail_s
        keep_s = self._s_t >= cut
        keep_s[-2:] = True
        self._s_t, self._s_fe = self._s_t[keep_s], self._s_fe[keep_s]
        if self.has_target:
            keep_d = self._d_t >= cut
            keep_d[-1:] = True
            self._d_t, self._d_phase, self._d_tt = self._d_t[keep_d], self._d_phase[keep_d], self._d_tt[keep_d]

    def _acc(self, name: str, err2: np.ndarray) -> None:
        if err2.size:
            self.sum_sq[name] = self.sum_sq.get(name, 0.0) + float(err2.sum())
            self.count[name] = self.count.get(name, 0) + int(err2.size)

    def summary(self) -> dict[str, Any]:
        out = {}
        for name, n in self.count.items():
            rmse = math.sqrt(self.sum_sq[name] / n)
            out[name] = {"rmse": rmse, "nrmse": rmse / F_REF_N, "samples": n}
        return out


class Batcher:
    """Collects decoded samples between two frames; :meth:`frame` packs them all, plus the status."""

    def __init__(self) -> None:
        self.t0: float | None = None
        self.seq = 0
        self._pending: dict[str, list[tuple[np.ndarray, dict[str, np.ndarray]]]] = {k: [] for k in FIELDS}
        self.stats = {MASTER: TickStats(), SLAVE: TickStats(), TARGET: TickStats()}
        self.rmse = RunningRmse()
        self.master_text: dict[str, str] = {}
        self.reset_pending = False

    def reset(self, t0: float | None = None) -> None:
        """Forget everything (a replay seek): the next frame tells the browser to clear its plots."""
        self.t0 = t0
        self._pending = {k: [] for k in FIELDS}
        self.stats = {MASTER: TickStats(), SLAVE: TickStats(), TARGET: TickStats()}
        self.rmse = RunningRmse()
        self.reset_pending = True

    def set_period(self, stream: str, period_s: float) -> None:
        if period_s > 0 and math.isfinite(period_s):
            self.stats[stream].period = period_s

    def add(self, stream: str, t: np.ndarray, fields: dict[str, np.ndarray], text: Mapping[str, Any] | None = None) -> None:
        if t.size == 0:
            return
        order = np.argsort(t, kind="stable")
        if np.any(order != np.arange(t.size)):
            t = t[order]
            fields = {k: v[order] for k, v in fields.items()}
        if self.t0 is None:
            self.t0 = float(t[0])
        self._pending[stream].append((t, fields))
        self.stats[stream].update(t, fields.get("seq"))
        if stream == MASTER:
            self.rmse.add(master=(t, fields["f_h"]))
            if text:
                for key, vals in text.items():
                    if len(vals):
                        self.master_text[key] = str(vals[-1])
        elif stream == SLAVE:
            self.rmse.add(slave=(t, fields["f_e"]))
        elif stream == TARGET:
            self.rmse.add(target=(t, fields["phase"], fields["traj_t"]))

    def pending_samples(self) -> int:
        return sum(p[0].size for parts in self._pending.values() for p in parts)

    STATUS_EVERY = 3  # the status (tables, e-stop state) rides on every third batch: ~10 Hz

    def frame(self, status: Mapping[str, Any] | None) -> bytes:
        """Every pending sample (times relative to ``t0``) and, when given, the status, as one batch frame."""
        columns: list[tuple[str, str, np.ndarray]] = []
        counts = {}
        for stream, names in FIELDS.items():
            parts = self._pending[stream]
            if not parts:
                counts[stream] = 0
                continue
            t = np.concatenate([p[0] for p in parts]) - (self.t0 or 0.0)
            counts[stream] = int(t.size)
            columns.append((stream, "t", t))
            for name in names:
                columns.append((stream, name, np.concatenate([p[1][name] for p in parts])))
        self._pending = {k: [] for k in FIELDS}
        self.seq += 1
        header = {
            "type": "batch",
            "seq": self.seq,
            "t0": self.t0,
            "reset": self.reset_pending,
            "counts": counts,
        }
        if status is not None:
            header["status"] = _jsonable({
                **status,
                "master": self.master_text,
                "streams": {k: s.summary() for k, s in self.stats.items()},
                "rmse": self.rmse.summary(),
            })
        self.reset_pending = False
        return pack_batch(header, columns)


def _jsonable(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
