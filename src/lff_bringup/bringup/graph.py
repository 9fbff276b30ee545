"""The lff node graph as bringup sees it: which nodes exist, where their classes live, which side
(master / slave / channel host) each belongs to, the key topics that must be matched before a run, the
``--method`` names, and the helpers that build the nodes.

Two ways to run a node, the same class either way:
- :class:`ComposedGraph`: several nodes in one process on one executor (``rclpy.experimental.EventsExecutor``
  by default) and a private :class:`rclpy.context.Context` (the fast layout on one machine, PLATFORM.md).
- ``python -m lff_bringup.bringup.graph run NODE [--stats-out FILE] --ros-args ...``: one node alone in its own
  process (bringup ``--isolate``). It is the node module's ``main()`` plus what the supervisor needs: the
  SIGINT/SIGTERM stop flag, the ``spin_once`` loop (``EventsExecutor.spin()`` ignores signals), the
  node's ``stats()`` (and trace, when asked) written as JSON/npz at exit, and an exit code that says
  why the process ended (:data:`EXIT_CALLBACK_ERROR` when a callback raised).

Failures in composition: a callback exception surfaces from ``spin_once``; :func:`node_of_exception`
names the node from the traceback (the innermost frame whose ``self`` is one of the composed nodes).
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

__all__ = [
    "NodeSpec",
    "NODES",
    "RECORDER",
    "SIDES",
    "METHODS",
    "KEY_TOPICS",
    "EXIT_CALLBACK_ERROR",
    "EXIT_STARTUP_ERROR",
    "FAULT_ENV",
    "method_overrides",
    "nodes_for",
    "ros_parameters",
    "ComposedGraph",
    "NodeFailure",
    "node_of_exception",
    "load_class",
]

# Exit codes of ``python -m lff_bringup.bringup.graph run`` (the supervisor reports them by name).
EXIT_CALLBACK_ERROR = 70   # a node callback raised
EXIT_STARTUP_ERROR = 71    # the node could not be constructed (bad parameters, import error)

# Test hook: "NODE:SECONDS" makes one timer callback of NODE raise RuntimeError after SECONDS of spinning
# (compose and isolate alike). Used by test/test_bringup.py; never set in production.
FAULT_ENV = "LFF_BRINGUP_INJECT_FAULT"


@dataclass(frozen=True)
class NodeSpec:
    """One node of the graph.

    name: default node name (and its section in config/lff.yaml).
    class_path: ``module:Class`` of the rclpy Node subclass.
    module: module run with ``python -m`` to start the node alone (its ``main()``).
    side: ``master`` (operator host), ``slave`` (robot host) or ``channel`` (where delay is emulated).
    sim_only: only in ``--mode sim`` (replaced by a device driver in hardware mode).
    """

    name: str
    class_path: str
    module: str
    side: str
    sim_only: bool = False
    config_key: str = ""

    @property
    def key(self) -> str:
        return self.config_key or self.name


NODES: dict[str, NodeSpec] = {
    spec.name: spec
    for spec in (
        NodeSpec("master_device_sim", "lff_master.master_device_sim_node:MasterDeviceSimNode",
                 "lff_master.master_device_sim_node", "master", sim_only=True),
        NodeSpec("master_controller", "lff_master.master_controller_node:MasterControllerNode",
                 "lff_master.master_controller_node", "master"),
        NodeSpec("channel", "lff_channel.channel_node:ChannelNode", "lff_channel.channel_node", "channel"),
        NodeSpec("slave", "lff_slave.slave_node:SlaveNode", "lff_slave.slave_node", "slave"),
    )
}
RECORDER = NodeSpec("lff_recorder", "lff_bringup.bag.recorder_node:RecorderNode", "lff_bringup.bag.recorder_node", "all")
SIDES = ("master", "slave", "channel")

# --method NAME -> (gain.schedule, passivity.method) of master_controller.
METHODS: dict[str, tuple[str, str]] = {
    "noff": ("none", "none"),                 # Fig. 6: no local force feedback
    "const": ("constant", "none"),            # Fig. 7: constant alpha
    "logistic_none": ("logistic", "none"),    # Fig. 12: varying alpha, unpassivated
    "model_based": ("logistic", "model_based"),  # Fig. 13: eq. 9
    "tdpa": ("logistic", "tdpa"),             # Fig. 14: the proposed method (eq. 10-11), the default
}
DEFAULT_METHOD = "tdpa"


def method_overrides(method: str) -> dict[str, Any]:
    """``--method`` to master_controller parameter overrides; ``SCHEDULE/PASSIVITY`` is accepted too
    (validated later with the rest of the config)."""
    if method in METHODS:
        schedule, passivity = METHODS[method]
    elif method.count("/") == 1 and all(method.split("/")):
        schedule, passivity = method.split("/")
    else:
        names = ", ".join(METHODS)
        raise ValueError(f"unknown --method {method!r}: one of {names}, or SCHEDULE/PASSIVITY (e.g. linear/tdpa)")
    return {"gain.schedule": schedule, "passivity.method": passivity}


def nodes_for(mode: str, only: Iterable[str] | None = None) -> list[NodeSpec]:
    """Nodes started for ``mode`` (sim|hardware), restricted to the sides in ``only`` (None = all)."""
    sides = set(only) if only else set(SIDES)
    bad = sides - set(SIDES)
    if bad:
        raise ValueError(f"--only: unknown side(s) {', '.join(sorted(bad))}; one or more of {', '.join(SIDES)}")
    return [s for s in NODES.values() if s.side in sides and not (s.sim_only and mode != "sim")]


# Start order (downstream first; the device sim, which drives the trajectory, last).
START_ORDER = ("slave", "channel", "master_controller", "master_device_sim")
# --split: two processes on a 2-core machine, each composing its share on one EventsExecutor (balanced
# by the measured per-node cost: device sim + controller | channel + slave).
SPLIT_GROUPS = (("master_device_sim", "master_controller"), ("channel", "slave"))


def make_groups(layout: str, nodes: Sequence[NodeSpec], spec: str | None = None) -> list[list[NodeSpec]]:
    """Processes of a layout: compose -> [], isolate -> one per node, split -> SPLIT_GROUPS, or ``spec``
    ("a+b,c+d"). Every started node is in exactly one group; groups are in start order."""
    by_name = {n.name: n for n in nodes}
    if spec:
        groups = [[x.strip() for x in part.split("+") if x.strip()] for part in spec.split(",") if part.strip()]
        flat = [x for g in groups for x in g]
        unknown = [x for x in flat if x not in by_name]
        if unknown:
            raise ValueError(f"--groups: {', '.join(unknown)} not started here (nodes: {', '.join(by_name)})")
        dup = {x for x in flat if flat.count(x) > 1}
        if dup:
            raise ValueError(f"--groups: {', '.join(sorted(dup))} in more than one group")
        groups += [[x] for x in by_name if x not in flat]
    elif layout == "compose":
        return []
    elif layout == "isolate":
        groups = [[x] for x in by_name]
    elif layout == "split":
        groups = [[x for x in g if x in by_name] for g in SPLIT_GROUPS]
        groups = [g for g in groups if g]
    else:
        raise ValueError(f"unknown layout {layout!r}")
    key = lambda name: START_ORDER.index(name) if name in START_ORDER else -1  # noqa: E731
    out = [[by_name[x] for x in sorted(g, key=key)] for g in groups]
    return sorted(out, key=lambda g: min(key(s.name) for s in g))


# ------------------------------------------------------------------------------------------- topics
# Default topic names (before remapping). The channel's are its own defaults; the nodes' are their
# documented defaults. Each key topic has the node that publishes it and the nodes that subscribe it:
# bringup waits until every endpoint of every key topic of the started graph is seen in the graph.
T_FT = "/lff/master/ft_wrench"            # F_h (device sim or device driver; types.ft_wrench in hardware mode)
T_TWIST = "/lff/master/device_twist"      # V_m (device sim or device driver; types.device_twist)
T_CMD = "/lff/master/force_command"       # actuator command (to device sim or driver; types.force_command)
T_MASTER_STATE = "/lff/master/state"      # lff_interfaces/MasterState
T_SLAVE_STATE = "/lff/slave/state"        # lff_interfaces/SlaveState
T_TARGET = "/lff/operator/target"         # lff_interfaces/OperatorTarget (sim only)
T_SLAVE_CMD = "/lff/slave/command_wrench"  # WrenchStamped coupling force to the slave robot driver (hardware)
T_SLAVE_TWIST = "/lff/slave/robot_twist"  # Twist of the slave robot (hardware)
T_SLAVE_WRENCH = "/lff/slave/robot_wrench"  # WrenchStamped measured F_e at the slave F/T sensor (hardware)
T_POSITION = "/lff/master/device_position"  # measured device position (hardware, types.device_position)
T_SLAVE_POSITION = "/lff/slave/robot_position"  # measured robot position (hardware, types.robot_position)
T_SLAVE_POSE_CMD = "/lff/slave/command_pose"  # PoseStamped reference to the slave robot (hardware, command pose)


@dataclass(frozen=True)
class KeyTopic:
    topic: str
    publisher: str                      # node name (or "driver" in hardware mode)
    subscribers: tuple[str, ...]


# Channel outputs each node must subscribe before a run (the data its control law cannot do without).
# Anything else a node subscribes is checked from the graph: its publisher must be there too.
CHANNEL_CONSUMERS = {
    "/lff/slave/from_master/twist": ("slave",),
    "/lff/slave/from_master/energy": ("slave",),
    "/lff/master/from_slave/wrench": ("master_controller",),
    "/lff/master/from_slave/coupling_wrench": ("master_controller",),
    "/lff/master/from_slave/energy": ("master_controller",),
}


def _channel_topics() -> list[KeyTopic]:
    try:
        from lff_channel.params import DEFAULT_TOPICS
    except ImportError:  # pragma: no cover
        return []
    out = []
    for direction, (inputs, outputs) in DEFAULT_TOPICS.items():
        src = "master_controller" if direction == "forward" else "slave"
        for a, b in zip(inputs, outputs):
            out.append(KeyTopic(a, src, ("channel",)))
            out.append(KeyTopic(b, "channel", CHANNEL_CONSUMERS.get(b, ())))
    return out


def key_topics(mode: str) -> list[KeyTopic]:
    topics = [
        KeyTopic(T_FT, "master_device_sim" if mode == "sim" else "driver", ("master_controller",)),
        KeyTopic(T_TWIST, "master_device_sim" if mode == "sim" else "driver", ("master_controller",)),
        KeyTopic(T_CMD, "master_controller", ("master_device_sim",) if mode == "sim" else ()),
    ]
    if mode == "hardware":
        topics += [
            KeyTopic(T_SLAVE_TWIST, "driver", ("slave",)),
            KeyTopic(T_SLAVE_WRENCH, "driver", ("slave",)),
        ]
    return topics + _channel_topics()


KEY_TOPICS = key_topics("sim")


# ------------------------------------------------------------------------------------------- params
# Replace a node's class without touching this table: "NAME=module:Class[,NAME=module:Class...]" (e.g. a
# device driver written as a node class, or a test double). Read by compose and isolate alike.
CLASS_ENV = "LFF_BRINGUP_NODE_CLASSES"


def class_path(spec: NodeSpec) -> str:
    for item in os.environ.get(CLASS_ENV, "").split(","):
        name, _, path = item.strip().partition("=")
        if name == spec.name and ":" in path:
            return path
    return spec.class_path


def load_class(spec: NodeSpec) -> type:
    module, _, cls = class_path(spec).partition(":")
    return getattr(importlib.import_module(module), cls)


def _spec_table(node: str) -> dict[str, Any]:
    from ..config import NODE_SPECS

    return {s.name: s for s in NODE_SPECS.get(node, [])}


def changed_values(node: str, values: Mapping[str, Any]) -> dict[str, Any]:
    """The values that differ from the spec defaults (the node declares those defaults itself).

    Passing only these keeps bringup robust against a node declaring a parameter with another type
    than its spec (e.g. an INTEGER the spec types as double) or leaving it unset by default."""
    table = _spec_table(node)
    return {k: v for k, v in values.items() if k not in table or table[k].default != v}


def ros_parameters(node: str, values: Mapping[str, Any], *, only_changed: bool = True) -> list[Any]:
    """rclpy Parameters for ``parameter_overrides``, typed by the spec (not by Python's guess)."""
    from rclpy.parameter import Parameter

    table = _spec_table(node)
    kinds = {
        "bool": Parameter.Type.BOOL, "int": Parameter.Type.INTEGER, "double": Parameter.Type.DOUBLE,
        "string": Parameter.Type.STRING, "string_array": Parameter.Type.STRING_ARRAY,
        "integer_array": Parameter.Type.INTEGER_ARRAY, "double_array": Parameter.Type.DOUBLE_ARRAY,
    }
    chosen = changed_values(node, values) if only_changed else dict(values)
    out = []
    for name, value in chosen.items():
        spec = table.get(name)
        if spec is None:
            out.append(Parameter(name, value=value))
            continue
        kind = kinds[spec.kind]
        if kind == Parameter.Type.DOUBLE:
            value = float(value)
        elif kind == Parameter.Type.DOUBLE_ARRAY:
            value = [float(x) for x in value]
        out.append(Parameter(name, kind, value))
    return out


# ------------------------------------------------------------------------------------------- failures
class NodeFailure(RuntimeError):
    """A node's callback raised (compose) or its process died (isolate)."""

    def __init__(self, node: str, reason: str, exc: BaseException | None = None) -> None:
        super().__init__(f"node {node!r} failed: {reason}")
        self.node = node
        self.reason = reason
        self.exc = exc


def node_of_exception(exc: BaseException, nodes: Mapping[str, Any]) -> str | None:
    """Name of the composed node whose code raised ``exc``: the innermost traceback frame whose
    ``self`` (or a closure variable bound to a node) is one of ``nodes`` (name -> Node)."""
    by_id = {id(node): name for name, node in nodes.items()}
    found: str | None = None
    tb: TracebackType | None = exc.__traceback__
    while tb is not None:
        frame_locals = tb.tb_frame.f_locals
        obj = frame_locals.get("self")
        if obj is not None and id(obj) in by_id:
            found = by_id[id(obj)]
        else:
            for value in frame_locals.values():
                if id(value) in by_id:
                    found = by_id[id(value)]
                    break
        tb = tb.tb_next
    return found


def _fault_request(node: str) -> float | None:
    raw = os.environ.get(FAULT_ENV, "")
    if not raw:
        return None
    name, _, after = raw.partition(":")
    if name != node:
        return None
    try:
        return float(after or 0.0)
    except ValueError:
        return 0.0


def arm_fault(node: Any, node_name: str) -> bool:
    """Test hook (:data:`FAULT_ENV`): after the requested time, the node's first timer raises in its own
    callback (so the traceback names the node's code). Returns True when armed."""
    after = _fault_request(node_name)
    if after is None:
        return False
    timers = list(getattr(node, "timers", []))
    if not timers:
        return False
    timer = timers[0]
    original = timer.callback
    t_arm = time.monotonic()

    def faulty(*args: Any, **kwargs: Any) -> Any:
        if time.monotonic() - t_arm >= after:
            raise RuntimeError(f"injected fault in {node_name} ({FAULT_ENV})")
        return original(*args, **kwargs)

    # bind to the node so the traceback's innermost frame has ``self`` = the node
    timer.callback = _BoundFault(node, faulty)
    return True


class _BoundFault:
    def __init__(self, node: Any, fn: Callable[..., Any]) -> None:
        self.node = node
        self.fn = fn

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        self_ = self.node  # noqa: F841  (a frame-local that names the node in the traceback)
        return self.fn(*args, **kwargs)


# ------------------------------------------------------------------------------------------- compose
def freeze_gc() -> None:
    """After start-up: move every object alive now (modules, rclpy, the nodes) into the GC's permanent
    generation, so a later full collection scans only what the run allocates (a full collection over
    everything costs tens of ms: a missed tick burst at 1 kHz)."""
    import gc

    gc.collect()
    gc.freeze()


def make_executor(kind: str, context: Any) -> Any:
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    if kind == "single":
        from rclpy.executors import SingleThreadedExecutor

        return SingleThreadedExecutor(context=context)
    raise ValueError(f"unknown executor {kind!r} (events|single)")


class ComposedGraph:
    """Nodes built in this process on one executor and a private Context (like a component container).

    ``ComposedGraph(domain_id=..., ros_args=[...])``; ``add(spec, values)`` constructs one node with its
    resolved parameters as ``parameter_overrides``; ``spin_once`` raises :class:`NodeFailure` naming the
    node whose callback raised; ``close()`` destroys everything (idempotent).
    """

    def __init__(self, *, domain_id: int | None = None, ros_args: Sequence[str] = (), executor: str = "events") -> None:
        import rclpy
        from rclpy.context import Context

        self.context = Context()
        args = ["lff-bringup", "--ros-args", *ros_args] if ros_args else None
        kwargs: dict[str, Any] = {"context": self.context, "args": args}
        if domain_id is not None:
            kwargs["domain_id"] = int(domain_id)
        # Signal handlers stay with the caller (bringup installs its own stop flag).
        from rclpy.signals import SignalHandlerOptions

        rclpy.init(signal_handler_options=SignalHandlerOptions.NO, **kwargs)
        self.executor_kind = executor
        self.executor = make_executor(executor, self.context)
        self.nodes: dict[str, Any] = {}
        self._closed = False

    def add(self, spec: NodeSpec, values: Mapping[str, Any] | None = None, *, name: str | None = None,
            extra_params: Sequence[Any] = ()) -> Any:
        cls = load_class(spec)
        node_name = name or spec.name
        params = ros_parameters(spec.key, values or {}) + list(extra_params)
        try:
            node = cls(node_name=node_name, context=self.context, parameter_overrides=params)
        except Exception as exc:
            raise NodeFailure(node_name, f"construction failed: {type(exc).__name__}: {exc}", exc) from exc
        self.add_node(node_name, node)
        return node

    def add_node(self, name: str, node: Any) -> None:
        self.nodes[name] = node
        self.executor.add_node(node)
        arm_fault(node, name)

    def ok(self) -> bool:
        return self.context.ok()

    def spin_once(self, timeout_sec: float = 0.1) -> None:
        try:
            self.executor.spin_once(timeout_sec=timeout_sec)
        except Exception as exc:  # a node callback raised
            from rclpy.executors import ExternalShutdownException

            if isinstance(exc, ExternalShutdownException):
                raise
            name = node_of_exception(exc, self.nodes) or "unknown node"
            raise NodeFailure(name, f"callback raised {type(exc).__name__}: {exc}", exc) from exc

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self.executor.shutdown()
        except Exception:  # noqa: BLE001  (best effort at teardown)
            pass
        for node in reversed(list(self.nodes.values())):
            try:
                node.destroy_node()
            except Exception:  # noqa: BLE001
                pass
        self.context.try_shutdown()


# ------------------------------------------------------------------------------------------- stats
def jsonable(value: Any) -> Any:
    """Stats dicts to JSON (numpy scalars/arrays, NaN -> null)."""
    try:
        import numpy as np
    except ImportError:  # pragma: no cover
        np = None  # type: ignore[assignment]
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if np is not None and isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if np is not None and isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    return str(value)


def node_stats(node: Any) -> dict[str, Any]:
    fn = getattr(node, "stats", None)
    if fn is None:
        return {}
    try:
        return dict(fn())
    except Exception as exc:  # noqa: BLE001
        return {"error": f"stats() raised {type(exc).__name__}: {exc}"}


def cpu_seconds(pid: int | None = None) -> float:
    """User + system CPU time of a process [s] (``/proc/<pid>/stat``; own process via getrusage)."""
    if pid is None:
        import resource

        r = resource.getrusage(resource.RUSAGE_SELF)
        return r.ru_utime + r.ru_stime
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return math.nan
    fields = text.rsplit(")", 1)[1].split()
    ticks = os.sysconf("SC_CLK_TCK")
    return (int(fields[11]) + int(fields[12])) / ticks


# ------------------------------------------------------------------------------------------- runner
def _install_stop_flag() -> threading.Event:
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    return stop


def run_node(argv: Sequence[str] | None = None) -> int:
    """``python -m lff_bringup.bringup.graph run NODE[,NODE...] [--stats-out F] [--status-out F] [--trace-out F]
    [--executor K] [--ros-args ...]``: one node (isolate) or a group of nodes (split) on one executor in
    this process; returns the exit code (0 clean stop, EXIT_CALLBACK_ERROR, EXIT_STARTUP_ERROR).

    ``--stats-out``: ``{node: stats()}`` as JSON at exit. ``--status-out``: ``{"node": ..., "reason": ...}``
    when a node failed, so the supervisor can name the node inside a group. ``--trace-out``: the nodes'
    ``trace()`` as one .npz (keys ``node/field``)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args: list[str] = []
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        argv, ros_args = argv[:i], argv[i:]
    p = argparse.ArgumentParser(prog="python -m lff_bringup.bringup.graph run")
    p.add_argument("nodes", help="node name(s), comma separated: " + ", ".join([*NODES, RECORDER.name]))
    p.add_argument("--name", default=None, help="node name (one node only; default: the table's)")
    p.add_argument("--stats-out", type=Path, default=None)
    p.add_argument("--status-out", type=Path, default=None)
    p.add_argument("--trace-out", type=Path, default=None)
    p.add_argument("--trace-samples", type=int, default=200_000)
    p.add_argument("--executor", default="events", choices=("events", "single"))
    p.add_argument("--rt-priority", type=int, default=0, metavar="N",
                   help="SCHED_FIFO N for this process's control thread (set once the nodes exist; 0: off)")
    a = p.parse_args(argv)
    table = {**NODES, RECORDER.name: RECORDER}
    names = [n.strip() for n in a.nodes.split(",") if n.strip()]
    bad = [n for n in names if n not in table]
    if bad or not names:
        p.error(f"unknown node(s) {bad}; known: {', '.join(table)}")
    if a.name and len(names) > 1:
        p.error("--name is for one node only")

    def status(node: str, reason: str) -> None:
        print(f"[lff-node] {node}: {reason}", file=sys.stderr, flush=True)
        if a.status_out is not None:
            try:
                a.status_out.write_text(json.dumps({"node": node, "reason": reason}))
            except OSError:
                pass

    stop = _install_stop_flag()
    from lff_common.realtime import reset_inherited_realtime

    reset_inherited_realtime()  # DDS threads SCHED_OTHER; --rt-priority promotes the control thread below
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(args=["lff_node", *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    nodes: dict[str, Any] = {}
    executor = None
    code = 0
    try:
        for name in names:
            spec = table[name]
            try:
                node = load_class(spec)(node_name=a.name or spec.name)
            except Exception as exc:  # noqa: BLE001
                traceback.print_exc()
                status(a.name or spec.name, f"construction failed: {type(exc).__name__}: {exc}")
                return EXIT_STARTUP_ERROR
            nodes[node.get_name()] = node
            if a.trace_out is not None and hasattr(node, "enable_trace"):
                node.enable_trace(a.trace_samples)
            arm_fault(node, node.get_name())
        executor = make_executor(a.executor, rclpy.get_default_context())
        for node in nodes.values():
            executor.add_node(node)
        if a.rt_priority:  # this thread spins (and starts the executor's timer thread); DDS threads stay as they are
            from lff_common.realtime import RealtimeError, make_control_thread_realtime, make_receive_threads_realtime

            try:
                rt = make_control_thread_realtime(a.rt_priority)
                rx = make_receive_threads_realtime(max(1, a.rt_priority - 1))
            except RealtimeError as exc:
                status(next(iter(nodes)), str(exc))
                return EXIT_STARTUP_ERROR
            print(f"[lff-node] {','.join(nodes)}: SCHED_FIFO {rt['priority']} on the control thread "
                  f"(tid {rt['tid']}), {len(rx)} DDS receive and event threads one below, the other DDS threads "
                  "SCHED_OTHER", file=sys.stderr, flush=True)
        freeze_gc()
        rt_guard = None
        if a.rt_priority:
            from lff_common.realtime import RtBudgetGuard

            rt_guard = RtBudgetGuard()
        while rclpy.ok() and not stop.is_set():
            try:
                executor.spin_once(timeout_sec=0.1)
                if rt_guard is not None and (why := rt_guard.update()):  # a loop that needs a whole core
                    print(f"[lff-node] {','.join(nodes)}: WARNING: real-time scheduling off: {why}", file=sys.stderr,
                          flush=True)
            except ExternalShutdownException:
                break
            except Exception as exc:  # noqa: BLE001
                traceback.print_exc()
                who = node_of_exception(exc, nodes) or (next(iter(nodes)) if len(nodes) == 1 else "unknown node")
                status(who, f"callback raised {type(exc).__name__}: {exc}")
                code = EXIT_CALLBACK_ERROR
                break
        if rclpy.ok():  # the command fades to zero while the loop still ticks, before anything is torn down
            from lff_common.node_support import stop_while_ticking

            stop_while_ticking(list(nodes.values()), lambda t: executor.spin_once(timeout_sec=t),
                               "signal" if stop.is_set() else "node failure")
    finally:
        if a.stats_out is not None and nodes:
            try:
                a.stats_out.write_text(json.dumps(jsonable({n: node_stats(x) for n, x in nodes.items()})))
            except OSError:
                pass
        if a.trace_out is not None and nodes:
            try:
                import numpy as np

                np.savez(a.trace_out, **{f"{n}/{k}": v for n, x in nodes.items() if hasattr(x, "trace")
                                         for k, v in x.trace().items()})
            except Exception:  # noqa: BLE001
                traceback.print_exc()
        if executor is not None:
            executor.shutdown()
        for node in reversed(list(nodes.values())):
            try:
                node.destroy_node()
            except Exception:  # noqa: BLE001
                traceback.print_exc()
        rclpy.try_shutdown()
    return code


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["run"]:
        return run_node(argv[1:])
    if argv[:1] in (["list"], []):
        for spec in NODES.values():
            print(f"{spec.name:20s} side={spec.side:8s} class={spec.class_path}  (-m {spec.module})")
        return 0
    print("usage: python -m lff_bringup.bringup.graph run NODE [...] --ros-args ... | list", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
