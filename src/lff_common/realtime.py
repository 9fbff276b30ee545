"""Real-time scheduling of the control thread (Linux), ROS-free.

How real-time Linux wants it, and what was measured here (issue 15, docs/bringup.md):

- SCHED_FIFO for the control thread only: the thread that spins the executor (its tick callbacks
  run there) and the threads it creates after the promotion (rclpy's EventsExecutor starts its timer
  thread on the first spin). It is set after rclpy is initialised and the nodes exist, so the DDS
  threads (created with the context's first node) stay SCHED_OTHER and cannot stall the loop; only
  their transport receive threads, which run when a sample arrives, go one priority below the loop
  (:func:`make_receive_threads_realtime`), so inputs from other processes are not left waiting.
  Promoting the whole process before rclpy starts, as lff did before, also made every child forked
  from it SCHED_FIFO: the recorder's drain loop then ran at the control loop's own priority, and a
  FIFO thread is never preempted by one of equal priority (tick gaps of 70 ms in a recorded run at
  FIFO 50).
- Children started from a real-time thread are reset to SCHED_OTHER (:func:`reset_child_scheduling`,
  as a ``preexec_fn``), at a positive nice for a bulk writer.
- RT throttling: the kernel lets real-time tasks use ``sched_rt_runtime_us`` of every
  ``sched_rt_period_us`` (950 ms of 1 s here) and then stops them for the rest of the period: a FIFO
  thread that never sleeps would stall 50 ms a second. The composed control thread sleeps between
  ticks and uses 0.7-0.8 of one core, below the limit but not far from it on a loaded machine, where the
  same work takes longer; :func:`rt_throttling` reads the limit so the summary records the budget a
  run had.
- One real-time control process per core at most: each 1 kHz Python process spins its own executor and
  DDS stack (0.45-0.6 of a core each here), so four isolated real-time processes on 2 cores asked for
  1.9 cores, the whole budget: RT throttling activated, the loops fell to 880 Hz with 50 ms stalls, and
  every SCHED_OTHER thread (DDS discovery, bringup's supervisor, a probe) was left 5 % of the machine
  (peers not matched within 30 s; a probe saw 68 samples in 30 s). The same layout at normal scheduling
  ran and matched. :func:`rt_overcommitted` says when a layout would do that, so ``--rt-priority auto``
  falls back to normal scheduling.
- A real-time control thread that needs a whole core is throttled: on a machine where the composed
  graph's control thread took 0.95-1.0 of a core, SCHED_FIFO 50 parked it for 50-55 ms once every one
  or two seconds, at the RT period's boundary (master "ft, twist silent for 45-56 ms: command faded out"
  at xx.089 of every other second), while at normal scheduling the same run's longest period was 14 ms.
  :class:`RtBudgetGuard` watches the control thread's own CPU time and, when it uses more of a core than
  the budget leaves room for, puts the process's real-time threads back to SCHED_OTHER, once, and says so.
"""

from __future__ import annotations

import os
import re
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = [
    "DEFAULT_RT_PRIORITY",
    "RealtimeError",
    "RtBudgetGuard",
    "make_control_thread_realtime",
    "make_receive_threads_realtime",
    "reset_child_scheduling",
    "reset_inherited_realtime",
    "rt_permitted",
    "rt_overcommitted",
    "rt_throttling",
    "thread_policies",
]

DEFAULT_RT_PRIORITY = 50  # as ros2_control's controller manager: above normal tasks, below the kernel's 99
_POLICY_NAMES = {getattr(os, n): n for n in ("SCHED_OTHER", "SCHED_FIFO", "SCHED_RR", "SCHED_BATCH", "SCHED_IDLE")
                 if hasattr(os, n)}


class RealtimeError(OSError):
    """SCHED_FIFO could not be set (no root, CAP_SYS_NICE or rtprio limit), or a bad priority."""


def _check_priority(priority: int) -> int:
    p = int(priority)
    if not 1 <= p <= 99:
        raise RealtimeError(f"SCHED_FIFO priority {priority}: must be 1..99")
    return p


def rt_permitted(priority: int = DEFAULT_RT_PRIORITY) -> tuple[bool, str]:
    """Whether this process may use SCHED_FIFO at ``priority``: tried on a short-lived thread, so nothing
    about the caller changes. Returns ``(ok, reason)``."""
    p = _check_priority(priority)
    result: list[tuple[bool, str]] = []

    def attempt() -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(p))
            result.append((True, f"SCHED_FIFO {p} permitted"))
        except (PermissionError, OSError) as exc:
            why = (f"SCHED_FIFO {p} not permitted ({exc.strerror or exc}); needs root, CAP_SYS_NICE or an "
                   "rtprio limit (ulimit -r)")
            result.append((False, why))

    t = threading.Thread(target=attempt, name="lff-rt-probe", daemon=True)
    t.start()
    t.join(5.0)
    return result[0] if result else (False, "the SCHED_FIFO probe thread did not finish")


