"""The ``channel`` node: a type-agnostic, delay-injecting relay of serialized messages.

Two directions, ``forward`` (master -> slave, T_f) and ``backward`` (slave -> master, T_b), each with its
own :class:`~lff_channel.delay_line.DelayLine` and list of (input, output) topic pairs. Subscriptions are
``raw=True``: the CDR bytes are queued and published unchanged, so headers (stamps, frame ids) survive and
no message class has to be known when this file is written. Each input topic's type is discovered from the
ROS graph (or given in ``<direction>.types``) and its class imported dynamically, only because rclpy needs
the type support to create the subscription and the publisher.

Time base: delays run on ``time.monotonic()`` (steady), not on the node clock. The channel emulates a
network, and a network delays in wall time even when the rest of the graph uses sim time (``/clock``); a
ROS-time base would freeze in-flight packets while the sim clock pauses and deliver bursts after a jump.
"""

from __future__ import annotations

import functools
import importlib
import math
import signal
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import rclpy
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.subscription import Subscription
from rclpy.timer import Timer

from lff_channel.delay_line import ChannelConfigError, DelayLine, DelayModel, Delivered
from lff_common.node_support import raw_publish
from lff_channel.params import CHANNEL_PARAMS, DIRECTIONS
from lff_channel.params import DEFAULT_TOPICS as _SPEC_TOPICS
from lff_common.qos import CONTROL_PUB_QOS, DIAGNOSTICS_QOS, RELAY_SUB_QOS
from lff_common.ros_params import declare_specs

__all__ = ["ChannelNode", "DIRECTIONS", "DEFAULT_TOPICS", "import_message_type", "main"]

# (input, output) pairs per direction, from the ROS-free parameter specs (mirrored in config/lff.yaml)
DEFAULT_TOPICS: dict[str, list[tuple[str, str]]] = {
    d: list(zip(*_SPEC_TOPICS[d])) for d in DIRECTIONS
}

STATS_TOPIC = "/lff/channel/stats"
STATS_MSG_TYPE = "lff_interfaces/msg/ChannelStats"

# DelayModel fields that are node parameters (per direction)
_MODEL_FIELDS: tuple[str, ...] = ("delay_s", "jitter_s", "loss", "spike_period_s", "spike_duration_s", "spike_delay_s")
_MODEL_KEYS: tuple[str, ...] = _MODEL_FIELDS + ("reorder",)

# Applied delays kept per topic between two reports: bounds memory when stats_period_s is long
# (p99 is then over the newest samples).
_WINDOW_MAX = 20000
_DISCOVERY_PERIOD_S = 0.2     # 5 Hz graph polling until every input topic's type is known
_UNRESOLVED_GRACE_S = 2.0     # matching takes up to ~2.7 s: warn about unresolved topics only after this


def import_message_type(type_name: str) -> type:
    """Import a message class from ``pkg/msg/Name`` (or ``pkg/Name``) without knowing it beforehand."""
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or parts[1] != "msg" or not all(parts):
        raise ValueError(f"not a message type name: {type_name!r} (expected pkg/msg/Name)")
    pkg, sub, name = parts
    module = importlib.import_module(f"{pkg}.{sub}")
    try:
        cls = getattr(module, name)
    except AttributeError as exc:
        raise ValueError(f"{pkg}.{sub} has no message {name!r}") from exc
    if not hasattr(cls, "_TYPE_SUPPORT") and not hasattr(type(cls), "__import_type_support__"):
        raise ValueError(f"{type_name} is not a rosidl message class")
    return cls


@dataclass
class _ArrivalLock:
    """Whether one direction's packets fall due just as that direction's own packets arrive: a periodic
    sender and a delay of a whole number of its periods (the default graph: 1 kHz senders, 15 ms). Then
    the arrivals deliver on time and the delivery tick must not take those packets up to half a tick
    early; it only delivers what is overdue. An arrival that finds neither a packet due within the
    arrival window nor the last delivered packet's due time within it is a miss and unlocks at once
    (a delay that is not a whole number of sender periods, jitter, a stopped sender)."""

    hits: int = 0
    last_due: float = -math.inf       # due time of the newest delivered packet of the direction
    last_arrival: float = -math.inf

    LOCK_AFTER = 3                    # consecutive hits

    @property
    def locked(self) -> bool:
        return self.hits >= self.LOCK_AFTER


