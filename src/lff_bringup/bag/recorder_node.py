"""The ``lff_recorder`` node: records serialized messages of the lff graph into a Jazzy rosbag2 bag (MCAP).

- Topics: the ``topics`` list and/or, with ``all_lff``, every topic under ``/lff`` plus ``/parameter_events``
  and ``/rosout``; minus the ``exclude`` regex. Each topic's type comes from the graph, as soon as it has a
  publisher. Subscriptions are ``raw=True`` (CDR bytes, no deserialisation) with RECORDER_SUB_QOS depth,
  adapted to the publishers' offers the way rosbag2 does (RELIABLE when every publisher is reliable,
  TRANSIENT_LOCAL when every publisher is).
- Bag: :class:`lff_bringup.bag.writer.BagWriter` (schemas with the full ``.msg`` text, channels with
  ``offered_qos_profiles`` and ``topic_type_hash`` from the publishers' endpoint info); log time = publish
  time = receive time (``time.time_ns()``, or the node clock with ``use_sim_time``).
- Callbacks only append to a queue; a writer thread writes, and closes a chunk / flushes the file every
  ``flush_period_s`` (kill -9 loses at most that; ``lff-bag recover`` repairs the rest). The writer thread
  gives up the GIL between small batches so a composed 1 kHz loop in the same process is not starved.
- Self-describing: at start, and for every node that appears later, the node's full parameter set
  (``ros2 param dump`` form) is written to ``/lff/recorder/parameters`` (std_msgs/String, YAML, one message
  per node; also published there, latched); ``/parameter_events`` carries every later change. The snapshot
  runs in a thread with its own context (:class:`~lff_bringup.params.client.ParamSession`), so blocking
  service calls never stall this node's executor.
- Bag tap (``tap``: the path of a :mod:`lff_bringup.bag.tap` file): the topics a composed control process
  hands over through shared memory are read from there by the writer thread and not subscribed over DDS
  (no DDS reader on the 1 kHz topics); their offered QoS and type hash still come from the graph's
  publisher info, so the bag is the one a DDS recording gives. Messages of a tapped topic that arrive
  before its publisher is seen wait (in memory) for it. The tap's counts (published, dropped by a full
  ring) go into the bag's ``custom_data`` (``lff.tap``) and the log.
- :meth:`RecorderNode.close` (called by ``destroy_node``, SIGINT, SIGTERM) finalises the bag: summary,
  indexes, statistics, the rosbag2 record and ``metadata.yaml``.
"""

from __future__ import annotations

import collections
import datetime as _dt
import importlib
import json
import os
import re
import signal
import threading
import time
from typing import Any, Callable

import rclpy
import yaml
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from lff_bringup.bag import BagError, BagWriter, MessageDefinitionSource, qos_dict
from lff_common.qos import RECORDER_SUB_QOS

__all__ = ["RecorderNode", "PARAMETERS_TOPIC", "ALWAYS_WITH_ALL_LFF", "import_message_type", "main"]

PARAMETERS_TOPIC = "/lff/recorder/parameters"
ALWAYS_WITH_ALL_LFF = ("/parameter_events", "/rosout")
_STRING_TYPE = "std_msgs/msg/String"
_BATCH = 256  # messages written per GIL hold of the writer thread
_TAP_BATCH = 4096  # tap records read per pass (the reader holds no GIL another loop needs: its own process)
_PARAM_PUB_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.TRANSIENT_LOCAL)


def import_message_type(type_name: str) -> type:
    """``pkg/msg/Name`` -> the generated Python class (needed by rclpy even for raw subscriptions)."""
    parts = type_name.split("/")
    if len(parts) != 3:
        raise ValueError(f"type name {type_name!r} is not pkg/msg/Name")
    module = importlib.import_module(f"{parts[0]}.{parts[1]}")
    return getattr(module, parts[2])


def _ns(duration: Any) -> int:
    return int(getattr(duration, "nanoseconds", duration))


