"""The console's ROS side, in its own rclpy Contexts (the console is a process of its own; nothing here runs
in the control process).

- :class:`StateReader`: subscriptions of the per-tick state topics (raw), ``/lff/channel/stats`` and the
  latched ``/lff/estop``, *polled* by the server about 30 times a second (no executor, no Python callback
  per message).
- :class:`ControlThread`: a :class:`~lff_bringup.params.client.ParamSession` in a worker thread that
  discovers the lff nodes, describes their parameters, follows ``/parameter_events``, sets values (already
  checked by the server against the descriptors) and calls the ``~/estop``, ``~/reset`` and ``~/start``
  Trigger services. The server hands it jobs through a queue; answers and events come back through
  ``deliver(message)``, a callable the server makes thread-safe.
"""

from __future__ import annotations

import os
import queue
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

from ..bringup import graph as G
from .protocol import ParamDesc
from .streams import CHANNEL_STATS_TYPE, MASTER, SLAVE, STREAM_TYPES, TARGET

__all__ = ["ESTOP_NODES", "LFF_NODES", "TOPIC_TYPES", "ControlThread", "StateReader", "param_desc"]

STATE_TOPICS = {MASTER: G.T_MASTER_STATE, SLAVE: G.T_SLAVE_STATE, TARGET: G.T_TARGET}
T_CHANNEL_STATS = "/lff/channel/stats"
TOPIC_TYPES = {**{STATE_TOPICS[s]: STREAM_TYPES[s] for s in (MASTER, SLAVE, TARGET)}, T_CHANNEL_STATS: CHANNEL_STATS_TYPE}
"""The serialized topics the console hands its sample listeners (the Foxglove channels), with their types."""
T_ESTOP = "/lff/estop"
LFF_NODES = (*G.NODES, G.RECORDER.name)
ESTOP_NODES = ("master_controller", "slave")  # the nodes with ~/estop and ~/reset (EstopInterface)
START_NODE = "master_device_sim"


def _ros_argv(prog: str, ros_args: Sequence[str]) -> list[str]:
    args = [prog]
    if ros_args:
        if ros_args[0] != "--ros-args":
            args.append("--ros-args")
        args.extend(ros_args)
    return args


