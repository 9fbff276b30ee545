"""``lff-bringup``: start the lff graph from one YAML without ``ros2 launch`` (docs/bringup.md).

    lff-bringup [--config FILE] [--mode sim|hardware] [--method NAME] [--duration S] [--record DIR]
                [--domain-id N] [--compose|--isolate] [--only master|slave|channel[,..]]
                [--set node.param=value ...] [--executor events|single] [--summary PATH] [--ros-args ...]

Order of a run:
 1. Validate everything first (config file, ``--set``, ``--method``, ranges; ``resolve_graph``): any
    error -> a one-line message and exit 2, before any node exists.
 2. Start the nodes: ``--compose`` (default) builds them in this process on one EventsExecutor and a private
    Context; ``--isolate`` starts one process per node (``python -m lff_bringup.bringup.graph run NODE --ros-args
    -r __node:=NAME --params-file TMP.yaml ...``), each in its own process group.
 3. Wait, bounded, until every endpoint of the graph's key topics is seen (a small monitor node of
    bringup queries the graph); with ``--record`` the recorder is started first and waited for too.
    Hardware mode: the start-up check refuses missing driver inputs and unexpected frame ids.
 4. Run: sim until the device sim's trajectory is finished (or ``--duration``); hardware until Ctrl-C.
    A dead node process (isolate) or a raising callback (compose) stops everything: exit 1 naming it.
 5. Stop cleanly (SIGINT, SIGTERM, SIGKILL with timeouts; no process left) and print / write the summary.

Exit codes: 0 run completed or stopped by SIGINT/SIGTERM, 1 a node failed (or the trajectory did not
finish within twice its planned time), 2 invalid configuration or
usage, 3 start-up check failed (peers not matched in time, hardware inputs missing or wrongly framed).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import graph as G
from ..config import DEFAULT_CONFIG, ConfigError, apply_sets, load_config_file, resolve_graph, to_ros_yaml

__all__ = ["main", "parse_args", "prepare", "Plan", "StartupError", "live_metrics"]

EXIT_OK, EXIT_NODE_FAILED, EXIT_CONFIG, EXIT_STARTUP = 0, 1, 2, 3
DEFAULT_SUMMARY = Path("results/bringup/summary.json")
# isolate: after a node death, the longest wait for the master's fallback (slave data silent 100 ms +
# fade 50 ms after the last data, plus bringup's 50 ms poll and margin for a loaded machine)
FAULT_GRACE_S = 0.5
# isolate: stop order, one stage after the other (supervisor.stop_all): the master controller first (it
# ramps its command to zero on the way out while the device still applies it), the recorder last
STOP_STAGES = (("master_controller",), ("master_device_sim", "channel", "slave"), (G.RECORDER.name,))


class StartupError(RuntimeError):
    """Start-up check failed (exit 3)."""


class RunIncomplete(RuntimeError):
    """The run did not reach its end (exit 1)."""


def log(msg: str) -> None:
    print(f"[lff-bringup] {msg}", file=sys.stderr, flush=True)


# ------------------------------------------------------------------------------------------- CLI
def parse_args(argv: Sequence[str] | None) -> tuple[argparse.Namespace, list[str]]:
    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args: list[str] = []
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        argv, ros_args = argv[:i], argv[i + 1 :]
        if "--" in ros_args:  # "--ros-args ... --" ends the ROS arguments
            j = ros_args.index("--")
            argv += ros_args[j + 1 :]
            ros_args = ros_args[:j]
    p = argparse.ArgumentParser(
        prog="lff-bringup",
        description="Start the lff teleoperation graph (sim or hardware) from one YAML, without ros2 launch.",
        epilog="Everything after --ros-args is passed to every node (e.g. -r /old:=/new remappings).",
    )
    p.add_argument("--config", type=Path, default=None, help=f"graph YAML in ros__parameters form (default {DEFAULT_CONFIG})")
    p.add_argument("--mode", choices=("sim", "hardware"), default="sim")
    p.add_argument("--method", default=G.DEFAULT_METHOD,
                   help=f"{', '.join(G.METHODS)} or SCHEDULE/PASSIVITY (default {G.DEFAULT_METHOD}: logistic + TDPA)")
    p.add_argument("--duration", type=float, default=None, help="stop after S seconds (sim default: the whole trajectory)")
    p.add_argument("--record", type=Path, default=None, metavar="DIR", help="record a rosbag2 bag into DIR")
    p.add_argument("--recorder", choices=("process", "composed"), default="process",
                   help="--record with --compose: the recorder in its own process (default: it takes the other "
                        "core; composed, its ~15 subscriptions and writer thread share the graph's thread and "
                        "GIL) or composed into the graph's process (no transport loss possible)")
    p.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID for every node (default: inherited)")
    layout = p.add_mutually_exclusive_group()
    layout.add_argument("--compose", dest="layout", action="store_const", const="compose",
                        help="all nodes in this process on one executor (default)")
    layout.add_argument("--isolate", dest="layout", action="store_const", const="isolate",
                        help="each node in its own process")
    layout.add_argument("--split", dest="layout", action="store_const", const="split",
                        help="two processes, each composing its nodes: master side | channel + slave")
    layout.add_argument("--groups", default=None, metavar="A+B,C+D",
                        help="custom processes: '+' joins nodes composed in one process, ',' separates processes")
    p.set_defaults(layout="compose")
    p.add_argument("--only", default=None, help="start only these sides: master, slave, channel (comma separated)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="NODE.PARAM=VALUE",
                   help="override one parameter (YAML value), repeatable")
    p.add_argument("--executor", choices=("events", "single"), default="events",
                   help="executor of the node(s): EventsExecutor (default) or SingleThreadedExecutor (comparison)")
    p.add_argument("--summary", type=Path, default=None, help=f"summary.json path when not recording (default {DEFAULT_SUMMARY})")
    p.add_argument("--rt-priority", type=int, default=0, metavar="N",
                   help="run the nodes with SCHED_FIFO priority N (1..99; needs root or CAP_SYS_NICE; 0 = off)")
    p.add_argument("--match-timeout", type=float, default=30.0, help="bound of the wait for all peers [s]")
    p.add_argument("--input-timeout", type=float, default=5.0, help="hardware: bound of the wait for each driver input [s]")
    p.add_argument("--no-metrics", action="store_true", help="do not collect traces (no RMSE in the summary)")
    p.add_argument("--log-dir", type=Path, default=None, help="isolate: where node logs go (default: a temp dir)")
    p.add_argument("--fault-grace-s", type=float, default=FAULT_GRACE_S, metavar="S",
                   help="isolate: when a node other than master_controller dies, keep the master controller and "
                        "the device running until the master has fallen back, at most S seconds, before stopping "
                        f"the graph (default {FAULT_GRACE_S:g})")
    p.add_argument("--quiet", action="store_true", help="no summary table on stdout")
    a = p.parse_args(argv)
    return a, ros_args


@dataclass
class Plan:
    """A validated run: everything decided before any node starts."""

    args: argparse.Namespace
    ros_args: list[str]
    values: dict[str, dict[str, Any]]         # resolved parameters of every node of the mode
    nodes: list[G.NodeSpec]                   # nodes started here
    graph_nodes: list[G.NodeSpec]             # nodes of the whole graph (local + remote)
    groups: list[list[G.NodeSpec]]            # processes (isolate/split/groups layouts)
    config_path: Path | None
    domain_id: int | None
    duration_s: float | None
    trajectory_s: float | None
    summary_path: Path
    method: tuple[str, str]
    recorder: str = ""                        # "", "class" or "process"

    @property
    def sim(self) -> bool:
        return self.args.mode == "sim"


def prepare(argv: Sequence[str] | None = None) -> Plan:
    """Parse and validate; raises ConfigError (exit 2) on anything invalid."""
    a, ros_args = parse_args(argv)
    if a.config is not None:
        path: Path | None = a.config
        overrides = load_config_file(a.config)
    elif DEFAULT_CONFIG.is_file():
        path = DEFAULT_CONFIG
        overrides = load_config_file(DEFAULT_CONFIG)
    else:
        path, overrides = None, {}
    overrides = {k: dict(v) for k, v in overrides.items()}
    try:
        method = G.method_overrides(a.method)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    overrides.setdefault("master_controller", {}).update(method)
    if a.mode == "hardware":
        overrides.setdefault("slave", {})["mode"] = "hardware"
    if a.mode == "sim":
        # bringup starts the trajectory itself once every peer (and the recorder) is connected; an
        # explicit --set master_device_sim.trajectory.autostart=true still wins
        overrides.setdefault("master_device_sim", {})["trajectory.autostart"] = False
    overrides = apply_sets(overrides, a.sets)
    try:
        only = [s.strip() for s in a.only.split(",") if s.strip()] if a.only else None
        nodes = G.nodes_for(a.mode, only)
        graph_nodes = G.nodes_for(a.mode)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    if not nodes:
        raise ConfigError(f"--only {a.only}: no node of mode {a.mode} on that side")
    if a.mode == "hardware" and "master_device_sim" in {n.name for n in nodes}:  # pragma: no cover
        raise ConfigError("the device sim does not run in hardware mode")
    values = resolve_graph(overrides, nodes=[n.key for n in graph_nodes] + (["master_device_sim"] if a.mode == "sim" else []))
    if a.mode == "hardware" and values["slave"]["mode"] != "hardware":
        raise ConfigError("--mode hardware needs slave.mode: hardware")
    if a.mode == "sim" and values["slave"]["mode"] != "sim":
        raise ConfigError("--mode sim with slave.mode: hardware; pass --mode hardware")
    domain = a.domain_id
    if domain is not None and not 0 <= domain <= 232:
        raise ConfigError(f"--domain-id {domain}: must be 0..232 (0..101 on Linux for every node to start)")
    if domain is None and os.environ.get("ROS_DOMAIN_ID", "").strip():
        env_domain = os.environ["ROS_DOMAIN_ID"].strip()
        if not env_domain.isdigit() or not 0 <= int(env_domain) <= 232:
            raise ConfigError(f"ROS_DOMAIN_ID={env_domain!r} is not a domain id 0..232")
    if a.duration is not None and not (math.isfinite(a.duration) and a.duration > 0.0):
        raise ConfigError(f"--duration {a.duration}: must be > 0")
    if not 0 <= a.rt_priority <= 99:
        raise ConfigError(f"--rt-priority {a.rt_priority}: must be 1..99 (0 = off)")
    if a.match_timeout <= 0 or a.input_timeout <= 0:
        raise ConfigError("--match-timeout and --input-timeout must be > 0")
    if not (math.isfinite(a.fault_grace_s) and 0.0 <= a.fault_grace_s <= 10.0):
        raise ConfigError(f"--fault-grace-s {a.fault_grace_s}: must be 0..10 s")
    trajectory_s = None
    if a.mode == "sim":
        from lff_master.params import trajectory_from_values

        trajectory_s = trajectory_from_values(values["master_device_sim"]).duration_s
    if a.mode == "hardware" and a.duration is None:
        duration = None  # until Ctrl-C
    elif a.duration is not None:
        duration = a.duration
    else:  # the trajectory starts trajectory.start_delay after bringup's start call
        duration = (trajectory_s or 0.0) + float(values["master_device_sim"]["trajectory.start_delay"])
    recorder = ""
    if a.record is not None:
        recorder = _recorder_kind(a.recorder)
        if not recorder:
            raise ConfigError("--record: no recorder available (lff_bringup.bag.recorder_node is not installed)")
        if a.record.exists() and (not a.record.is_dir() or any(a.record.iterdir())):
            raise ConfigError(f"--record {a.record}: exists and is not an empty directory")
    summary = (a.record / "summary.json") if a.record is not None else (a.summary or DEFAULT_SUMMARY)
    try:
        groups = G.make_groups(a.layout, nodes, a.groups)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    if a.groups:
        a.layout = "groups"
    return Plan(a, ros_args, values, nodes, graph_nodes, groups, path, domain, duration, trajectory_s, summary,
                (method["gain.schedule"], method["passivity.method"]), recorder)


def _recorder_exe() -> str | None:
    """``lff-recorder`` on PATH, else beside this interpreter (a venv's bin/ run without activating it)."""
    import shutil

    found = shutil.which("lff-recorder")
    if found:
        return found
    beside = Path(sys.executable).parent / "lff-recorder"
    return str(beside) if beside.is_file() and os.access(beside, os.X_OK) else None


def _recorder_kind(wanted: str = "process") -> str:
    """``class`` (composed) or ``process`` (``lff-recorder``), the wanted one when it is available."""
    import importlib.util
    import shutil

    has_process = _recorder_exe() is not None
    if wanted == "process" and has_process:
        return "process"
    try:
        if importlib.util.find_spec(G.RECORDER.class_path.split(":")[0]) is not None:
            return "class"
    except (ImportError, ValueError):
        pass
    return "process" if has_process else ""


# ------------------------------------------------------------------------------------------- stop flag
class StopFlag:
    """SIGINT/SIGTERM -> flag (checked by the run loops); a second signal while stopping is ignored so
    the orderly shutdown is not cut short. Restores the previous handlers on ``restore()``."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.signal_name = ""
        self._old: dict[int, Any] = {}
        if threading.current_thread() is threading.main_thread():
            for signum in (signal.SIGINT, signal.SIGTERM):
                self._old[signum] = signal.signal(signum, self._handler)

    def _handler(self, signum: int, _frame: Any) -> None:
        if not self.event.is_set():
            self.signal_name = signal.Signals(signum).name
        self.event.set()

    def is_set(self) -> bool:
        return self.event.is_set()

    def restore(self) -> None:
        for signum, old in self._old.items():
            signal.signal(signum, old)


# ------------------------------------------------------------------------------------------- monitor
class Monitor:
    """Bringup's own small node: graph queries (matching), hardware input checks, and (isolate) the raw
    state topics for the metrics. Created in the same Context as the composed nodes (compose) or in
    bringup's own (isolate)."""

    def __init__(self, context: Any, *, record_states: bool) -> None:
        from rclpy.node import Node

        # unique per process: two bringups (one per host, --only) on one domain must not share a name
        self.node = Node(f"lff_bringup_{os.getpid()}", context=context, start_parameter_services=False)
        self.buffers: dict[str, list[bytes]] = {}
        self._subs = []
        if record_states:
            self._record_states()

    def _record_states(self) -> None:
        from lff_common.qos import RECORDER_SUB_QOS

        try:
            from lff_interfaces.msg import MasterState, OperatorTarget, SlaveState
        except ImportError:
            return
        for topic, cls in ((G.T_MASTER_STATE, MasterState), (G.T_SLAVE_STATE, SlaveState), (G.T_TARGET, OperatorTarget)):
            buf: list[bytes] = []
            self.buffers[topic] = buf
            # raw=True: one bytes object per message, decoded after the run (keeps this process light)
            self._subs.append(self.node.create_subscription(cls, topic, buf.append, RECORDER_SUB_QOS, raw=True))

    def resolve(self, topic: str) -> str:
        return self.node.resolve_topic_name(topic)

    def endpoints(self, topic: str) -> tuple[set[str], set[str]]:
        name = self.resolve(topic)
        pubs = {i.node_name for i in self.node.get_publishers_info_by_topic(name)}
        subs = {i.node_name for i in self.node.get_subscriptions_info_by_topic(name)}
        return pubs, subs

    def missing(self, topics: Sequence[G.KeyTopic], graph_nodes: set[str], names: Mapping[str, str]) -> list[str]:
        """Human-readable list of the key-topic endpoints not yet in the graph."""
        out = []
        publisher_of = {self.resolve(kt.topic): kt.publisher for kt in topics if kt.publisher in graph_nodes}
        for node in sorted(graph_nodes):
            name = names.get(node, node)
            try:
                subs = self.node.get_subscriber_names_and_types_by_node(name, "/")
            except Exception:  # noqa: BLE001  (rclpy.NodeNameNonExistentError: not discovered yet)
                out.append(f"node {name} not discovered")
                continue
            for topic, _types in subs:
                pub = publisher_of.get(topic)
                if pub is not None and names.get(pub, pub) not in self.endpoints(topic)[0]:
                    out.append(f"{topic}: publisher {pub} (subscribed by {name})")
        for kt in topics:
            pubs, subs = self.endpoints(kt.topic)
            if kt.publisher in graph_nodes and names.get(kt.publisher, kt.publisher) not in pubs:
                out.append(f"{self.resolve(kt.topic)}: publisher {kt.publisher}")
            for s in kt.subscribers:
                if s in graph_nodes and names.get(s, s) not in subs:
                    out.append(f"{self.resolve(kt.topic)}: subscriber {s}")
        return out

    def start_trajectory(self, spin: Any, check_failure: Any, timeout_s: float = 10.0) -> None:
        """Call the device sim's ``~/start`` (std_srvs/Trigger), bounded."""
        from std_srvs.srv import Trigger

        client = self.node.create_client(Trigger, "/master_device_sim/start")
        try:
            deadline = time.monotonic() + timeout_s
            while not client.service_is_ready() and time.monotonic() < deadline:
                spin(0.05)
                check_failure()
            if not client.service_is_ready():
                raise StartupError("master_device_sim: ~/start service not available")
            future = client.call_async(Trigger.Request())
            while not future.done() and time.monotonic() < deadline:
                spin(0.05)
                check_failure()
            if not future.done():
                raise StartupError("master_device_sim: ~/start did not answer")
            log(f"trajectory start requested: {future.result().message}")
        finally:
            self.node.destroy_client(client)

    def _scan_targets(self, plan: Plan) -> float | None:
        """Trajectory start on the header-stamp clock: the first target inside the trajectory minus its
        ``trajectory_time`` (the device sim's whole periods since the start); also keeps the stamp of the
        last target inside the trajectory and whether one past its end was seen. Scans only messages not
        seen yet."""
        buf = self.buffers.get(G.T_TARGET)
        if not buf:
            return None
        from rclpy.serialization import deserialize_message

        from lff_interfaces.msg import OperatorTarget

        duration = float(plan.trajectory_s) if plan.trajectory_s is not None else math.inf
        i = getattr(self, "_scan_i", 0)
        n = len(buf)
        while i < n:
            m = deserialize_message(buf[i], OperatorTarget)
            i += 1
            tt = m.trajectory_time
            if not (tt >= 0.0):
                continue
            stamp = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
            if tt < duration:
                if getattr(self, "_t_traj0", None) is None:
                    self._t_traj0 = stamp - tt
                self._last_inside = stamp
            else:
                self._past_end = True
        self._scan_i = i
        return getattr(self, "_t_traj0", None)

    def trajectory_window(self, plan: Plan) -> tuple[float, float] | None:
        t0 = self._scan_targets(plan)
        if t0 is None:
            return None
        if getattr(self, "_past_end", False):
            dt = 1.0 / float(plan.values["master_device_sim"]["rate_hz"])
            return t0, self._last_inside + dt
        return t0, t0 + float(plan.trajectory_s or math.inf)

    def trajectory_finished(self, plan: Plan) -> bool:
        if plan.args.duration is not None or plan.trajectory_s is None:
            return False
        if self._scan_targets(plan) is None:
            return False
        return bool(getattr(self, "_past_end", False))

    def decoded(self, topic: str) -> list[Any]:
        from rclpy.serialization import deserialize_message

        from lff_interfaces.msg import MasterState, OperatorTarget, SlaveState

        cls = {G.T_MASTER_STATE: MasterState, G.T_SLAVE_STATE: SlaveState, G.T_TARGET: OperatorTarget}[topic]
        return [deserialize_message(b, cls) for b in self.buffers.get(topic, [])]

    def destroy(self) -> None:
        for s in self._subs:
            self.node.destroy_subscription(s)
        self.node.destroy_node()


# ------------------------------------------------------------------------------------------- metrics
def _interp(t_src: Any, y: Any, t: Any) -> Any:
    import numpy as np

    if len(t_src) == 0:
        return np.full(len(t), np.nan)
    return np.interp(t, t_src, y)


def live_metrics(values: Mapping[str, Mapping[str, Any]], master: Mapping[str, Any], slave: Mapping[str, Any],
                 device: Mapping[str, Any] | None, method: str,
                 window: tuple[float, float] | None = None) -> dict[str, Any]:
    """The lockstep metrics (``lockstep.compute_run_metrics`` -> ``metrics.summarize``) of a live run.

    All series are put on the master controller's tick times (the loop that decides the force), the
    other nodes' samples interpolated at those times (linear; phase: nearest). ``master``: t, f_h,
    alpha, alpha_dot, gamma, f_m, v_m, x_m; ``slave``: t, x_s, f_e, f_c; ``device`` (sim): t, x_m,
    phase_contact (or x_d). Times must share one clock base. ``window``: (start, end) on that clock,
    the trajectory's span (the offline run starts at the trajectory's t = 0 too); samples outside are cut.
    """
    import numpy as np

    from ..offline.lockstep import SimResult, compute_run_metrics

    t = np.asarray(master["t"], dtype=float)
    if t.size < 10:
        return {"error": f"too few master samples ({t.size})"}
    order = np.argsort(t, kind="stable")
    t = t[order]
    s: dict[str, Any] = {"t": t - t[0]}
    for key in ("f_h", "alpha", "alpha_dot", "gamma", "f_m", "v_m", "x_m"):
        s[key] = np.asarray(master[key], dtype=float)[order]
    ts = np.asarray(slave["t"], dtype=float)
    so = np.argsort(ts, kind="stable")
    for key in ("x_s", "f_e", "f_c"):
        s[key] = _interp(ts[so], np.asarray(slave[key], dtype=float)[so], t)
    if device is not None and len(device.get("t", [])):
        td = np.asarray(device["t"], dtype=float)
        do = np.argsort(td, kind="stable")
        if "x_m" in device:
            # the master's x_m is integrated from V_m (sent as x_cmd); the device's is its true position
            s["x_cmd"] = s["x_m"]
            s["x_m"] = _interp(td[do], np.asarray(device["x_m"], dtype=float)[do], t)
        if "phase_contact" in device:
            idx = np.clip(np.searchsorted(td[do], t), 0, td.size - 1)
            s["phase_contact"] = np.asarray(device["phase_contact"], dtype=float)[do][idx]
    # Samples outside the slave's time span cannot be interpolated honestly: cut them.
    keep = (t >= ts.min()) & (t <= ts.max()) if ts.size else np.ones(t.size, bool)
    if window is not None:
        keep &= (t >= window[0]) & (t < window[1])
        s["t"] = t - window[0]
    s = {k: np.asarray(v)[keep] for k, v in s.items()}
    x_cmd = s.pop("x_cmd", None)
    vals = {k: dict(v) for k, v in values.items()}
    vals.setdefault("master_controller", {})["passivity.method"] = method
    result = SimResult(values=vals, series=s)
    metrics = compute_run_metrics(result)
    metrics["samples"] = int(s["t"].size)
    if x_cmd is not None and x_cmd.size:
        # drift of x_cmd from the device over the run (missed ticks not integrated would grow it)
        metrics["x_cmd_drift_mm"] = float(1e3 * np.max(np.abs(x_cmd - s["x_m"])))
    return metrics


def _msg_trace(msgs: Sequence[Any], fields: Mapping[str, str]) -> dict[str, Any]:
    import numpy as np

    out: dict[str, Any] = {"t": np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in msgs])}
    for key, attr in fields.items():
        out[key] = np.array([(getattr(m, attr)[0] if len(getattr(m, attr)) else math.nan) for m in msgs], dtype=float)
    return out