def _offered(info: Any) -> dict[str, Any]:
    q = info.qos_profile
    return qos_dict(
        history=int(q.history), depth=int(q.depth), reliability=int(q.reliability), durability=int(q.durability),
        deadline_ns=_ns(q.deadline), lifespan_ns=_ns(q.lifespan), liveliness=int(q.liveliness),
        liveliness_lease_duration_ns=_ns(q.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(q.avoid_ros_namespace_conventions),
    )


def _descriptor(description: str, *, read_only: bool = True, floats: tuple[float, float] | None = None,
                ints: tuple[int, int] | None = None) -> ParameterDescriptor:
    d = ParameterDescriptor(description=description, read_only=read_only)
    if floats is not None:
        d.floating_point_range = [FloatingPointRange(from_value=floats[0], to_value=floats[1], step=0.0)]
    if ints is not None:
        d.integer_range = [IntegerRange(from_value=ints[0], to_value=ints[1], step=1)]
    return d


class RecorderNode(Node):
    """Records topics of the graph into a bag; see the module docstring. Never creates its own executor."""

    def __init__(
        self,
        node_name: str = "lff_recorder",
        *,
        bag: str | None = None,
        topics: list[str] | None = None,
        all_lff: bool | None = None,
        **kwargs: Any,
    ) -> None:
        overrides = list(kwargs.pop("parameter_overrides", []) or [])
        if bag is not None:
            overrides.append(Parameter("bag", value=str(bag)))
        if topics:  # an empty list override would become a BYTE_ARRAY; not declaring it means "none"
            overrides.append(Parameter("topics", Parameter.Type.STRING_ARRAY, [str(t) for t in topics]))
        if all_lff is not None:
            overrides.append(Parameter("all_lff", value=bool(all_lff)))
        super().__init__(node_name, parameter_overrides=overrides, **kwargs)
        self._declare()
        p = {n: self.get_parameter_or(n, Parameter(n, Parameter.Type.STRING_ARRAY, [])).value for n in (
            "bag", "topics", "all_lff", "exclude", "compression", "flush_period_s", "chunk_size_bytes",
            "discovery_period_s", "record_parameters", "parameter_timeout_s", "tap")}
        self._explicit = {self.resolve_topic_name(t) for t in (p["topics"] or []) if t}
        self._all_lff = bool(p["all_lff"])
        self._exclude = re.compile(p["exclude"]) if p["exclude"] else None
        if not self._explicit and not self._all_lff:
            raise ValueError("nothing to record: give topics or set all_lff")
        bag_dir = p["bag"] or f"lff_bag_{_dt.datetime.now().strftime('%Y_%m_%d-%H_%M_%S')}"
        self._use_sim_time = bool(self.get_parameter("use_sim_time").value)
        self._now_ns: Callable[[], int] = (lambda: self.get_clock().now().nanoseconds) if self._use_sim_time else time.time_ns

        self._lock = threading.Lock()
        self._writer = BagWriter(
            bag_dir, compression=p["compression"], chunk_size=int(p["chunk_size_bytes"]),
            flush_period_s=float(p["flush_period_s"]), definitions=MessageDefinitionSource(),
            custom_data={"lff.recorder": self.get_fully_qualified_name(), "lff.started": _dt.datetime.now().isoformat()},
        )
        self.bag_dir = self._writer.bag_dir
        self._queue: collections.deque[tuple[int, int, bytes]] = collections.deque()
        self._subs: dict[str, Any] = {}
        self._pub_counts: dict[str, int] = {}
        self._skipped: dict[str, str] = {}
        self._warned: set[str] = set()
        self._closed = False
        self._stop = threading.Event()
        self.max_queue = 0
        self._received = [0]  # messages taken by the subscriptions (executor thread only)
        self.writer_cpu_s = 0.0

        # the bag tap: tapped topics are read from shared memory, never subscribed over DDS
        self._tap: Any = None
        self._tap_cid: dict[int, int] = {}                           # tap topic index -> bag channel id
        self._tap_pending: dict[int, list[tuple[int, bytes]]] = {}    # records waiting for their publisher info
        self._tap_names: dict[str, int] = {}                          # tapped topic -> tap index
        self.tap_read = 0
        if p["tap"]:
            from lff_bringup.bag.tap import TapReader

            self._tap = TapReader(p["tap"])  # TapError (exit 2) when it is not there
            self._refresh_tap()

        # the parameter snapshots: a channel written directly (not subscribed) and a latched publisher
        self._param_cid: int | None = None
        self._param_pub = None
        if p["record_parameters"]:
            from std_msgs.msg import String

            self._String = String
            self._param_pub = self.create_publisher(String, PARAMETERS_TOPIC, _PARAM_PUB_QOS)
            with self._lock:
                self._param_cid = self._writer.add_topic(
                    PARAMETERS_TOPIC, _STRING_TYPE,
                    offered_qos_profiles=[qos_dict(history=1, depth=100, reliability=1, durability=1)])
            self._write_own_parameters()

        self._writer_thread = threading.Thread(target=self._write_loop, name="lff_recorder_writer", daemon=True)
        self._writer_thread.start()
        self._snapshot_thread: threading.Thread | None = None
        self._session: Any = None
        if p["record_parameters"]:
            self._snapshot_thread = threading.Thread(
                target=self._snapshot_loop, args=(float(p["parameter_timeout_s"]),),
                name="lff_recorder_params", daemon=True)
            self._snapshot_thread.start()
        self._discovery_timer = self.create_timer(float(p["discovery_period_s"]), self._discover)
        what = sorted(self._explicit) + (["all of /lff", *ALWAYS_WITH_ALL_LFF] if self._all_lff else [])
        self.get_logger().info(f"recording into {self.bag_dir} ({self._writer.relative_path}): {', '.join(what)}")
        self._discover()

    # ---------------------------------------------------------------- parameters
    def _declare(self) -> None:
        self.declare_parameter("bag", "", _descriptor(
            "Output bag directory (created; must not hold a bag). Empty: lff_bag_<date-time> in the working directory"))
        self.declare_parameter("topics", Parameter.Type.STRING_ARRAY, _descriptor(
            "Topics to record (besides all_lff); recorded once they have a publisher"))
        self.declare_parameter("all_lff", True, _descriptor(
            "Record every topic under /lff plus /parameter_events and /rosout"))
        self.declare_parameter("exclude", "", _descriptor("Regex of topic names not to record (empty: none)"))
        self.declare_parameter("compression", "zstd", _descriptor(
            "MCAP chunk compression: zstd, lz4 or none (rosbag2 reads all three)"))
        self.declare_parameter("flush_period_s", 0.5, _descriptor(
            "Close the open chunk and flush the file at least this often; bounds what kill -9 loses [s]",
            floats=(0.01, 1.0)))
        self.declare_parameter("chunk_size_bytes", 4 * 1024 * 1024, _descriptor(
            "Close a chunk earlier when it reaches this size [bytes]", ints=(4096, 1 << 30)))
        self.declare_parameter("discovery_period_s", 0.5, _descriptor(
            "Period of the graph scan for new topics and publishers [s]", floats=(0.05, 10.0)))
        self.declare_parameter("record_parameters", True, _descriptor(
            f"Write every node's parameters to {PARAMETERS_TOPIC} at start and when a node appears"))
        self.declare_parameter("parameter_timeout_s", 5.0, _descriptor(
            "Bound of each parameter service wait/call of the snapshot [s]", floats=(0.1, 60.0)))
        self.declare_parameter("tap", "", _descriptor(
            "Path of a bag tap file (lff_bringup.bag.tap) whose topics are read from shared memory instead of "
            "DDS (lff-bringup --compose sets it; empty: none)"))

    def _write_own_parameters(self) -> None:
        from lff_bringup.params.client import nest_parameters

        flat = {name: (param.value if param.value is not None else []) if name == "topics" else param.value
                for name, param in self._parameters.items()}
        self._emit_parameters(self.get_fully_qualified_name(), {"ros__parameters": nest_parameters(flat)})

    def _emit_parameters(self, node: str, body: dict[str, Any]) -> None:
        """Write one node's parameter document into the bag and publish it."""
        if self._param_cid is None or self._closed:
            return
        from rclpy.serialization import serialize_message

        msg = self._String(data=yaml.safe_dump({node: body}, sort_keys=True, default_flow_style=False))
        self._queue.append((self._param_cid, self._now_ns(), serialize_message(msg)))
        if self._param_pub is not None:
            try:
                self._param_pub.publish(msg)
            except Exception:  # noqa: BLE001 - the bag copy is what matters; publishing is a courtesy
                pass

    def _snapshot_loop(self, timeout: float) -> None:
        from lff_bringup.params.client import NodeNotFoundError, ParamSession

        own = self.get_fully_qualified_name()
        done: set[str] = {own}
        failures: dict[str, int] = {}
        session = ParamSession(timeout=timeout, domain_id=self.context.get_domain_id(),
                               node_name=f"_lff_recorder_params_{os.getpid()}")
        try:
            session.open()
        except Exception as exc:  # noqa: BLE001
            self.get_logger().error(f"parameter snapshot disabled: cannot open a parameter session: {exc}")
            return
        self._session = session
        try:
            while not self._stop.is_set():
                for name, ns in session.node.get_node_names_and_namespaces():
                    full = f"{ns.rstrip('/')}/{name}"
                    if name.startswith("_") or full in done or self._stop.is_set():
                        continue
                    try:
                        client = session.client(full)
                        try:
                            body = self._dump(client)
                        finally:
                            client.close()
                        self._emit_parameters(full, body)
                        done.add(full)
                        self.get_logger().info(f"recorded the parameters of {full}")
                    except NodeNotFoundError:
                        done.add(full)
                        self.get_logger().info(f"{full} has no parameter services; parameters not recorded")
                    except Exception as exc:  # noqa: BLE001 - timeouts, a node that went away, shutdown
                        if self._stop.is_set():
                            break
                        failures[full] = failures.get(full, 0) + 1
                        if failures[full] >= 3:
                            done.add(full)
                        self.get_logger().warning(f"parameters of {full} not recorded (try {failures[full]}/3): {exc}")
                self._stop.wait(1.0)
        except Exception as exc:  # noqa: BLE001 - the session's context was shut down under us
            if not self._stop.is_set():
                self.get_logger().error(f"parameter snapshot stopped: {exc}")
        finally:
            self._session = None
            session.close()

    @staticmethod
    def _dump(client: Any) -> dict[str, Any]:
        """``{"ros__parameters": {...}}`` of a node; declared-but-unset parameters (e.g. a STRING_ARRAY
        declared by type) are kept as null instead of failing the whole dump."""
        from lff_bringup.params.client import ParameterNotFoundError, nest_parameters, value_to_python

        names = client.list_parameters()
        unset: list[str] = []
        try:
            values = client.get_values(names) if names else {}
        except ParameterNotFoundError as exc:
            unset = [n for n in names if n in set(exc.names)]
            rest = [n for n in names if n not in set(exc.names)]
            values = client.get_values(rest) if rest else {}
        flat: dict[str, Any] = {n: value_to_python(v) for n, v in values.items()}
        flat.update({n: None for n in unset})
        return {"ros__parameters": nest_parameters(flat)}

    # ---------------------------------------------------------------- discovery
    def _wanted(self, topic: str) -> bool:
        if topic == PARAMETERS_TOPIC and self._param_cid is not None:
            return False  # written directly
        if topic in self._tap_names:
            return False  # read from the tap
        if self._exclude is not None and self._exclude.search(topic):
            return False
        if topic in self._explicit:
            return True
        if self._all_lff:
            return topic == "/lff" or topic.startswith("/lff/") or topic in ALWAYS_WITH_ALL_LFF
        return False

    def _refresh_tap(self) -> None:
        if self._tap is None:
            return
        with self._lock:
            for idx, (name, _type) in self._tap.refresh_topics().items():
                self._tap_names[name] = idx

    def _register_tapped(self, topic: str, type_name: str, infos: list[Any]) -> None:
        """Bag channel of a tapped topic, with the QoS and hash the graph reports for its publishers (as
        :meth:`_subscribe` does for a DDS topic); then the records that waited for it."""
        idx = self._tap_names[topic]
        type_hash = next((h for i in infos if (h := str(getattr(i, "topic_type_hash", "") or "")).startswith("RIHS01_")), "")
        with self._lock:
            try:
                cid = self._writer.add_topic(topic, type_name, offered_qos_profiles=[_offered(i) for i in infos],
                                             type_hash=type_hash)
            except BagError as exc:
                self._skipped[topic] = str(exc)
                self.get_logger().error(f"{topic}: {exc}")
                return
            self._tap_cid[idx] = cid
            for t, data in self._tap_pending.pop(idx, []):
                self._writer.write(cid, t, data)
        self.get_logger().info(f"recording {topic} [{type_name}] from the bag tap (shared memory, no DDS reader)")

    def _discover(self) -> None:
        if self._closed:
            return
        self._refresh_tap()
        for topic, types in self.get_topic_names_and_types():
            idx = self._tap_names.get(topic)
            if idx is not None:
                if idx not in self._tap_cid and topic not in self._skipped:
                    infos = [i for i in self.get_publishers_info_by_topic(topic)]
                    if infos and len(set(types)) == 1:
                        self._register_tapped(topic, types[0], infos)
                continue
            if topic in self._subs:
                self._check_new_publishers(topic)
                continue
            if topic in self._skipped or not self._wanted(topic):
                continue
            if len(set(types)) != 1:
                self._warn_once(topic, f"{topic}: several types in the graph {types}; not recorded until one remains")
                continue
            infos = [i for i in self.get_publishers_info_by_topic(topic)]
            if not infos:
                continue  # subscribers only: wait for a publisher (its QoS and type hash)
            self._subscribe(topic, types[0], infos)

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self.get_logger().warning(text)

    def _check_new_publishers(self, topic: str) -> None:
        n = self.count_publishers(topic)
        if n <= self._pub_counts.get(topic, 0):
            self._pub_counts[topic] = n
            return
        self._pub_counts[topic] = n
        sub = self._subs[topic]
        reliable = sub.qos_profile.reliability == ReliabilityPolicy.RELIABLE
        for info in self.get_publishers_info_by_topic(topic):
            if reliable and info.qos_profile.reliability != ReliabilityPolicy.RELIABLE:
                self._warn_once(f"qos:{topic}", f"{topic}: a BEST_EFFORT publisher appeared after the recorder "
                                "subscribed RELIABLE; its messages are not recorded")

    def _subscribe(self, topic: str, type_name: str, infos: list[Any]) -> None:
        try:
            msg_type = import_message_type(type_name)
        except (ImportError, AttributeError, ValueError) as exc:
            self._skipped[topic] = str(exc)
            self.get_logger().error(f"{topic}: cannot import {type_name} ({exc}); not recorded")
            return
        reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
        latched = all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=RECORDER_SUB_QOS.depth,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
        )
        if not reliable:
            self.get_logger().warning(f"{topic}: a publisher is BEST_EFFORT; recording best effort (losses possible)")
        type_hash = ""
        for i in infos:
            h = str(getattr(i, "topic_type_hash", "") or "")
            if h.startswith("RIHS01_"):
                type_hash = h
                break
        try:
            with self._lock:
                cid = self._writer.add_topic(topic, type_name, offered_qos_profiles=[_offered(i) for i in infos],
                                             type_hash=type_hash)
        except BagError as exc:
            self._skipped[topic] = str(exc)
            self.get_logger().error(f"{topic}: {exc}")
            return
        append = self._queue.append
        now = self._now_ns
        received = self._received

        def callback(data: bytes, _cid: int = cid, _append: Callable[[Any], None] = append,
                     _now: Callable[[], int] = now, _rx: list[int] = received) -> None:
            _append((_cid, _now(), data))
            _rx[0] += 1

        self._subs[topic] = self.create_subscription(msg_type, topic, callback, qos, raw=True)
        self._pub_counts[topic] = len(infos)
        self.get_logger().info(f"recording {topic} [{type_name}] ({'reliable' if reliable else 'best effort'}"
                               f"{', transient local' if latched else ''})")

    # ---------------------------------------------------------------- writing
    def _write_loop(self) -> None:
        try:
            self._write_loop_inner()
        finally:
            self.writer_cpu_s = time.thread_time()

    def _drain_tap(self, max_records: int = _TAP_BATCH) -> int:
        """Write up to ``max_records`` tap records (those of a topic without its publisher info yet wait)."""
        tap = self._tap
        if tap is None or tap.pending == 0:
            return 0
        n = 0
        with self._lock:
            w, cids = self._writer, self._tap_cid
            for idx, t, data in tap.read(max_records):
                cid = cids.get(idx)
                if cid is None:
                    self._tap_pending.setdefault(idx, []).append((t, data))
                else:
                    w.write(cid, t, data)
                n += 1
            w.tick()
        self.tap_read += n
        return n

    def _write_loop_inner(self) -> None:
        q = self._queue
        w = self._writer
        while True:
            stopping = self._stop.is_set()
            tapped = self._drain_tap()
            n = len(q)
            if n > self.max_queue:
                self.max_queue = n
            if n == 0:
                if tapped:
                    continue
                if stopping:
                    return
                with self._lock:
                    w.tick()
                self._stop.wait(0.01)
                continue
            with self._lock:
                for _ in range(min(n, _BATCH)):
                    cid, t, data = q.popleft()
                    w.write(cid, t, data)
                w.tick()
            time.sleep(0)  # let the executor thread (and composed nodes) have the GIL

    # ---------------------------------------------------------------- status / end
    @property
    def received(self) -> int:
        """Messages taken from DDS so far (all topics)."""
        return self._received[0]

    def drain(self, executor: Any, *, quiet_s: float = 0.1, max_s: float = 2.0) -> None:
        """Before :meth:`close`: spin ``executor`` until no message arrived for ``quiet_s`` (at most
        ``max_s``), so what DDS already holds for the subscriptions is taken, not dropped with them."""
        deadline = time.monotonic() + max_s
        last = self.received
        quiet_until = time.monotonic() + quiet_s
        while time.monotonic() < min(deadline, quiet_until):
            executor.spin_once(timeout_sec=0.02)
            if self.received != last:
                last = self.received
                quiet_until = time.monotonic() + quiet_s

    @property
    def recorded_topics(self) -> list[str]:
        """Topics subscribed so far."""
        return sorted(self._subs)

    def counts(self) -> dict[str, int]:
        """Messages written per topic so far (not counting the queue)."""
        with self._lock:
            return {t.name: t.message_count for t in self._writer.topics.values()}

    def close(self) -> dict[str, Any] | None:
        """Stop recording and finalise the bag (idempotent); returns the bag metadata."""
        if self._closed:
            return None
        self._closed = True
        try:
            self._discovery_timer.cancel()
        except Exception:  # noqa: BLE001
            pass
        for sub in list(self._subs.values()):
            try:
                self.destroy_subscription(sub)
            except Exception:  # noqa: BLE001
                pass
        self._stop.set()
        session = self._session
        if session is not None and session.context is not None:
            try:  # wakes a parameter call in progress (its waits check context.ok())
                session.context.try_shutdown()
            except Exception:  # noqa: BLE001
                pass
        if self._snapshot_thread is not None:
            self._snapshot_thread.join(timeout=10.0)
        self._writer_thread.join(timeout=60.0)
        tap_note = ""
        if self._tap is not None:
            while self._drain_tap():  # what the producer wrote up to now (bringup closes the tap first)
                pass
            self._refresh_tap()
            with self._lock:
                for idx in list(self._tap_pending):  # a publisher never seen in the graph: QoS unknown
                    name = next(n for n, i in self._tap_names.items() if i == idx)
                    cid = self._writer.add_topic(name, self._tap.topics[idx][1])
                    self._tap_cid[idx] = cid
                    for t, data in self._tap_pending.pop(idx):
                        self._writer.write(cid, t, data)
            st = self._tap.stats()
            st["read"] = self.tap_read
            st["producer_closed"] = self._tap.closed
            self._writer.custom_data["lff.tap"] = json.dumps(st, sort_keys=True)
            tap_note = (f"; tap: {st['read']} of {st['published']} published messages read, {st['dropped']} dropped"
                        + ("" if st["producer_closed"] else ", producer still open"))
            if st["dropped"]:
                self.get_logger().error(f"bag tap: the ring was full, {st['dropped']} messages dropped")
            self._tap.close()
        with self._lock:
            while self._queue:  # the writer thread did not drain (timeout): finish here
                cid, t, data = self._queue.popleft()
                self._writer.write(cid, t, data)
            meta = self._writer.close()
        self.get_logger().info(
            f"bag {self.bag_dir} finalised: {meta['message_count']} messages on "
            f"{len(meta['topics_with_message_count'])} topics, {meta['duration']['nanoseconds'] / 1e9:.2f} s "
            f"(max queue {self.max_queue}, writer thread CPU {self.writer_cpu_s:.2f} s){tap_note}")
        return meta

    def destroy_node(self) -> None:
        try:
            self.close()
        finally:
            super().destroy_node()