class StateReader:
    """The state topics' subscriptions in their own Context, *polled*: no executor and no Python callback
    per message. Each :meth:`drain` takes every sample waiting in the subscription's history (KEEP_LAST
    1000, RELIABLE: a second of samples) as serialized bytes, in one loop of C calls; the server drains
    about 30 times a second. A sample can only be lost when a drain comes more than ~1 s late; the batcher
    counts such losses from the gaps in ``seq``. (An EventsExecutor with a callback per message cost this
    process three times the CPU at 3 x 1 kHz.)

    With ``tap`` (the path of the console's bag tap, which ``lff-bringup --console`` creates in the composed
    control process: :class:`lff_bringup.bag.tap.TapRing` ``only`` the state topics) the state samples
    are read from that shared-memory ring instead, and the state topics get no DDS reader at all: each
    one costs every publish in the control process a remote delivery (issue 15's measurement); the
    channel statistics (1 Hz) and the latched e-stop stay on DDS."""

    def __init__(self, ros_args: Sequence[str] = (), *, domain_id: int | None = None, tap: str | None = None) -> None:
        self.estop_topic: bool | None = None
        self._tap_path = tap
        self._tap: Any = None  # a TapReader: the state topics from the console's bag tap, not over DDS
        self._tap_streams: dict[int, str] = {}
        self._tapped: dict[str, list[bytes]] = {stream: [] for stream in STATE_TOPICS}
        self.estop_stamp = 0.0
        self._ros_args = list(ros_args)
        self._domain_id = domain_id
        self._subs: dict[str, Any] = {}
        self._lock = threading.Lock()
        self.ctx: Any = None
        self.node: Any = None

    def start(self, timeout: float = 10.0) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.node import Node
        from rclpy.signals import SignalHandlerOptions
        from std_msgs.msg import Bool

        from lff_common.qos import LATCHED_QOS, RECORDER_SUB_QOS
        from lff_interfaces.msg import (
            ChannelStats,
            MasterState,
            OperatorTarget,
            SlaveState,
        )

        # RELIABLE with a deep history, as the recorder reads them: a sample is lost only if the console
        # falls a whole history (5 s) behind; BEST_EFFORT lost a few samples under load here (issue 12:
        # every sample reaches the browser) for no measurable gain in the loop's timing
        state_qos = RECORDER_SUB_QOS

        ctx = Context()
        try:
            kwargs: dict[str, Any] = {}
            if self._domain_id is not None:
                kwargs["domain_id"] = self._domain_id
            rclpy.init(args=_ros_argv("lff-console", self._ros_args), context=ctx,
                       signal_handler_options=SignalHandlerOptions.NO, **kwargs)
            node = Node(f"lff_console_{os.getpid()}", context=ctx, start_parameter_services=False,
                        enable_rosout=False)
            classes = {MASTER: MasterState, SLAVE: SlaveState, TARGET: OperatorTarget}
            noop = lambda _msg: None  # noqa: E731 - never called: nothing spins this node
            if self._tap_path is not None:
                from ..bag.tap import TapReader

                self._tap = TapReader(self._tap_path)
            else:
                for stream, topic in STATE_TOPICS.items():
                    self._subs[stream] = node.create_subscription(classes[stream], topic, noop, state_qos, raw=True)
            self._subs["channel"] = node.create_subscription(ChannelStats, T_CHANNEL_STATS, noop, 10, raw=True)
            self._subs["estop"] = node.create_subscription(Bool, T_ESTOP, noop, LATCHED_QOS)
        except Exception as exc:
            ctx.try_shutdown()
            raise RuntimeError(f"console data reader failed: {exc}") from exc
        self.ctx, self.node = ctx, node

    def _take(self, key: str, limit: int = 100_000) -> list[Any]:
        sub = self._subs[key]
        out: list[Any] = []
        with self._lock, sub.handle:
            take = sub.handle.take_message
            cls, raw = sub.msg_type, sub.raw
            while len(out) < limit:
                got = take(cls, raw)
                if got is None:
                    break
                out.append(got[0])
        return out

    def drain(self, stream: str) -> list[bytes]:
        """Every serialized sample of ``stream`` received since the last drain, oldest first."""
        if self._tap is None:
            return self._take(stream)
        with self._lock:
            if self._tap is not None:
                self._pump_tap()
            got, self._tapped[stream] = self._tapped[stream], []
        return got

    @property
    def source(self) -> str:
        """Where the state samples come from: ``tap PATH`` or ``dds``."""
        return f"tap {self._tap_path}" if self._tap is not None else "dds"

    def _pump_tap(self) -> None:
        """Everything the control process copied into the console's tap since the last call, by stream
        (the ring's space is freed as it is read: a stalled console makes the producer drop and count,
        never wait; the batcher counts those losses from the gaps in ``seq``)."""
        tap = self._tap
        if tap.pending == 0:
            return
        if tap.refresh_topics():
            by_topic = {topic: stream for stream, topic in STATE_TOPICS.items()}
            self._tap_streams = {i: by_topic[name] for i, (name, _type) in tap.topics.items() if name in by_topic}
        streams, tapped = self._tap_streams, self._tapped
        for idx, _t_ns, data in tap.read(1 << 20):
            stream = streams.get(idx)
            if stream is not None:
                tapped[stream].append(data)

    def channel_stats(self) -> bytes | None:
        got = self._take("channel")
        return got[-1] if got else None

    def poll_estop(self) -> bool | None:
        for msg in self._take("estop"):
            self.estop_topic = bool(msg.data)
            self.estop_stamp = time.time()
        return self.estop_topic

    def stop(self) -> None:
        with self._lock:
            if self._tap is not None:
                self._tap.close()
                self._tap = None
            if self.node is not None:
                self.node.destroy_node()
                self.node = None
            if self.ctx is not None:
                self.ctx.try_shutdown()
                self.ctx = None