def traces_from_topics(mon: Monitor) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any] | None]:
    """Isolate mode: the metric inputs from /lff/master/state, /lff/slave/state, /lff/operator/target."""
    import numpy as np

    master = _msg_trace(mon.decoded(G.T_MASTER_STATE), {
        "f_h": "f_h", "alpha": "alpha", "alpha_dot": "alpha_dot", "gamma": "gamma", "f_m": "f_m",
        "v_m": "velocity", "x_m": "position", "f_e_received": "f_e"})
    slave = _msg_trace(mon.decoded(G.T_SLAVE_STATE), {"x_s": "position", "f_e": "f_e", "f_c": "f_c"})
    targets = mon.decoded(G.T_TARGET)
    device = None
    if targets:
        device = {
            "t": np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in targets]),
            "phase_contact": np.array([1.0 if m.phase == "contact" else 0.0 for m in targets]),
        }
    return master, slave, device


# ------------------------------------------------------------------------------------------- summary
def _rate(stats: Mapping[str, Any], elapsed_s: float | None) -> float | None:
    for key in ("rate_hz", "achieved_rate_hz"):
        if isinstance(stats.get(key), (int, float)):
            return float(stats[key])
    if isinstance(stats.get("period_ms_mean"), (int, float)) and stats["period_ms_mean"] > 0:
        return 1e3 / float(stats["period_ms_mean"])
    if isinstance(stats.get("ticks"), (int, float)) and elapsed_s:
        return float(stats["ticks"]) / elapsed_s
    return None


