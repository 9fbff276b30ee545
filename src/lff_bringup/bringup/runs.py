"""What the composed and the isolated runs share: the stop flag (SIGINT/SIGTERM), the run's state, the
wait for every peer, the run loop and the recorder process."""

from __future__ import annotations

import os
import signal
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from lff_common.realtime import reset_child_scheduling

from . import graph as G
from .monitor import Monitor
from .plan import Plan, RunIncomplete, StartupError, _recorder_exe, log

__all__ = ["StopFlag", "RunState"]


# ------------------------------------------------------------------------------------------- stop flag
class StopFlag:
    """SIGINT/SIGTERM -> flag (checked by the run loops); a second signal while stopping is ignored so
    the orderly shutdown is not cut short. Restores the previous handlers on ``restore()``.

    ``on_signal`` callbacks run in the handler itself (the main thread, between two bytecodes of a 1 kHz
    callback at the latest): the composed master's ``request_stop``, so its command starts fading within
    a tick of the signal instead of when the run loop next looks (up to 50 ms later)."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.signal_name = ""
        self.on_signal: list[Any] = []
        self._old: dict[int, Any] = {}
        if threading.current_thread() is threading.main_thread():
            for signum in (signal.SIGINT, signal.SIGTERM):
                self._old[signum] = signal.signal(signum, self._handler)

    def _handler(self, signum: int, _frame: Any) -> None:
        if not self.event.is_set():
            self.signal_name = signal.Signals(signum).name
            for fn in self.on_signal:
                fn(self.signal_name)
        self.event.set()

    def is_set(self) -> bool:
        return self.event.is_set()

    def restore(self) -> None:
        for signum, old in self._old.items():
            signal.signal(signum, old)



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
    if plan.recorder == "tap":
        graph.add(G.RECORDER.name)  # the tap carries the key topics: the recorder only has to be there
    elif plan.recorder:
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



def _recorder_params(plan: Plan, Parameter: Any) -> list[Any]:
    return [Parameter("bag", Parameter.Type.STRING, str(plan.args.record.resolve()))]


RECORDER_NICE = 10  # the tap recorder's: the ring (~25 s) absorbs its stalls


def _start_recorder_process(plan: Plan, tap: str | None = None) -> Any:
    """``lff-recorder`` in its own session (its bag from ``--record``; ``tap``: the bag tap's file)."""
    import subprocess

    from .supervisor import _pdeathsig, child_env

    exe = _recorder_exe() or "lff-recorder"
    cmd = [exe, "--ros-args", "-r", f"__node:={G.RECORDER.name}", "-p", f"bag:={plan.args.record.resolve()}",
           *(["-p", f"tap:={tap}"] if tap else []), *plan.ros_args]
    # A DDS recorder (no tap) has only its readers' history (5 s) to absorb a stall: at nice 10 next to a
    # 1.35-core control process its readers fell behind and lost up to 20 % of a 5 s run (the reader's
    # KEEP_LAST evicting the oldest); it runs at nice 0, like `ros2 bag record`
    nice = RECORDER_NICE if tap else 0

    def preexec() -> None:  # between fork and exec
        _pdeathsig()
        # never the control thread's SCHED_FIFO (a child inherits its forking thread's); a bulk writer
        # fed by a ring yields to the loop
        reset_child_scheduling(nice)

    return subprocess.Popen(cmd, env=child_env(plan.domain_id, executable=exe), start_new_session=True,
                            preexec_fn=preexec, stdin=subprocess.DEVNULL)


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
