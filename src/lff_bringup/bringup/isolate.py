"""``--isolate``, ``--split`` and ``--groups``: the nodes in processes of their own, supervised; the
fault grace that keeps the master and the device running until the master has fallen back."""

from __future__ import annotations

import json
import math
import os
import signal
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ..config import to_ros_yaml
from . import graph as G
from .hwcheck import hardware_check
from .monitor import Monitor, live_metrics, traces_from_topics
from .plan import (
    EXIT_NODE_FAILED,
    EXIT_OK,
    EXIT_STARTUP,
    STOP_STAGES,
    RunIncomplete,
    StartupError,
    log,
)
from .runs import RunState, _run_loop, _wait_matched
from .summary import _rate

__all__ = ["run_isolate"]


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


def _group_priority(priority: int, group: Sequence[G.NodeSpec]) -> int:
    """The recorder (a DDS recorder here: 15 topics at 1 kHz over reliable readers) runs real time too, or
    its readers fall behind the publishers' history on a busy machine; 10 below the loop, so it never
    delays a tick."""
    return max(1, priority - 10) if G.RECORDER in group else priority


def run_isolate(state: RunState) -> int:
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    from .supervisor import Supervisor, child_env

    plan = state.plan
    tmp = tempfile.TemporaryDirectory(prefix="lff-bringup-")
    log_dir = plan.args.log_dir or Path(tmp.name) / "logs"
    sup = Supervisor(log_dir, exit_codes={G.EXIT_CALLBACK_ERROR: "a callback raised", G.EXIT_STARTUP_ERROR: "start-up failed"})

    def stop_master_now(_signal_name: str) -> None:
        # a stop is a safety event: the master's process starts its fade (while its loop ticks) at once,
        # not when the run loop next looks; the rest stops after it (STOP_STAGES)
        for child in sup.children.values():
            if "master_controller" in child.name.split("+") and child.proc.poll() is None:
                try:
                    os.kill(child.proc.pid, signal.SIGINT)
                except ProcessLookupError:
                    pass

    state.stop.on_signal.append(stop_master_now)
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
    if plan.rt_priority:
        # the supervisor's monitor judges matching and node deaths from its view of the graph: under a
        # real-time graph its DDS threads at SCHED_OTHER saw peers too late (start-up checks timed out);
        # 10 below the loops, like the recorder
        from lff_common.realtime import RealtimeError, make_control_thread_realtime, make_receive_threads_realtime

        try:
            make_control_thread_realtime(_group_priority(plan.rt_priority, [G.RECORDER]))
            make_receive_threads_realtime(max(1, _group_priority(plan.rt_priority, [G.RECORDER]) - 1))
        except RealtimeError as exc:
            log(f"WARNING: supervisor not real time: {exc}")
    env = child_env(plan.domain_id)
    code = EXIT_OK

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
               "--executor", plan.args.executor,
               *(["--rt-priority", str(_group_priority(plan.rt_priority, group))] if plan.rt_priority else []),
               "--ros-args"]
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
