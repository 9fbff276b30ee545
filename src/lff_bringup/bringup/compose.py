"""``--compose`` (the default): every node in this process on one executor and a private Context.

Recording (``--record``, ``--recorder tap`` by default): the bag tap (:mod:`lff_bringup.bag.tap`) is
installed before the nodes are built, so every message they publish with ``raw_publish`` is also copied
into shared memory; the recorder process (started after the nodes, its tap file as a parameter) writes
those and records the other topics over DDS. Stop order (a stop is a safety event): the master's command
fades to an exact zero while the graph still ticks (:func:`~lff_common.node_support.stop_while_ticking`;
a SIGINT/SIGTERM requests it from the signal handler itself), then the statistics and metrics, then the
nodes are destroyed, then the tap is closed and the recorder finalises the bag."""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

from lff_common.node_support import set_publish_tap, stop_while_ticking
from lff_common.realtime import (
    RealtimeError,
    RtBudgetGuard,
    make_control_thread_realtime,
    make_receive_threads_realtime,
    thread_policies,
)

from . import graph as G
from .hwcheck import hardware_check
from .monitor import Monitor, live_metrics, traces_from_topics
from .plan import (
    EXIT_NODE_FAILED,
    EXIT_OK,
    EXIT_STARTUP,
    Plan,
    RunIncomplete,
    StartupError,
    log,
)
from .runs import (
    RunState,
    _recorder_params,
    _run_loop,
    _start_recorder_process,
    _stop_recorder_process,
    _wait_matched,
)
from .summary import _rate

__all__ = ["run_compose", "drain_publishers"]

RECORDER_DRAIN_S = 10.0  # bound of the wait for a DDS recorder's acknowledgements at the end of a run