def channel_summary(stats: Mapping[str, Any]) -> dict[str, Any]:
    """Per direction: configured and measured delay (mean, p50, p99 over the topics) and counters."""
    out: dict[str, Any] = {"topics": G.jsonable(stats)}
    for direction in ("forward", "backward"):
        rows = [r for r in stats.values() if isinstance(r, Mapping) and r.get("direction") == direction]
        if not rows:
            continue

        def agg(key: str, fn: Any = max) -> float | None:
            xs = [float(r[key]) for r in rows if isinstance(r.get(key), (int, float)) and math.isfinite(float(r[key]))]
            return fn(xs) if xs else None

        out[direction] = {
            "configured_delay_ms": (agg("configured_delay_s") or 0.0) * 1e3,
            "measured_delay_mean_ms": None if agg("delay_mean_total_s") is None else agg("delay_mean_total_s") * 1e3,
            "measured_delay_p50_ms": None if agg("delay_p50_s") is None else agg("delay_p50_s") * 1e3,
            "measured_delay_p99_ms": None if agg("delay_p99_s") is None else agg("delay_p99_s") * 1e3,
            "received": int(sum(int(r.get("received", 0)) for r in rows)),
            "forwarded": int(sum(int(r.get("forwarded", 0)) for r in rows)),
            "dropped": int(sum(int(r.get("dropped", 0)) for r in rows)),
        }
    return out