# ------------------------------------------------------------------------------------------- control
def param_desc(name: str, descriptor: Any) -> ParamDesc:
    """:class:`ParamDesc` of an ``rcl_interfaces/ParameterDescriptor``."""
    from ..params.client import type_name

    kind = type_name(descriptor.type).replace(" array", "_array").replace("boolean", "bool")
    lo = hi = None
    step = 0.0
    if descriptor.floating_point_range:
        r = descriptor.floating_point_range[0]
        lo, hi, step = float(r.from_value), float(r.to_value), float(r.step)
    elif descriptor.integer_range:
        r = descriptor.integer_range[0]
        lo, hi, step = float(r.from_value), float(r.to_value), float(r.step)
    choices: tuple[str, ...] = ()
    extra = descriptor.additional_constraints or ""
    if extra.startswith("one of:"):
        choices = tuple(c.strip() for c in extra[len("one of:"):].split(",") if c.strip())
    return ParamDesc(name=name, type=kind, read_only=bool(descriptor.read_only), description=descriptor.description,
                     min=lo, max=hi, step=step, choices=choices)


class ControlThread:
    """Parameters and services of the lff nodes, from one worker thread that owns a ParamSession."""

    DISCOVERY_PERIOD_S = 1.0
    GONE_ROUNDS = 3

    def __init__(self, deliver: Callable[[dict[str, Any]], None], ros_args: Sequence[str] = (), *,
                 domain_id: int | None = None, timeout: float = 3.0) -> None:
        self.deliver = deliver
        self._ros_args = list(ros_args)
        self._domain_id = domain_id
        self.timeout = timeout
        self.jobs: queue.Queue[tuple[str, dict[str, Any], Any]] = queue.Queue(maxsize=64)
        self.descs: dict[str, dict[str, ParamDesc]] = {}   # node -> name -> desc (read by the server thread)
        self.values: dict[str, dict[str, Any]] = {}        # node -> name -> python value
        self._clients: dict[str, Any] = {}
        self._missing: dict[str, int] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="lff-console-control", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def submit(self, op: str, args: dict[str, Any], request_id: Any) -> bool:
        """Queue a job; False when the queue is full (the server answers 'busy')."""
        try:
            self.jobs.put_nowait((op, args, request_id))
            return True
        except queue.Full:
            return False

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=self.timeout + 5.0)

    # -- worker ----------------------------------------------------------------------------------------
    def _run(self) -> None:
        from ..params.client import ParamSession

        try:
            session = ParamSession(self._ros_args, timeout=self.timeout, domain_id=self._domain_id,
                                   node_name=f"lff_console_params_{os.getpid()}")
            session.open()
        except Exception as exc:  # noqa: BLE001
            self.deliver({"type": "error", "message": f"parameter session failed: {exc}"})
            return
        self.session = session
        next_discovery = 0.0
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                if now >= next_discovery:
                    self._discover()
                    next_discovery = time.monotonic() + self.DISCOVERY_PERIOD_S
                try:
                    op, args, rid = self.jobs.get_nowait()
                except queue.Empty:
                    session.spin_once(0.05)
                    continue
                try:
                    self._job(op, args, rid)
                except Exception as exc:  # noqa: BLE001 - reported to the page, the worker goes on
                    self.deliver({"type": "result", "id": rid, "op": op, "ok": False,
                                  "message": f"{type(exc).__name__}: {exc}"})
        finally:
            session.close()

    def _discover(self) -> None:
        try:
            found = self.session.node.get_node_names_and_namespaces()
        except Exception:  # noqa: BLE001
            return
        present = set()
        for name, ns in found:
            if name in LFF_NODES:
                full = f"{ns.rstrip('/')}/{name}"
                present.add(full)
                if full not in self._clients:
                    self._describe(full)
        for node in present:
            self._missing.pop(node, None)
        for gone in [n for n in self._clients if n not in present]:
            # a node that left the graph (missing from discovery GONE_ROUNDS times in a row, not a transient
            # miss): its widgets go; they come back with it
            self._missing[gone] = self._missing.get(gone, 0) + 1
            if self._missing[gone] < self.GONE_ROUNDS:
                continue
            del self._missing[gone]
            self._clients.pop(gone).close()
            self.descs.pop(gone, None)
            self.values.pop(gone, None)
            self.deliver({"type": "node_gone", "node": gone})

    def _describe(self, node: str) -> None:
        from ..params.client import ParamClientError, value_to_python

        client = self.session.client(node)
        try:
            infos = client.describe_all()
        except ParamClientError as exc:
            self.deliver({"type": "error", "message": f"{node}: {exc}"})
            client.close()
            return
        self._clients[node] = client
        descs = {n: param_desc(n, i.descriptor) for n, i in infos.items()}
        values = {n: _plain(value_to_python(i.value)) for n, i in infos.items()}
        self.descs[node] = descs
        self.values[node] = values
        client.on_parameter_event(lambda event, node=node: self._on_event(node, event))
        self.deliver(self.params_message(node))

    def params_message(self, node: str) -> dict[str, Any]:
        descs = self.descs.get(node, {})
        values = self.values.get(node, {})
        return {"type": "params", "node": node,
                "params": [{**d.to_json(), "value": values.get(n)} for n, d in sorted(descs.items())]}

    def _on_event(self, node: str, event: Any) -> None:
        from ..params.client import value_to_python

        changed = {}
        for p in list(event.changed_parameters) + list(event.new_parameters):
            value = _plain(value_to_python(p.value))
            self.values.setdefault(node, {})[p.name] = value
            changed[p.name] = value
        if changed:
            self.deliver({"type": "param_event", "node": node, "changed": changed})

    def _job(self, op: str, args: dict[str, Any], rid: Any) -> None:
        if op == "set_param":
            self._set(args["node"], args["name"], args["value"], rid)
        elif op == "refresh_params":
            old = self._clients.pop(args["node"], None)
            if old is not None:
                old.close()
            self._describe(args["node"])
            self.deliver({"type": "result", "id": rid, "op": op, "ok": True, "message": "refreshed"})
        elif op in ("estop", "reset"):
            self._trigger_all(op, rid)
        elif op == "start":
            ok, message = self._trigger(f"/{START_NODE}/start")
            self.deliver({"type": "result", "id": rid, "op": op, "ok": ok, "message": message})

    def _set(self, node: str, name: str, value: Any, rid: Any) -> None:
        from rcl_interfaces.msg import Parameter as ParameterMsg

        from ..params.client import coerce_value, value_from_python, value_to_python

        client = self._clients[node]
        desc = self.descs[node][name]
        msg_value = value_from_python(value)
        declared = {"bool": 1, "integer": 2, "double": 3, "string": 4, "byte_array": 5, "bool_array": 6,
                    "integer_array": 7, "double_array": 8, "string_array": 9}[desc.type]
        msg_value = coerce_value(msg_value, declared)
        outcome = client.set_parameters([ParameterMsg(name=name, value=msg_value)])[0]
        current = _plain(value_to_python(client.get_value(name)))
        self.values.setdefault(node, {})[name] = current
        self.deliver({"type": "result", "id": rid, "op": "set_param", "node": node, "name": name,
                      "ok": outcome.successful, "value": current,
                      "message": "set" if outcome.successful else f"{node} refused: {outcome.reason}"})

    def _trigger(self, service: str) -> tuple[bool, str]:
        from std_srvs.srv import Trigger

        node = self.session.node
        client = node.create_client(Trigger, service)
        try:
            deadline = time.monotonic() + self.timeout
            while not client.service_is_ready():
                if time.monotonic() > deadline:
                    return False, f"{service}: service not available"
                self.session.spin_once(0.02)
            future = client.call_async(Trigger.Request())
            while not future.done():
                if time.monotonic() > deadline:
                    future.cancel()
                    return False, f"{service}: no answer within {self.timeout:.1f} s"
                self.session.spin_once(0.02)
            res = future.result()
            return bool(res.success), f"{service}: {res.message}"
        finally:
            node.destroy_client(client)

    def _trigger_all(self, op: str, rid: Any) -> None:
        targets = sorted(n for n in self._clients if n.rsplit("/", 1)[-1] in ESTOP_NODES)
        if not targets:
            targets = [f"/{n}" for n in ESTOP_NODES]
        results = [self._trigger(f"{n}/{op}") for n in targets]
        ok = all(r[0] for r in results)
        self.deliver({"type": "result", "id": rid, "op": op, "ok": ok, "message": "; ".join(r[1] for r in results)})


def _plain(value: Any) -> Any:
    """JSON-safe parameter value (NaN/Inf as strings, bytes as ints)."""
    if isinstance(value, float) and value != value:
        return "nan"
    if isinstance(value, float) and value in (float("inf"), float("-inf")):
        return "inf" if value > 0 else "-inf"
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value
