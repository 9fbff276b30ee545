"""``lff-console --bag BAG``: a recorded bag replayed into the live panels (play, pause, seek, speed); ROS-free
(the bag reader decodes the bag's own schemas).

The whole bag's state topics are decoded once into columns (:class:`~lff_bringup.bag.reader.BagReader`).
A replay clock (position within the bag, speed) advances with wall time while playing; each batch carries
the samples whose header stamps fall between the previous and the new position, so the browser sees what it
would have seen live, every sample included. A seek clears the plots and sends the 10 s before the new
position at once. The parameters shown are the recorder's snapshot (``/lff/recorder/parameters``), read-only.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..bag.metadata import BagError
from ..bag.reader import BagReader
from .protocol import ClientError, Request
from .streams import MASTER, SLAVE, TARGET, Batcher, StreamDecoder, channel_summary

__all__ = ["TOPICS", "ReplayError", "ReplaySource"]

TOPICS = {MASTER: "/lff/master/state", SLAVE: "/lff/slave/state", TARGET: "/lff/operator/target"}
T_CHANNEL = "/lff/channel/stats"
T_ESTOP = "/lff/estop"
T_PARAMS = "/lff/recorder/parameters"
SEEK_CONTEXT_S = 10.0


class ReplayError(RuntimeError):
    """A bag that cannot be replayed (missing, unreadable, no state topics)."""


def _kind(value: Any) -> str:
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int):
        return "integer"
    if isinstance(value, float):
        return "double"
    if isinstance(value, list):
        inner = {_kind(v) for v in value}
        return (inner.pop() if len(inner) == 1 else "string") + "_array"
    return "string"


class ReplaySource:
    mode = "replay"

    def __init__(self, bag: str | Path) -> None:
        self.bag = Path(bag)
        try:
            reader = BagReader(self.bag)
        except (BagError, OSError, ValueError) as exc:
            raise ReplayError(f"cannot read bag {self.bag}: {exc}") from exc
        present = {k: t for k, t in TOPICS.items() if t in reader.topics and reader.topics[t]["count"]}
        if MASTER not in present:
            raise ReplayError(f"{self.bag}: no {TOPICS[MASTER]} messages (topics: {', '.join(sorted(reader.topics))})")
        try:
            decoder = StreamDecoder(reader.typestore())
            self.data: dict[str, tuple[np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]]] = {}
            for stream, topic in present.items():
                t, fields, text = decoder.from_columns(stream, reader.arrays(topic))
                order = np.argsort(t, kind="stable")
                self.data[stream] = (t[order], {k: v[order] for k, v in fields.items()},
                                     {k: v[order] for k, v in text.items()})
            self.channel: list[tuple[float, dict[str, Any]]] = []
            if T_CHANNEL in reader.topics:
                for m in reader.messages(T_CHANNEL):
                    self.channel.append((m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, channel_summary(m)))
            self.estop: list[tuple[float, bool]] = []
            if T_ESTOP in reader.topics:
                lt = reader.raw(T_ESTOP).log_time
                self.estop = [(float(t) * 1e-9, bool(m.data)) for t, m in zip(lt, reader.messages(T_ESTOP))]
            self.params: dict[str, dict[str, Any]] = {}
            if T_PARAMS in reader.topics:
                for m in reader.messages(T_PARAMS):
                    doc = yaml.safe_load(m.data) or {}
                    for node, body in doc.items():
                        flat: dict[str, Any] = {}
                        _flatten((body or {}).get("ros__parameters", {}), "", flat)
                        self.params[node] = flat
        except (BagError, KeyError, ValueError) as exc:
            raise ReplayError(f"cannot decode {self.bag}: {exc}") from exc
        starts = [d[0][0] for d in self.data.values() if d[0].size]
        ends = [d[0][-1] for d in self.data.values() if d[0].size]
        self.t_start = float(min(starts))
        self.duration = float(max(ends)) - self.t_start
        self.position = 0.0
        self.speed = 1.0
        self.playing = True
        self._last = math.nan
        self._seek: float | None = 0.0

    # -- the server's source interface -----------------------------------------------------------------
    def start(self, deliver: Any) -> None:
        pass

    def stop(self) -> None:
        pass

    def hello(self) -> dict[str, Any]:
        return {"bag": self.bag.name, "duration": self.duration}

    def _emit(self, batcher: Batcher, a: float, b: float) -> None:
        for stream, (t, fields, text) in self.data.items():
            i0 = int(np.searchsorted(t, a, side="right"))
            i1 = int(np.searchsorted(t, b, side="right"))
            if i1 > i0:
                batcher.add(stream, t[i0:i1], {k: v[i0:i1] for k, v in fields.items()},
                            {k: v[i1 - 1:i1] for k, v in text.items()})

    def collect(self, batcher: Batcher) -> None:
        now = time.monotonic()
        if self._seek is not None:
            pos = min(max(self._seek, 0.0), self.duration)
            self._seek = None
            batcher.reset(self.t_start)
            lo = self.t_start + pos - SEEK_CONTEXT_S if pos > SEEK_CONTEXT_S else -math.inf
            self._emit(batcher, lo, self.t_start + pos)
            self.position = pos
        elif self.playing and math.isfinite(self._last):
            new = min(self.duration, self.position + (now - self._last) * self.speed)
            self._emit(batcher, self.t_start + self.position, self.t_start + new)
            self.position = new
            if new >= self.duration:
                self.playing = False
        self._last = now

    def _latest(self, items: list[tuple[float, Any]]) -> Any:
        cur = self.t_start + self.position
        out = None
        for t, v in items:
            if t <= cur:
                out = v
            else:
                break
        return out

    def status(self) -> dict[str, Any]:
        return {
            "mode": self.mode,
            "replay": {"position": self.position, "duration": self.duration, "speed": self.speed, "playing": self.playing},
            "estop_topic": self._latest(self.estop),
            "channel": self._latest(self.channel) or {},
            "channel_age_s": None,
            "nodes_present": sorted(self.params),
        }

    def params_messages(self) -> list[dict[str, Any]]:
        out = []
        for node, flat in sorted(self.params.items()):
            out.append({"type": "params", "node": node, "params": [
                {"name": n, "type": _kind(v), "read_only": True, "description": "recorded at the start of the bag",
                 "min": None, "max": None, "step": 0.0, "choices": [], "value": v} for n, v in sorted(flat.items())]})
        return out

    def request(self, req: Request) -> dict[str, Any] | None:
        if req.op != "replay":
            raise ClientError(f"{req.op}: this console replays {self.bag.name}; there is no live graph to act on", req.id)
        action = req.args["action"]
        if action == "play":
            if self.position >= self.duration:
                self._seek = 0.0
            self.playing = True
        elif action == "pause":
            self.playing = False
        elif action == "seek":
            self._seek = req.args["position"]
        elif action == "speed":
            self.speed = req.args["speed"]
        return {"type": "result", "id": req.id, "op": "replay", "ok": True, "message": f"{action}"}


def _flatten(d: Any, prefix: str, out: dict[str, Any]) -> None:
    if isinstance(d, dict):
        for k, v in d.items():
            _flatten(v, f"{prefix}{k}.", out)
    else:
        out[prefix.rstrip(".")] = d