def print_summary(summary: Mapping[str, Any], stream: Any = sys.stdout) -> None:
    w = stream.write
    w(f"lff-bringup: {summary.get('mode')} / {summary.get('layout')} / executor {summary.get('executor')} / "
      f"method {summary.get('method')} / {summary.get('status')}\n")
    w(f"  run {summary.get('run_s', 0.0):.2f} s, CPU {summary.get('cpu_cores', float('nan')):.2f} cores\n")
    w(f"  {'node':20s} {'rate Hz':>8s} {'p50 ms':>7s} {'p99 ms':>7s} {'max ms':>7s} {'late %':>7s} {'missed':>7s} {'rejected':>8s}\n")
    for name, row in summary.get("nodes", {}).items():
        def f(key: str, fmt: str = "7.3f", scale: float = 1.0) -> str:
            v = row.get(key)
            return format(v * scale, fmt) if isinstance(v, (int, float)) else " " * int(fmt.split(".")[0] or 7) + "-"
        w(f"  {name:20s} {f('rate_hz', '8.1f')} {f('period_ms_p50')} {f('period_ms_p99')} {f('period_ms_max')} "
          f"{f('late_fraction', '7.3f', 100.0)} {f('missed_ticks', '7.0f')} {f('rejected_samples', '8.0f')}\n")
    ch = summary.get("channel", {})
    for direction in ("forward", "backward"):
        d = ch.get(direction)
        if d:
            w(f"  channel {direction}: configured {d['configured_delay_ms']:.2f} ms, measured mean "
              f"{_fmt(d.get('measured_delay_mean_ms'))} ms (p99 {_fmt(d.get('measured_delay_p99_ms'))}), "
              f"received {d['received']}, forwarded {d['forwarded']}, dropped {d['dropped']}\n")
    m = summary.get("metrics") or {}
    if "rmse_free_N" in m:
        w(f"  RMSE(F_e - F_h): free {m['rmse_free_N']:.3f} N, contact {m['rmse_contact_N']:.3f} N; "
          f"peak F_e {m['peak_fe_N']:.2f} N, stable {m['stable']}, contact episodes {m['contact_episodes']}, "
          f"passivity violation {m['passivity_violation_J']:.4f} J"
          + (f", x_cmd drift {m['x_cmd_drift_mm']:.2f} mm" if m.get("x_cmd_drift_mm") is not None else "") + "\n")
    if summary.get("failure"):
        w(f"  FAILED: {summary['failure']}\n")