def make_control_thread_realtime(priority: int) -> dict[str, Any]:
    """SCHED_FIFO ``priority`` for the calling thread only (Linux: pid 0 of ``sched_setscheduler`` is the
    calling thread). Threads it creates afterwards inherit it; threads that already exist keep theirs.
    Raises :class:`RealtimeError` when not permitted."""
    p = _check_priority(priority)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(p))
    except (PermissionError, OSError) as exc:
        raise RealtimeError(f"cannot set SCHED_FIFO {p} on the control thread ({exc.strerror or exc}); needs "
                            "root, CAP_SYS_NICE or an rtprio limit (ulimit -r)") from exc
    return {"policy": "SCHED_FIFO", "priority": p, "tid": threading.get_native_id(),
            "thread": threading.current_thread().name}


# Fast DDS's transport receive threads are named after their port ("dds.udp.7411", "dds.shm.7000"); its
# event thread ("dds.ev.0") sends the heartbeats, acknowledgements and discovery announcements on time.
# Left SCHED_OTHER: the shared-memory watchdog ("dds.shm.wdog") and the asynchronous writer ("dds.asyn.0.0",
# the one seen spinning for minutes after a peer's SIGKILL). With the event thread SCHED_OTHER under a
# real-time isolated graph, discovery of a new process took over 30 s and a DDS recorder lost samples
# its reliable readers could not get repaired in time.
_RECEIVE_THREAD = re.compile(r"^dds\.((udp|shm)\.\d+|ev\.\d+)$")


def make_receive_threads_realtime(priority: int) -> list[dict[str, Any]]:
    """SCHED_FIFO ``priority`` (one below the control thread's, by the callers) for this process's DDS
    receive threads and its event thread, so samples from other processes (drivers, the other half of a
    split graph, the channel over the network) are taken off the transport as they arrive, and heartbeats,
    acknowledgements and discovery go out on time, even on a busy machine; they run when data arrives or
    a protocol timer fires. Returns what was promoted (empty with an RMW that names its threads otherwise)."""
    p = _check_priority(priority)
    done = []
    for t in thread_policies():
        if _RECEIVE_THREAD.match(t["name"]) and t["policy"] == "SCHED_OTHER":
            try:
                os.sched_setscheduler(t["tid"], os.SCHED_FIFO, os.sched_param(p))
            except OSError:
                continue
            done.append({**t, "policy": "SCHED_FIFO", "priority": p})
    return done


def reset_child_scheduling(nice: int = 0) -> None:
    """For ``subprocess.Popen(preexec_fn=...)``: the child gets SCHED_OTHER at ``nice`` whatever the forking
    thread had (a FIFO parent's children are FIFO otherwise). Best effort: never fails the fork."""
    try:
        if os.sched_getscheduler(0) != os.SCHED_OTHER:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        if nice:
            os.setpriority(os.PRIO_PROCESS, 0, int(nice))
    except OSError:
        pass


def reset_inherited_realtime() -> str | None:
    """Call first thing in a process that will start DDS: a real-time policy inherited from the parent
    (a test or a shell at SCHED_FIFO) would make every thread started later real time too, the DDS
    threads included, where one busy thread starves the machine (a Fast DDS thread spinning after its
    peer was SIGKILLed held both cores at FIFO 10 for minutes). Resets the calling thread to SCHED_OTHER
    and returns what it had (None when it was not real time)."""
    try:
        pol = os.sched_getscheduler(0)
        if pol not in (os.SCHED_FIFO, os.SCHED_RR):
            return None
        was = f"{_POLICY_NAMES.get(pol, pol)} {os.sched_getparam(0).sched_priority}"
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except OSError:
        return None
    return was


def usable_cores() -> int:
    """The CPUs this process may run on (its affinity mask, not the machine's count)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def rt_overcommitted(processes: int, cores: int | None = None) -> str | None:
    """Why ``processes`` real-time control processes would overcommit ``cores`` CPUs (default: this
    process's affinity), or None when they fit. Each is a 1 kHz loop that never sleeps long; more of them
    than cores takes the kernel's whole real-time budget and starves every normal thread (module
    docstring: measured with four isolated processes on 2 cores)."""
    if processes < 1:
        raise ValueError(f"processes {processes}: must be >= 1")
    n = usable_cores() if cores is None else int(cores)
    if n < 1:
        raise ValueError(f"cores {cores}: must be >= 1")
    if processes <= n:
        return None
    return (f"{processes} real-time control processes on {n} core(s): their loops would take the kernel's "
            "whole real-time budget (RT throttling) and starve DDS discovery and every normal thread")


def rt_throttling() -> dict[str, Any]:
    """The kernel's real-time budget: ``runtime_us`` of every ``period_us`` (``runtime_us`` -1: unlimited)."""
    out: dict[str, Any] = {}
    for key, name in (("runtime_us", "sched_rt_runtime_us"), ("period_us", "sched_rt_period_us")):
        try:
            out[key] = int(Path("/proc/sys/kernel", name).read_text().strip())
        except (OSError, ValueError):
            out[key] = None
    rt, per = out.get("runtime_us"), out.get("period_us")
    out["share"] = (None if rt is None or per in (None, 0) else 1.0 if rt < 0 else rt / per)
    return out