def drain_publishers(nodes: list[Any], timeout_s: float) -> dict[str, Any]:
    """Wait until every reliable reader acknowledged what the nodes' publishers sent (rclpy
    ``Publisher.wait_for_all_acked``), at most ``timeout_s`` in all; the topics still unacknowledged and
    the time it took."""
    from rclpy.duration import Duration

    t0 = time.monotonic()
    unacked: list[str] = []
    for node in nodes:
        for pub in list(getattr(node, "publishers", ())):
            left = timeout_s - (time.monotonic() - t0)
            try:
                ok = left > 0 and pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))
            except Exception:  # noqa: BLE001  (an RMW without it, a destroyed publisher)
                ok = True
            if not ok:
                unacked.append(pub.topic_name)
    return {"wait_s": time.monotonic() - t0, "unacked": sorted(set(unacked))}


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
    tap: Any = None

    def spin_safe(timeout: float) -> None:  # the stop fade's spin: a raising callback is not re-raised here
        if plan.args.executor == "single":
            cg.executor.spin_once(timeout_sec=timeout)
        else:
            from rclpy.task import Future

            cg.executor.spin_until_future_complete(Future(), timeout_sec=timeout)

    try:
        mon = Monitor(cg.context, record_states=from_topics)
        cg.executor.add_node(mon.node)
        if plan.recorder == "class":
            cg.add(G.RECORDER, {}, extra_params=_recorder_params(plan, Parameter))
        elif plan.recorder == "process":
            state.extra["recorder_proc"] = _start_recorder_process(plan)
        elif plan.recorder == "tap":
            from lff_bringup.bag.tap import TapRing

            tap = TapRing()
        console_tap = state.extra.get("console_tap")  # the console's state topics (cli made it for --console)
        if tap is not None or console_tap is not None:
            from lff_bringup.bag.tap import TapChain

            set_publish_tap(TapChain(tap, console_tap))
        # Order: downstream first, the device sim (which drives the trajectory) last.
        for spec in sorted(plan.nodes, key=lambda s: ["slave", "channel", "master_controller", "master_device_sim"].index(s.name)):
            node = cg.add(spec, plan.values[spec.key])
            if want_traces and hasattr(node, "enable_trace"):
                node.enable_trace(int((plan.duration_s or 60.0) * 1000 * 1.2) + 5000)
            if hasattr(node, "request_stop"):
                state.stop.on_signal.append(node.request_stop)
        if tap is not None:
            state.extra["recorder_proc"] = _start_recorder_process(plan, tap=str(tap.path))
            log(f"recording through the bag tap {tap.path} ({len(tap.topics)} topics from shared memory, the rest over DDS)")
        if plan.rt_priority:
            # this thread spins the executor (the ticks run here) and starts the EventsExecutor's timer
            # thread on its first spin, which inherits it; the DDS threads, started with the first node
            # above, stay SCHED_OTHER
            try:
                state.extra["realtime"] = make_control_thread_realtime(plan.rt_priority)
                state.extra["realtime"]["receive_threads"] = len(make_receive_threads_realtime(max(1, plan.rt_priority - 1)))
            except RealtimeError as exc:
                raise StartupError(str(exc)) from exc

        G.freeze_gc()
        rt_guard = RtBudgetGuard() if plan.rt_priority else None

        def spin(timeout: float) -> None:
            cg.spin_once(timeout) if plan.args.executor == "single" else _spin_for(cg, timeout)
            if rt_guard is not None and (why := rt_guard.update()):  # a loop that needs a whole core
                log(f"WARNING: real-time scheduling off: {why}")
                state.extra.setdefault("realtime", {})["demoted"] = rt_guard.demoted

        def check_failure() -> None:
            proc = state.extra.get("recorder_proc")
            if proc is None or proc.poll() is None or "recorder_failure" in state.extra:
                return
            if state.t_run is None:  # before the run: a recorder that cannot start is a start-up failure
                raise G.NodeFailure(G.RECORDER.name, f"recorder process exited with code {proc.returncode}")
            # during the run the loop goes on: the bag holds what was written (lff-bag check / recover)
            state.extra["recorder_failure"] = (f"recorder process exited with code {proc.returncode} "
                                               f"{time.monotonic() - state.t_run:.2f} s into the run")
            log(f"WARNING: {state.extra['recorder_failure']}; the run goes on, the bag holds what was written "
                f"up to then (check it with: lff-bag check {plan.args.record})")

        _wait_matched(state, mon, spin, check_failure)
        if plan.rt_priority:
            state.extra["realtime"]["threads"] = thread_policies()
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
        if cg.ok():  # first: the command fades to an exact zero while the graph still ticks
            why = (state.stop.signal_name or "signal") if state.stop.is_set() else (
                "node failure" if state.failure else "end of the run")
            state.extra["stop_fade"] = stop_while_ticking(list(nodes.values()), spin_safe, why)
            for name, rep in state.extra["stop_fade"].items():
                log(f"{name}: force command faded to 0 {rep.get('request_to_zero_ms') or float('nan'):.1f} ms after the "
                    f"stop request ({why}; bound {rep.get('bound_ms', float('nan')):.0f} ms), the loop still ticking")
        if plan.recorder == "process" and cg.ok() and "recorder_failure" not in state.extra:
            # a DDS recorder lags its publishers by up to their history (5 s); destroying them now would drop
            # what it has not acknowledged yet (the bag lost its last 0.2-1.5 s): wait for its acks, bounded
            drain = state.extra["recorder_drain"] = drain_publishers(list(nodes.values()), timeout_s=RECORDER_DRAIN_S)
            if drain["unacked"]:
                log(f"WARNING: the recorder did not acknowledge {len(drain['unacked'])} topic(s) within "
                    f"{RECORDER_DRAIN_S:g} s; the bag misses their last samples: " + ", ".join(drain["unacked"][:6]))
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
        if mon is not None:
            try:
                cg.executor.remove_node(mon.node)
                mon.destroy()
            except Exception:  # noqa: BLE001  (teardown)
                pass
        cg.close()
        set_publish_tap(None)
        if state.extra.get("console_tap") is not None:
            state.extra["console_tap"].close()  # the console sees the end (cli unlinks it once it stopped)
        if tap is not None:  # after the nodes' last messages; the recorder then drains the ring and finalises
            tap.close()
        _stop_recorder_process(state)
        if tap is not None:
            state.extra["tap"] = tap.stats()
            tap.unlink()
            if tap.dropped:
                log(f"WARNING: the bag tap dropped {tap.dropped} of {tap.published} messages (ring full: recorder too slow or dead)")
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