def _fmt(v: Any) -> str:
    return f"{v:.2f}" if isinstance(v, (int, float)) else "-"


def write_summary(path: Path, summary: Mapping[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(G.jsonable(summary), indent=2) + "\n")


# ------------------------------------------------------------------------------------------- runs
@dataclass
class RunState:
    plan: Plan
    stop: StopFlag
    t_start: float = field(default_factory=time.monotonic)
    t_run: float | None = None           # trajectory start (after matching)
    t_end: float | None = None
    failure: str = ""
    status: str = "starting"
    startup_error: str = ""
    node_stats: dict[str, dict[str, Any]] = field(default_factory=dict)
    cpu: dict[str, float] = field(default_factory=dict)
    metrics: dict[str, Any] | None = None
    extra: dict[str, Any] = field(default_factory=dict)


def _names(plan: Plan) -> dict[str, str]:
    return {n.name: n.name for n in plan.graph_nodes}


def _wait_matched(state: RunState, mon: Monitor, spin: Any, check_failure: Any) -> None:
    plan = state.plan
    topics = G.key_topics(plan.args.mode)
    graph = {n.name for n in plan.graph_nodes}
    if plan.recorder:
        # the recorder subscribes a topic once it has a publisher: wait until it records every key topic
        graph.add(G.RECORDER.name)
        recorded = [kt.topic for kt in topics] + [G.T_MASTER_STATE, G.T_SLAVE_STATE] + ([G.T_TARGET] if plan.sim else [])
        topics = topics + [G.KeyTopic(t, "", (G.RECORDER.name,)) for t in recorded]
    deadline = time.monotonic() + plan.args.match_timeout
    missing = ["(not checked yet)"]
    while time.monotonic() < deadline:
        spin(0.05)
        check_failure()
        if state.stop.is_set():
            return
        missing = mon.missing(topics, graph, _names(plan))
        if not missing:
            log(f"all peers matched after {time.monotonic() - state.t_start:.2f} s")
            return
    raise StartupError(f"peers not matched within {plan.args.match_timeout:g} s; missing: " + "; ".join(missing[:8])
                       + (f" (+{len(missing) - 8} more)" if len(missing) > 8 else ""))


def _run_loop(state: RunState, spin: Any, check_failure: Any, finished: Any) -> None:
    plan = state.plan
    state.t_run = time.monotonic()
    state.status = "running"
    if plan.duration_s is not None:
        log(f"running for {plan.duration_s:.2f} s" + (" (the trajectory)" if plan.args.duration is None else ""))
    else:
        log("running until Ctrl-C")
    # Grace after the planned duration: the device sim reports finished by itself; the wall clock is the
    # fallback (e.g. --only without the device sim here).
    while not state.stop.is_set():
        spin(0.05)
        check_failure()
        elapsed = time.monotonic() - state.t_run
        if finished():
            break
        # --duration is exact; the trajectory's own end is awaited (it runs in device ticks, slower than
        # the wall clock when ticks are late), the wall-clock bound is only a fallback
        if plan.duration_s is not None and elapsed >= (plan.duration_s if plan.args.duration is not None
                                                       else 2.0 * plan.duration_s + 10.0):
            if plan.args.duration is None and plan.sim:
                state.t_end = time.monotonic()
                raise RunIncomplete(f"the trajectory did not finish within {elapsed:.1f} s (planned "
                                    f"{plan.duration_s:.1f} s): the device sim's ticks are far too slow "
                                    "(overloaded machine?) or its target topic is not seen")
            break
    state.t_end = time.monotonic()
    state.status = f"stopped by {state.stop.signal_name}" if state.stop.is_set() else "completed"


def run_compose(state: RunState) -> int:
    from rclpy.parameter import Parameter

    plan = state.plan
    cg = G.ComposedGraph(domain_id=plan.domain_id, ros_args=plan.ros_args, executor=plan.args.executor)
    mon: Monitor | None = None
    nodes = cg.nodes
    want_traces = plan.sim and not plan.args.no_metrics
    # a split deployment (--only) has not every trace here: use the state topics instead
    from_topics = want_traces and not {"master_controller", "slave"} <= {n.name for n in plan.nodes}
    cpu0 = G.cpu_seconds()
    try:
        mon = Monitor(cg.context, record_states=from_topics)
        cg.executor.add_node(mon.node)
        if plan.recorder == "class":
            cg.add(G.RECORDER, {}, extra_params=_recorder_params(plan, Parameter))
        elif plan.recorder == "process":
            state.extra["recorder_proc"] = _start_recorder_process(plan)
        # Order: downstream first, the device sim (which drives the trajectory) last.
        for spec in sorted(plan.nodes, key=lambda s: ["slave", "channel", "master_controller", "master_device_sim"].index(s.name)):
            node = cg.add(spec, plan.values[spec.key])
            if want_traces and hasattr(node, "enable_trace"):
                node.enable_trace(int((plan.duration_s or 60.0) * 1000 * 1.2) + 5000)

        G.freeze_gc()

        def spin(timeout: float) -> None:
            cg.spin_once(timeout) if plan.args.executor == "single" else _spin_for(cg, timeout)

        def check_failure() -> None:
            proc = state.extra.get("recorder_proc")
            if proc is not None and proc.poll() is not None:
                raise G.NodeFailure(G.RECORDER.name, f"recorder process exited with code {proc.returncode}")

        _wait_matched(state, mon, spin, check_failure)
        if plan.args.mode == "hardware" and not state.stop.is_set():
            hardware_check(state, mon, spin)
        device = nodes.get("master_device_sim")
        if device is not None and not state.stop.is_set():
            device.start()
        cpu_run0 = G.cpu_seconds()
        if not state.stop.is_set():
            # an explicit --duration is exact (the graph keeps running after the trajectory's end)
            _run_loop(state, spin, check_failure,
                      (lambda: plan.args.duration is None and bool(device.finished)) if device is not None
                      else (lambda: mon.trajectory_finished(plan)))
        run_s = max(1e-9, time.monotonic() - (state.t_run or time.monotonic()))
        state.cpu["bringup (all nodes)"] = (G.cpu_seconds() - cpu_run0) / run_s
        code = EXIT_OK
    except G.NodeFailure as exc:
        state.failure = f"node {exc.node}: {exc.reason}"
        state.status = "failed"
        log(f"FAILED: {state.failure}; stopping the graph")
        code = EXIT_NODE_FAILED
    except StartupError as exc:
        state.startup_error = state.failure = str(exc)
        state.status = "start-up check failed"
        log(f"start-up check failed: {exc}")
        code = EXIT_STARTUP
    except RunIncomplete as exc:
        state.failure = str(exc)
        state.status = "incomplete"
        log(f"FAILED: {exc}")
        code = EXIT_NODE_FAILED
    finally:
        state.t_end = state.t_end or time.monotonic()
        elapsed = state.t_end - (state.t_run or state.t_start)
        for name, node in nodes.items():
            st = G.node_stats(node)
            if st:
                st.setdefault("rate_hz", _rate(st, elapsed))
                state.node_stats[name] = st
        if want_traces and not state.failure:
            try:
                if from_topics and mon is not None:
                    master, slave, dev = traces_from_topics(mon)
                    state.metrics = (live_metrics(plan.values, master, slave, dev, plan.method[1], mon.trajectory_window(plan))
                                     if master["t"].size and slave["t"].size else None)
                else:
                    state.metrics = _compose_metrics(plan, nodes)
            except Exception as exc:  # noqa: BLE001
                state.metrics = {"error": f"{type(exc).__name__}: {exc}"}
        state.extra["cpu_total_s"] = G.cpu_seconds() - cpu0
        _stop_recorder_process(state)
        if mon is not None:
            try:
                cg.executor.remove_node(mon.node)
                mon.destroy()
            except Exception:  # noqa: BLE001  (teardown)
                pass
        cg.close()
    return code


def _spin_for(cg: G.ComposedGraph, timeout: float) -> None:
    """EventsExecutor: let the C++ loop run ``timeout`` s (no Python per event); exceptions as spin_once."""
    from rclpy.task import Future

    try:
        cg.executor.spin_until_future_complete(Future(), timeout_sec=timeout)
    except Exception as exc:
        from rclpy.executors import ExternalShutdownException

        if isinstance(exc, ExternalShutdownException):
            raise
        name = G.node_of_exception(exc, cg.nodes) or "unknown node"
        raise G.NodeFailure(name, f"callback raised {type(exc).__name__}: {exc}", exc) from exc


def _compose_metrics(plan: Plan, nodes: Mapping[str, Any]) -> dict[str, Any] | None:
    import numpy as np

    m, s, d = nodes.get("master_controller"), nodes.get("slave"), nodes.get("master_device_sim")
    if m is None or s is None or not hasattr(m, "trace") or not hasattr(s, "trace"):
        return None
    dtr = d.trace() if d is not None and hasattr(d, "trace") else None
    window = None
    if dtr is not None and "t_traj" in dtr and len(dtr["t"]):
        # the trajectory's span on the node clock: from t_traj = 0 to its end (or the stop)
        # (the trajectory runs in device ticks: when ticks are late its wall-clock span is longer)
        tt = dtr["t_traj"]
        inside = np.isfinite(tt) & (tt < float(plan.trajectory_s or np.inf))
        if inside.any():
            t_in = dtr["t"][inside]
            dt = 1.0 / float(plan.values["master_device_sim"]["rate_hz"])
            window = (float(t_in[0] - tt[inside][0]), float(t_in[-1] + dt))
    return live_metrics(plan.values, m.trace(), s.trace(), dtr, plan.method[1], window)


def _recorder_params(plan: Plan, Parameter: Any) -> list[Any]:
    return [Parameter("bag", Parameter.Type.STRING, str(plan.args.record.resolve()))]


def _start_recorder_process(plan: Plan) -> Any:
    import subprocess

    from .supervisor import _pdeathsig, child_env

    exe = _recorder_exe() or "lff-recorder"
    cmd = [exe, "--ros-args", "-r", f"__node:={G.RECORDER.name}", "-p", f"bag:={plan.args.record.resolve()}", *plan.ros_args]
    return subprocess.Popen(cmd, env=child_env(plan.domain_id, executable=exe), start_new_session=True,
                            preexec_fn=_pdeathsig, stdin=subprocess.DEVNULL)


def _stop_recorder_process(state: RunState) -> None:
    import subprocess

    proc = state.extra.pop("recorder_proc", None)
    if proc is None:
        return
    for signum, timeout in ((signal.SIGINT, 10.0), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
        if proc.poll() is not None:
            break
        try:
            os.killpg(proc.pid, signum)
        except ProcessLookupError:
            break
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            continue


class _MasterWatch:
    """isolate: the newest ``MasterState`` of the local master controller (raw bytes, kept by the callback,
    decoded only while bringup waits for the master's fallback after a node died)."""

    def __init__(self, mon: Monitor) -> None:
        from lff_common.qos import CONTROL_SUB_QOS
        from lff_interfaces.msg import MasterState

        self._cls = MasterState
        self.latest: bytes | None = None
        self.count = 0
        self._sub = mon.node.create_subscription(MasterState, G.T_MASTER_STATE, self._on, CONTROL_SUB_QOS, raw=True)

    def _on(self, data: bytes) -> None:
        self.latest = data
        self.count += 1

    def fallen_back(self) -> tuple[bool, str]:
        """(True, why) once the newest state shows the master out of ``active`` with its command faded
        (fade 0: command exactly 0) or its slave-data fallback complete (alpha = F~_m = 0)."""
        if self.latest is None:
            return False, "no MasterState seen"
        from rclpy.serialization import deserialize_message

        m = deserialize_message(self.latest, self._cls)
        faded = all(u == 0.0 for u in m.force_command)
        fallback = all(a == 0.0 for a in m.alpha) and all(f == 0.0 for f in m.f_m)
        why = f"state {m.state}" + (f" ({m.fault_reason})" if m.fault_reason else "")
        return (m.state != "active" and (faded or fallback)), why


def _fault_grace(state: RunState, sup: Any, watch: _MasterWatch | None, spin: Any, dead: str) -> None:
    """After ``dead`` died: keep the master controller (and the device) running until the master has
    faded its command or completed its fallback, at most ``--fault-grace-s``; then the caller stops the
    graph (the master first, which ramps its command to zero). Nothing to wait for when the master itself
    (or the process hosting it) died, when it does not run here, or for a node off the data path (the
    recorder)."""
    grace = float(state.plan.args.fault_grace_s)
    hosts_master = [c for c in sup.children.values() if "master_controller" in c.name.split("+")]
    if (watch is None or grace <= 0.0 or dead == "master_controller" or dead == G.RECORDER.name
            or not hosts_master or any(c.proc.poll() is not None for c in hosts_master)):
        return
    t0 = time.monotonic()
    ok, why = watch.fallen_back()
    while not ok and time.monotonic() - t0 < grace:
        spin(0.005)
        if any(c.proc.poll() is not None for c in hosts_master):
            why = "the master controller's process ended too"
            break
        ok, why = watch.fallen_back()
    waited = time.monotonic() - t0
    state.extra["fault_grace"] = {"dead": dead, "waited_s": waited, "master_fell_back": ok, "master": why,
                                  "grace_s": grace}
    if ok:
        log(f"master_controller fell back ({why}) {waited * 1e3:.0f} ms after the failure was noticed; stopping the graph")
    else:
        log(f"master_controller did not fall back within --fault-grace-s {grace:g} s ({why}); stopping the graph")


def run_isolate(state: RunState) -> int:
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    from .supervisor import Supervisor, child_env

    plan = state.plan
    tmp = tempfile.TemporaryDirectory(prefix="lff-bringup-")
    log_dir = plan.args.log_dir or Path(tmp.name) / "logs"
    sup = Supervisor(log_dir, exit_codes={G.EXIT_CALLBACK_ERROR: "a callback raised", G.EXIT_STARTUP_ERROR: "start-up failed"})
    state.extra["log_dir"] = str(log_dir)
    want_traces = plan.sim and not plan.args.no_metrics
    ctx = Context()
    kwargs: dict[str, Any] = {"context": ctx, "args": ["lff-bringup", "--ros-args", *plan.ros_args] if plan.ros_args else None,
                              "signal_handler_options": SignalHandlerOptions.NO}
    if plan.domain_id is not None:
        kwargs["domain_id"] = plan.domain_id
    rclpy.init(**kwargs)
    executor = G.make_executor("events", ctx)
    mon = Monitor(ctx, record_states=want_traces)
    master_watch = _MasterWatch(mon) if any(n.name == "master_controller" for n in plan.nodes) else None
    executor.add_node(mon.node)
    env = child_env(plan.domain_id)
    code = EXIT_OK
    cpu0 = G.cpu_seconds()

    def spin(timeout: float) -> None:
        from rclpy.task import Future

        executor.spin_until_future_complete(Future(), timeout_sec=timeout)

    def check_failure() -> None:
        for child in sup.poll():
            tail = child.tail(12)
            node, reason = child.name, f"process {child.pid} {child.exit_reason}"
            status = Path(tmp.name) / f"{child.name}.status.json"
            if status.is_file():  # the runner named the node (a group process hosts several)
                try:
                    st = json.loads(status.read_text())
                    node, reason = st.get("node", node), f"{st.get('reason', '')} (process {child.pid} {child.exit_reason})"
                except ValueError:
                    pass
            raise G.NodeFailure(node, reason + (f"; last output:\n{tail}" if tail else ""))

    def start(group: Sequence[G.NodeSpec]) -> None:
        label = "+".join(spec.name for spec in group)
        params = Path(tmp.name) / f"{label}.yaml"
        changed = {spec.name: G.changed_values(spec.key, plan.values.get(spec.key, {})) for spec in group}
        changed = {k: v for k, v in changed.items() if v}
        if changed:
            params.write_text(to_ros_yaml(changed))
        stats = Path(tmp.name) / f"{label}.stats.json"
        cmd = [sys.executable, "-m", "lff_bringup.bringup.graph", "run", ",".join(spec.key for spec in group),
               "--stats-out", str(stats), "--status-out", str(Path(tmp.name) / f"{label}.status.json"),
               "--executor", plan.args.executor, "--ros-args"]
        if len(group) == 1:
            cmd += ["-r", f"__node:={group[0].name}"]
        if changed:
            cmd += ["--params-file", str(params)]
        if any(spec is G.RECORDER for spec in group):
            cmd += ["-p", f"bag:={plan.args.record.resolve()}"]
        cmd += plan.ros_args
        child = sup.start(label, cmd, env, stats_path=stats)
        log(f"started {label} (pid {child.pid})")

    try:
        if plan.recorder:
            start([G.RECORDER])
        for group in plan.groups:
            start(group)
        _wait_matched(state, mon, spin, check_failure)
        if plan.args.mode == "hardware" and not state.stop.is_set():
            hardware_check(state, mon, spin)
        if any(n.name == "master_device_sim" for n in plan.nodes) and not state.stop.is_set():
            mon.start_trajectory(spin, check_failure)
        for child in sup.children.values():
            state.extra.setdefault("cpu0", {})[child.name] = G.cpu_seconds(child.pid)
        t_cpu = time.monotonic()
        cpu_self = G.cpu_seconds()
        if not state.stop.is_set():
            _run_loop(state, spin, check_failure, lambda: mon.trajectory_finished(plan))
        run_s = max(1e-9, time.monotonic() - t_cpu)
        for child in sup.children.values():
            c0 = state.extra["cpu0"].get(child.name, math.nan)
            state.cpu[child.name] = (G.cpu_seconds(child.pid) - c0) / run_s
        state.cpu["bringup"] = (G.cpu_seconds() - cpu_self) / run_s
    except G.NodeFailure as exc:
        state.failure = f"node {exc.node}: {exc.reason}"
        state.status = "failed"
        log(f"FAILED: {state.failure}; stopping the other nodes")
        code = EXIT_NODE_FAILED
        _fault_grace(state, sup, master_watch, spin, exc.node)
    except StartupError as exc:
        state.startup_error = state.failure = str(exc)
        state.status = "start-up check failed"
        log(f"start-up check failed: {exc}")
        code = EXIT_STARTUP
    except RunIncomplete as exc:
        state.failure = str(exc)
        state.status = "incomplete"
        log(f"FAILED: {exc}")
        code = EXIT_NODE_FAILED
    finally:
        state.t_end = state.t_end or time.monotonic()
        t_stop = time.monotonic()
        sup.stop_all(stages=STOP_STAGES)
        state.extra["stop_s"] = time.monotonic() - t_stop
        if sup.escalations:
            state.extra["escalations"] = sup.escalations
            log("had to escalate: " + "; ".join(sup.escalations))
        left = sup.leftovers()
        if left:
            log(f"WARNING: processes left: {left}")
            state.extra["leftover_pids"] = left
        elapsed = state.t_end - (state.t_run or state.t_start)
        for child in sup.children.values():
            if child.stats_path is not None and child.stats_path.is_file():
                try:
                    st = json.loads(child.stats_path.read_text())
                except ValueError:
                    st = {}
                for name, node_st in (st or {}).items():
                    if isinstance(node_st, Mapping) and node_st:
                        node_st = dict(node_st)
                        node_st.setdefault("rate_hz", _rate(node_st, elapsed))
                        state.node_stats[name] = node_st
            state.extra.setdefault("exits", {})[child.name] = child.exit_reason
        if want_traces and not state.failure:
            try:
                spin(0.05)
                master, slave, device = traces_from_topics(mon)
                window = mon.trajectory_window(plan)
                state.metrics = live_metrics(plan.values, master, slave, device, plan.method[1], window) if master["t"].size else None
            except Exception as exc:  # noqa: BLE001
                state.metrics = {"error": f"{type(exc).__name__}: {exc}"}
        executor.shutdown()
        mon.destroy()
        ctx.try_shutdown()
        if plan.args.log_dir is None and code != EXIT_OK:
            # keep the logs of a failed run: move them next to the summary
            keep = plan.summary_path.parent / "logs"
            keep.mkdir(parents=True, exist_ok=True)
            for f in Path(log_dir).glob("*.log"):
                (keep / f.name).write_bytes(f.read_bytes())
            state.extra["log_dir"] = str(keep)
        tmp.cleanup()
    return code


# ------------------------------------------------------------------------------------------- hardware check
@dataclass(frozen=True)
class HardwareInput:
    side: str
    topic: str
    type_name: str                   # pkg/msg/Name
    frame_param: tuple[str, str] | None  # (node, parameter) holding the expected frame id
    what: str


HARDWARE_INPUTS = (
    HardwareInput("master", G.T_FT, "geometry_msgs/msg/WrenchStamped", ("master_controller", "ft_frame_id"), "handle F/T sensor wrench"),
    HardwareInput("master", G.T_TWIST, "geometry_msgs/msg/Twist", None, "haptic device twist"),
    HardwareInput("slave", G.T_SLAVE_TWIST, "geometry_msgs/msg/Twist", None, "slave robot twist"),
    HardwareInput("slave", G.T_SLAVE_WRENCH, "geometry_msgs/msg/WrenchStamped", ("slave", "robot_wrench_frame_id"), "slave F/T sensor wrench"),
)


def hardware_check(state: RunState, mon: Monitor, spin: Any) -> None:
    """Refuse to run (StartupError) when a driver input of a started side has no publisher within
    ``--input-timeout``, has another type, or its first message carries an unexpected ``frame_id``."""
    from lff_channel.channel_node import import_message_type

    plan = state.plan
    sides = {n.side for n in plan.nodes}
    problems: list[str] = []
    checked: list[str] = []
    for hw in HARDWARE_INPUTS:
        if hw.side not in sides:
            continue
        topic = mon.resolve(hw.topic)
        deadline = time.monotonic() + plan.args.input_timeout
        while time.monotonic() < deadline and not state.stop.is_set():
            if mon.node.count_publishers(topic) > 0:
                break
            spin(0.05)
        if mon.node.count_publishers(topic) == 0:
            problems.append(f"{hw.what}: no publisher on {topic} within {plan.args.input_timeout:g} s"
                            + (f" (remapped from {hw.topic})" if topic != hw.topic else ""))
            continue
        types = {t for name, ts in mon.node.get_topic_names_and_types() if name == topic for t in ts}
        if types and hw.type_name not in types:
            problems.append(f"{hw.what}: {topic} has type {', '.join(sorted(types))}, expected {hw.type_name}")
            continue
        expected = None
        if hw.frame_param is not None:
            expected = plan.values.get(hw.frame_param[0], {}).get(hw.frame_param[1])
        got: list[Any] = []
        from rclpy.qos import qos_profile_sensor_data

        sub = mon.node.create_subscription(import_message_type(hw.type_name), topic, got.append, qos_profile_sensor_data)
        deadline = time.monotonic() + plan.args.input_timeout
        while not got and time.monotonic() < deadline and not state.stop.is_set():
            spin(0.05)
        mon.node.destroy_subscription(sub)
        if not got:
            problems.append(f"{hw.what}: {topic} has a publisher but no message arrived within {plan.args.input_timeout:g} s")
            continue
        if expected and hasattr(got[0], "header") and got[0].header.frame_id != expected:
            problems.append(f"{hw.what}: {topic} is stamped in frame {got[0].header.frame_id!r}, expected {expected!r} "
                            f"({hw.frame_param[0]}.{hw.frame_param[1]})")
            continue
        checked.append(topic)
    if problems:
        raise StartupError("hardware inputs: " + "; ".join(problems))
    log(f"hardware inputs ok: {', '.join(checked)}")


# ------------------------------------------------------------------------------------------- main
def build_summary(state: RunState) -> dict[str, Any]:
    plan = state.plan
    run_s = (state.t_end or time.monotonic()) - (state.t_run or state.t_start)
    nodes = {}
    for name, st in state.node_stats.items():
        if name == "channel":
            nodes[name] = {k: v for k, v in st.items() if not isinstance(v, Mapping)}
        else:
            nodes[name] = dict(st)
        if name in state.cpu:
            nodes[name]["cpu_percent"] = 100.0 * state.cpu[name]
    channel_stats = state.node_stats.get("channel", {})
    routes = {k: v for k, v in channel_stats.items() if isinstance(v, Mapping)}
    cpu_cores = sum(v for v in state.cpu.values() if math.isfinite(v)) if state.cpu else math.nan
    return {
        "status": state.status,
        "failure": state.failure or None,
        "mode": plan.args.mode,
        "layout": plan.args.layout,
        "executor": plan.args.executor,
        "recorder": {"class": "composed", "process": "process"}.get(plan.recorder) if plan.recorder else None,
        "rt_priority": plan.args.rt_priority,
        "only": plan.args.only,
        "method": f"{plan.method[0]}/{plan.method[1]}",
        "method_name": plan.args.method,
        "config": str(plan.config_path) if plan.config_path else None,
        "sets": plan.args.sets,
        "ros_args": plan.ros_args,
        "domain_id": plan.domain_id if plan.domain_id is not None else os.environ.get("ROS_DOMAIN_ID"),
        "planned_duration_s": plan.duration_s,
        "run_s": run_s,
        "nodes": nodes,
        "cpu_cores": cpu_cores,
        "cpu_per_process": state.cpu,
        "channel": channel_summary(routes) if routes else {},
        "metrics": state.metrics,
        "record_dir": str(plan.args.record) if plan.args.record else None,
        **{k: v for k, v in state.extra.items() if k in ("escalations", "leftover_pids", "exits", "log_dir", "fault_grace", "stop_s")},
    }


def main(argv: Sequence[str] | None = None) -> int:
    try:
        plan = prepare(argv)
    except ConfigError as exc:
        print(f"lff-bringup: error: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    if plan.domain_id is not None:
        os.environ["ROS_DOMAIN_ID"] = str(plan.domain_id)
    if plan.args.rt_priority:
        # before rclpy and DDS start their threads, and before any child is forked: all inherit it
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(plan.args.rt_priority))
        except (PermissionError, OSError) as exc:
            print(f"lff-bringup: error: --rt-priority {plan.args.rt_priority}: cannot set SCHED_FIFO ({exc}); "
                  "needs root, CAP_SYS_NICE or an rtprio limit (ulimit -r)", file=sys.stderr)
            return EXIT_CONFIG
        log(f"SCHED_FIFO priority {plan.args.rt_priority} (inherited by the node processes and DDS threads)")
    stop = StopFlag()
    state = RunState(plan, stop)
    log(f"{plan.args.mode} / {plan.args.layout} / method {plan.method[0]}/{plan.method[1]} / nodes "
        f"{', '.join(n.name for n in plan.nodes)}" + (f" / recording to {plan.args.record}" if plan.args.record else ""))
    try:
        code = run_compose(state) if plan.args.layout == "compose" else run_isolate(state)  # isolate/split/groups
    finally:
        stop.restore()
    if stop.is_set() and not state.failure:
        state.status = f"stopped by {stop.signal_name}"
    summary = build_summary(state)
    try:
        write_summary(plan.summary_path, summary)
    except OSError as exc:
        log(f"cannot write {plan.summary_path}: {exc}")
    if not plan.args.quiet:
        print_summary(summary)
    log(f"summary written to {plan.summary_path}")
    return code


def cli() -> None:
    sys.exit(main())


if __name__ == "__main__":
    cli()
