"""Bringup's own small node (graph matching, trajectory start, the state topics of a split run) and the
live metrics of a run (the lockstep's metrics on the live traces)."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Mapping, Sequence
from typing import Any

from . import graph as G
from .plan import Plan, StartupError, log

__all__ = ["Monitor", "live_metrics", "traces_from_topics"]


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