@dataclass
class _Route:
    """One relayed topic pair and its counters."""

    index: int
    direction: str
    topic: str                 # input topic as configured
    output_topic: str
    resolved_topic: str        # after namespace expansion and remapping (what the graph shows)
    resolved_output: str
    type_name: str = ""
    sub: Subscription | None = None
    pub: Publisher | None = None
    send: Any = None           # raw_publish(pub): publishes the relayed bytes
    import_failed: bool = False
    received: int = 0
    forwarded: int = 0
    dropped: int = 0
    window: deque[float] = field(default_factory=lambda: deque(maxlen=_WINDOW_MAX))
    last_delay_s: float = math.nan
    total_delay_s: float = 0.0
    max_delay_s: float = -math.inf


class ChannelNode(Node):
    """Relays raw messages per direction through a DelayLine; delay model tunable live."""

    def __init__(self, node_name: str = "channel", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self._lock = threading.Lock()
        self._t0 = time.monotonic()
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._declare_parameters()

        seed = int(self.get_parameter("seed").value)
        self._lines: dict[str, DelayLine[tuple[int, bytes]]] = {}
        self._routes: list[_Route] = []
        for k, direction in enumerate(DIRECTIONS):
            # Seeds differ per direction so loss/jitter of T_f and T_b are independent.
            self._lines[direction] = DelayLine(self._model_from_params(direction), seed=seed + k)
            self._add_routes(direction)
        self._check_routes()

        self._tick_rate_hz = int(self.get_parameter("tick_rate_hz").value)
        # Deliver a packet at the tick nearest its due time (not the first tick after it): the tick
        # quantisation error becomes +-half a tick around the configured delay instead of 0..1 tick late.
        self._lead_s = 0.5 / self._tick_rate_hz
        # Every arriving packet is also a delivery opportunity for its direction (no extra wake-up: the
        # executor is awake): what is due within a quarter tick of it goes out now. With a periodic sender
        # and a delay that is a whole number of its periods (the default graph: 1 kHz, 15 ms), packet k+N
        # arrives when packet k is due, so the delay is applied to within the sender's tick jitter instead of
        # +-half a delivery tick; _ArrivalLock keeps the tick from taking those packets early. (The other
        # direction's packets arrive at an unrelated phase: not used.)
        self._arrival_window_s = 0.25 / self._tick_rate_hz
        self._arrival = {direction: _ArrivalLock() for direction in DIRECTIONS}

        stats_cls = self._import_stats_type()
        self._stats_cls = stats_cls
        self._stats_pub = (
            self.create_publisher(stats_cls, STATS_TOPIC, DIAGNOSTICS_QOS) if stats_cls is not None else None
        )

        for route in self._routes:
            if route.type_name:
                self._connect(route)
        self._unresolved_warned = False
        self._discovery_timer: Timer | None = None
        if any(r.sub is None for r in self._routes):
            self._discovery_timer = self.create_timer(_DISCOVERY_PERIOD_S, self._discover, clock=self._steady)

        self._tick_timer = self.create_timer(1.0 / self._tick_rate_hz, self._on_tick, clock=self._steady)
        self._stats_timer = self._make_stats_timer(float(self.get_parameter("stats_period_s").value))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        for direction in DIRECTIONS:
            self.get_logger().info(f"{direction}: {self._describe(self._lines[direction].model)}, "
                                   f"{sum(r.direction == direction for r in self._routes)} topic(s)")

    # ---------------------------------------------------------------- parameters
    def _declare_parameters(self) -> None:
        # one source for names, defaults, units and ranges: the ROS-free specs (also the README tables)
        declare_specs(self, CHANNEL_PARAMS)

    def _model_from_params(self, direction: str, pending: dict[str, Any] | None = None) -> DelayModel:
        """DelayModel from the current parameters, overridden by ``pending`` (raises ChannelConfigError)."""
        pending = pending or {}

        def value(key: str) -> Any:
            name = f"{direction}.{key}"
            return pending[name] if name in pending else self.get_parameter(name).value

        return DelayModel(
            **{name: float(value(name)) for name in _MODEL_FIELDS}, reorder=bool(value("reorder"))
        )

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Validate a live change by building the new models first; swap them only if all are valid."""
        pending = {p.name: p.value for p in params}
        new_models: dict[str, DelayModel] = {}
        for direction in DIRECTIONS:
            if any(f"{direction}.{key}" in pending for key in _MODEL_KEYS):
                try:
                    new_models[direction] = self._model_from_params(direction, pending)
                except (ChannelConfigError, TypeError, ValueError) as exc:
                    return SetParametersResult(successful=False, reason=f"{direction}: {exc}")
        if "stats_period_s" in pending:
            self.destroy_timer(self._stats_timer)
            self._stats_timer = self._make_stats_timer(float(pending["stats_period_s"]))
        with self._lock:
            for direction, model in new_models.items():
                # In-flight packets keep their delivery times (DelayLine.set_model).
                self._lines[direction].set_model(model)
        for direction, model in new_models.items():
            self.get_logger().info(f"{direction} delay model changed: {self._describe(model)}")
        return SetParametersResult(successful=True)

    @staticmethod
    def _describe(model: DelayModel) -> str:
        text = f"delay {model.delay_s * 1e3:.1f} ms, jitter {model.jitter_s * 1e3:.1f} ms, loss {model.loss:g}"
        if model.reorder:
            text += ", reordering"
        if model.spike_period_s > 0.0 and model.spike_delay_s > 0.0:
            text += (f", spikes +{model.spike_delay_s * 1e3:.1f} ms for {model.spike_duration_s:g} s "
                     f"every {model.spike_period_s:g} s")
        return text

    # ---------------------------------------------------------------- topics and types
    def _add_routes(self, direction: str) -> None:
        inputs = list(self.get_parameter(f"{direction}.topics").value or [])
        outputs = list(self.get_parameter(f"{direction}.output_topics").value or [])
        types = list(self.get_parameter_or(f"{direction}.types").value or [])  # unset = discover
        if len(inputs) != len(outputs):
            raise ValueError(f"{direction}.topics ({len(inputs)}) and {direction}.output_topics "
                             f"({len(outputs)}) must have the same length")
        if types and len(types) != len(inputs):
            raise ValueError(f"{direction}.types ({len(types)}) must be empty or as long as "
                             f"{direction}.topics ({len(inputs)})")
        for k, (src, dst) in enumerate(zip(inputs, outputs)):
            route = _Route(index=len(self._routes), direction=direction, topic=src, output_topic=dst,
                           resolved_topic=self.resolve_topic_name(src),
                           resolved_output=self.resolve_topic_name(dst),
                           type_name=types[k] if types else "")
            self._routes.append(route)

    def _check_routes(self) -> None:
        seen: set[str] = set()
        for route in self._routes:
            if route.resolved_topic == route.resolved_output:
                raise ValueError(f"{route.topic}: output topic equals input topic (relay loop)")
            if route.resolved_topic in seen:
                raise ValueError(f"{route.resolved_topic} is relayed twice")
            seen.add(route.resolved_topic)
        outputs = [r.resolved_output for r in self._routes]
        if len(set(outputs)) != len(outputs):
            raise ValueError("two routes publish on the same output topic")
        if set(outputs) & seen:
            raise ValueError("an output topic is also an input topic (relay loop)")

    def _import_stats_type(self) -> type | None:
        try:
            return import_message_type(STATS_MSG_TYPE)
        except (ImportError, ValueError) as exc:
            self.get_logger().warning(f"{STATS_MSG_TYPE} not importable ({exc}); {STATS_TOPIC} disabled, "
                                      "stats() still works")
            return None

    def _connect(self, route: _Route) -> bool:
        """Create the raw subscription and the publisher once the route's type is known."""
        try:
            msg_type = import_message_type(route.type_name)
        except (ImportError, ValueError) as exc:
            if not route.import_failed:  # discovery retries; log this once per route
                self.get_logger().error(f"{route.topic}: cannot import {route.type_name}: {exc}")
                route.import_failed = True
            return False
        route.pub = self.create_publisher(msg_type, route.output_topic, CONTROL_PUB_QOS)
        route.send = raw_publish(route.pub)
        # functools.partial keeps a one-argument callback: a (msg, msg_info) callback crashes the
        # EventsExecutor (PLATFORM.md).
        route.sub = self.create_subscription(
            msg_type, route.topic, functools.partial(self._on_raw, route.index), RELAY_SUB_QOS, raw=True)
        self.get_logger().info(f"{route.direction}: {route.resolved_topic} -> {route.resolved_output} "
                               f"[{route.type_name}]")
        return True

    def _discover(self) -> None:
        """Slow timer: look up unresolved input (or output) topic types in the graph."""
        graph = dict(self.get_topic_names_and_types())
        pending = [r for r in self._routes if r.sub is None]
        for route in pending:
            candidates = graph.get(route.resolved_topic) or graph.get(route.resolved_output) or []
            if len(set(candidates)) > 1:
                self.get_logger().warning(f"{route.topic}: several types in the graph {candidates}; waiting",
                                          once=True)
                continue
            if candidates:
                route.type_name = candidates[0]
                self._connect(route)
        unresolved = [r.resolved_topic for r in self._routes if r.sub is None]
        if not unresolved and self._discovery_timer is not None:
            # cancel, not destroy: this runs inside the timer's own callback
            self._discovery_timer.cancel()
            self.get_logger().info("all relayed topic types resolved")
        elif not self._unresolved_warned and time.monotonic() - self._t0 > _UNRESOLVED_GRACE_S:
            self._unresolved_warned = True
            self.get_logger().warning(f"waiting for a publisher (type unknown) on: {', '.join(unresolved)}")

    # ---------------------------------------------------------------- data path
    def _now(self) -> float:
        """Steady time since node start [s] (spike phases and profiles start at node start)."""
        return time.monotonic() - self._t0

    def _on_raw(self, index: int, data: bytes) -> None:
        """Per-message callback: stamp and queue the bytes, then deliver what is due about now."""
        t_recv = self._now()
        route = self._routes[index]
        limit = t_recv + self._arrival_window_s
        ready: list[Delivered[tuple[int, bytes]]] = []
        with self._lock:
            route.received += 1
            line, lock = self._lines[route.direction], self._arrival[route.direction]
            if not line.push(t_recv, (index, data)):
                route.dropped += 1
            lock.last_arrival = t_recv
            t_next = line.next_delivery_time()
            if t_next is not None and t_next <= limit:
                ready = line.pop_ready(limit)
                lock.last_due = ready[-1].t_deliver
                lock.hits += 1
            elif abs(lock.last_due - t_recv) <= self._arrival_window_s:
                lock.hits += 1  # the tick delivered it already, the arrival would have been on time
            else:
                lock.hits = 0
        if ready:
            self._deliver(ready)

    def _on_tick(self) -> None:
        """Delivery timer: publish the packets that are due, in delivery order per direction."""
        now = self._now()
        with self._lock:
            ready: list[Delivered[tuple[int, bytes]]] = []
            for direction, line in self._lines.items():
                if line:
                    lock = self._arrival[direction]
                    if lock.locked and now - lock.last_arrival > 2.0 / self._tick_rate_hz:
                        lock.hits = 0  # the sender went quiet: nothing to wait for
                    packets = line.pop_ready(now if lock.locked else now + self._lead_s)
                    if packets:
                        lock.last_due = packets[-1].t_deliver
                        ready.extend(packets)
        if ready:
            self._deliver(ready)

    def _deliver(self, ready: list[Delivered[tuple[int, bytes]]]) -> None:
        applied: list[tuple[_Route, float]] = []
        routes, now = self._routes, self._now
        for packet in ready:
            index, data = packet.payload
            route = routes[index]
            route.send(data)  # route is connected (it has received)
            # Measured, not configured: publish time minus receive time.
            applied.append((route, now() - packet.t_send))
        with self._lock:
            for route, delay in applied:
                route.forwarded += 1
                route.window.append(delay)
                route.last_delay_s = delay
                route.total_delay_s += delay
                route.max_delay_s = max(route.max_delay_s, delay)

    # ---------------------------------------------------------------- statistics
    def _make_stats_timer(self, period_s: float) -> Timer:
        return self.create_timer(period_s, self._publish_stats, clock=self._steady)

    def _snapshot(self, reset: bool) -> dict[str, dict[str, Any]]:
        with self._lock:
            out: dict[str, dict[str, Any]] = {}
            for route in self._routes:
                window = np.fromiter(route.window, dtype=float, count=len(route.window))
                if reset:
                    route.window.clear()
                model = self._lines[route.direction].model
                out[route.resolved_topic] = {
                    "direction": route.direction,
                    "output_topic": route.resolved_output,
                    "type": route.type_name,
                    "connected": route.sub is not None,
                    "configured_delay_s": model.delay_s,
                    "received": route.received,
                    "forwarded": route.forwarded,
                    "dropped": route.dropped,
                    "window_count": int(window.size),
                    "delay_mean_s": float(window.mean()) if window.size else math.nan,
                    "delay_p50_s": float(np.percentile(window, 50)) if window.size else math.nan,
                    "delay_p99_s": float(np.percentile(window, 99)) if window.size else math.nan,
                    "delay_last_s": route.last_delay_s,
                    "delay_mean_total_s": route.total_delay_s / route.forwarded if route.forwarded else math.nan,
                    "delay_max_total_s": route.max_delay_s if route.forwarded else math.nan,
                }
            return out

    def stats(self) -> dict[str, dict[str, Any]]:
        """Per input topic: counters since start and applied-delay statistics [s] since the last report.

        Does not reset the window (the periodic ChannelStats report does).
        """
        return self._snapshot(reset=False)

    def in_flight(self) -> dict[str, int]:
        """Packets queued per direction."""
        with self._lock:
            return {direction: len(line) for direction, line in self._lines.items()}

    def _publish_stats(self) -> None:
        snapshot = self._snapshot(reset=True)
        if self._stats_pub is None or self._stats_cls is None:
            return
        msg = self._stats_cls()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = self.get_name()
        rows = list(snapshot.items())
        msg.topics = [topic for topic, _ in rows]
        msg.directions = [row["direction"] for _, row in rows]
        msg.configured_delay = [float(row["configured_delay_s"]) for _, row in rows]
        msg.measured_delay_mean = [row["delay_mean_s"] for _, row in rows]
        msg.measured_delay_p99 = [row["delay_p99_s"] for _, row in rows]
        msg.measured_delay_last = [row["delay_last_s"] for _, row in rows]
        msg.received = [row["received"] for _, row in rows]
        msg.forwarded = [row["forwarded"] for _, row in rows]
        msg.dropped = [row["dropped"] for _, row in rows]
        self._stats_pub.publish(msg)


def _install_stop_handler() -> threading.Event | None:
    """SIGINT/SIGTERM set an event that the spin loop checks; None if not on the main thread.

    Used instead of rclpy's handlers (which shut the context down at once and chain to Python's
    KeyboardInterrupt): a KeyboardInterrupt raised inside a 1 kHz timer callback is logged as a FATAL
    callback exception by the EventsExecutor, and a context shut down while the node is still being
    constructed makes the constructor fail (RCLError, or an abort in C++). With a flag, a signal at any
    point after this call ends the process in order: leave the loop, destroy the node, shut down, exit 0.
    """
    if threading.current_thread() is not threading.main_thread():
        return None
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    return stop


def main(args: list[str] | None = None) -> None:
    """Run the channel node alone (``lff-channel [--ros-args ...]``)."""
    # Imported here: the class itself never creates an executor (bringup composes nodes on one).
    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions

    stop = _install_stop_handler()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO if stop is not None else None)
    node: ChannelNode | None = None
    executor = None
    try:
        node = ChannelNode()
        executor = EventsExecutor()
        executor.add_node(node)
        # EventsExecutor.spin() ignores SIGINT (PLATFORM.md); spin_once returns at least every 0.1 s,
        # so the stop flag is seen within 0.1 s.
        while rclpy.ok() and not (stop is not None and stop.is_set()):
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