def _install_stop_handler() -> threading.Event:
    """SIGINT/SIGTERM set a flag the spin loop checks (EventsExecutor.spin() ignores them, PLATFORM.md)."""
    stop = threading.Event()
    if threading.current_thread() is threading.main_thread():
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, lambda *_: stop.set())
    return stop


def run(node_factory: Callable[[], RecorderNode], args: list[str] | None = None) -> int:
    """Init rclpy, create the recorder, spin it on an EventsExecutor until SIGINT/SIGTERM, finalise."""
    from rclpy.experimental import EventsExecutor

    from rclpy.signals import SignalHandlerOptions

    stop = _install_stop_handler()
    # our handler sets the flag; rclpy's own would shut every context down before the bag is finalised
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node: RecorderNode | None = None
    executor = None
    rc = 0
    try:
        from lff_bringup.bag.tap import TapError

        try:
            node = node_factory()
        except (BagError, TapError, ValueError) as exc:
            print(f"lff-recorder: {exc}", flush=True)
            return 2
        executor = EventsExecutor()
        executor.add_node(node)
        while rclpy.ok() and not stop.is_set():
            executor.spin_once(timeout_sec=0.1)
        if rclpy.ok():
            node.drain(executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            try:
                node.close()
            except Exception as exc:  # noqa: BLE001
                print(f"lff-recorder: finalising the bag failed: {exc}", flush=True)
                rc = 1
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return rc


def main(args: list[str] | None = None) -> None:
    """``lff-recorder [--ros-args -p bag:=DIR -p all_lff:=true -p topics:="['/a']" ...]``."""
    raise SystemExit(run(RecorderNode, args))


if __name__ == "__main__":
    main()