def thread_policies() -> list[dict[str, Any]]:
    """Every thread of this process: tid, name, scheduling policy and priority (what ran, for the summary)."""
    out = []
    task = Path("/proc/self/task")
    try:
        tids = sorted(int(t) for t in os.listdir(task))
    except OSError:
        return out
    for tid in tids:
        try:
            comm = (task / str(tid) / "comm").read_text().strip()
            pol = os.sched_getscheduler(tid)
            prio = os.sched_getparam(tid).sched_priority
        except OSError:
            continue  # the thread ended meanwhile
        out.append({"tid": tid, "name": comm, "policy": _POLICY_NAMES.get(pol, str(pol)), "priority": prio})
    return out


class RtBudgetGuard:
    """Demotes a real-time control loop that would be throttled (module docstring).

    Call :meth:`update` from the control thread itself (between spins): it compares the thread's CPU
    time with the wall time over windows of ``window_s``; when ``windows`` windows in a row each used
    more of a core than ``share_limit`` (default: the kernel's RT share minus 0.07, 0.88 with the usual
    950/1000 ms), every SCHED_FIFO/SCHED_RR thread of this process goes to SCHED_OTHER, once (a start-up
    burst is not a loop that needs a whole core). Returns the reason when it demoted on this call, else
    None; :attr:`demoted` keeps it (for the run's summary)."""

    def __init__(self, share_limit: float | None = None, window_s: float = 1.0, windows: int = 2, *,
                 clock: Callable[[], float] = time.monotonic, cpu: Callable[[], float] = time.thread_time) -> None:
        if share_limit is None:
            share = rt_throttling().get("share")
            share_limit = (0.95 if share is None else float(share)) - 0.07
        if not 0.0 < share_limit <= 1.0:
            raise ValueError(f"share_limit {share_limit}: must be in (0, 1]")
        if not window_s > 0.0:
            raise ValueError(f"window_s {window_s}: must be > 0")
        if windows < 1:
            raise ValueError(f"windows {windows}: must be >= 1")
        self.share_limit = float(share_limit)
        self.window_s = float(window_s)
        self.windows = int(windows)
        self._over = 0
        self._clock, self._cpu = clock, cpu
        self._t0, self._c0 = clock(), cpu()
        self.demoted: dict[str, Any] | None = None
        self.last_share: float | None = None

    def update(self) -> str | None:
        if self.demoted is not None:
            return None
        t, c = self._clock(), self._cpu()
        if t - self._t0 < self.window_s:
            return None
        share = (c - self._c0) / (t - self._t0)
        self._t0, self._c0 = t, c
        self.last_share = share
        self._over = self._over + 1 if share > self.share_limit else 0
        if self._over < self.windows:
            return None
        threads = self._demote()
        why = (f"the control thread used {share:.2f} of a core over {self.windows} x {self.window_s:g} s, more than the kernel's "
               f"real-time budget leaves room for (limit {self.share_limit:.2f}): SCHED_FIFO would be parked "
               f"for ~50 ms each RT period; {threads} real-time thread(s) of this process now SCHED_OTHER")
        self.demoted = {"share": share, "share_limit": self.share_limit, "threads": threads, "reason": why}
        return why

    def _demote(self) -> int:
        """This process's SCHED_FIFO/SCHED_RR threads to SCHED_OTHER (the calling thread first)."""
        done = 0
        rt_policies = {getattr(os, n) for n in ("SCHED_FIFO", "SCHED_RR") if hasattr(os, n)}
        try:
            if os.sched_getscheduler(0) in rt_policies:
                os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
                done += 1
        except OSError:
            pass
        me = threading.get_native_id()
        for t in thread_policies():
            if t["tid"] == me or t["policy"] not in ("SCHED_FIFO", "SCHED_RR"):
                continue
            try:
                os.sched_setscheduler(t["tid"], os.SCHED_OTHER, os.sched_param(0))
                done += 1
            except OSError:
                pass
        return done
