"""lff_common.realtime, without ROS: which thread gets SCHED_FIFO, what a child and an inherited policy
are reset to, and what the summary reports (issue 15)."""

from __future__ import annotations

import os
import subprocess
import sys
import threading

import pytest

from lff_common import realtime as R


def _fifo_permitted() -> bool:
    ok, _why = R.rt_permitted(1)
    return ok


needs_fifo = pytest.mark.skipif(not _fifo_permitted(), reason="SCHED_FIFO not permitted here")


def _in_thread(fn):  # run fn on a fresh thread (its policy dies with it), return its result or raise
    out: dict = {}

    def body() -> None:
        try:
            out["value"] = fn()
        except BaseException as exc:  # noqa: BLE001  (re-raised in the caller)
            out["error"] = exc

    t = threading.Thread(target=body)
    t.start()
    t.join(10.0)
    if "error" in out:
        raise out["error"]
    return out["value"]


@pytest.mark.parametrize("priority", [0, 100, -1])
def test_out_of_range_priority_is_an_error(priority: int) -> None:
    with pytest.raises(R.RealtimeError, match="1..99"):
        R.make_control_thread_realtime(priority)
    with pytest.raises(R.RealtimeError, match="1..99"):
        R.rt_permitted(priority)


def test_rt_permitted_leaves_the_caller_unchanged() -> None:
    before = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
    ok, why = R.rt_permitted(10)
    assert isinstance(ok, bool) and ("permitted" in why)
    assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before


@needs_fifo
def test_only_the_calling_thread_and_its_later_threads_become_fifo() -> None:
    other_ready = threading.Event()
    stop = threading.Event()
    other_tid: list[int] = []

    def other() -> None:  # exists before the promotion: keeps its policy
        other_tid.append(threading.get_native_id())
        other_ready.set()
        stop.wait(10.0)

    t_other = threading.Thread(target=other)
    t_other.start()
    other_ready.wait(5.0)

    def control() -> tuple[dict, int, int, int]:
        rep = R.make_control_thread_realtime(20)
        child_policy: list[int] = []
        c = threading.Thread(target=lambda: child_policy.append(os.sched_getscheduler(0)))
        c.start()
        c.join(5.0)
        return rep, os.sched_getscheduler(0), child_policy[0], os.sched_getscheduler(other_tid[0])

    try:
        rep, mine, child, theirs = _in_thread(control)
    finally:
        stop.set()
        t_other.join(5.0)
    assert rep["policy"] == "SCHED_FIFO" and rep["priority"] == 20
    assert mine == os.SCHED_FIFO and child == os.SCHED_FIFO
    assert theirs == os.SCHED_OTHER
    assert os.sched_getscheduler(0) == os.SCHED_OTHER  # the test's own thread untouched


@needs_fifo
def test_inherited_realtime_is_reset_and_reported() -> None:
    def body() -> tuple[str | None, int, str | None]:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(7))
        was = R.reset_inherited_realtime()
        return was, os.sched_getscheduler(0), R.reset_inherited_realtime()

    was, now, again = _in_thread(body)
    assert was == "SCHED_FIFO 7"
    assert now == os.SCHED_OTHER
    assert again is None  # nothing to reset the second time


@needs_fifo
def test_a_child_of_a_fifo_thread_runs_sched_other_at_the_given_nice() -> None:
    code = "import os; print(os.sched_getscheduler(0), os.getpriority(os.PRIO_PROCESS, 0))"

    def body() -> str:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(5))
        plain = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30).stdout
        reset = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30,
                               preexec_fn=lambda: R.reset_child_scheduling(10)).stdout  # noqa: PLW1509
        return plain + "|" + reset

    plain, reset = _in_thread(body).split("|")
    assert int(plain.split()[0]) == os.SCHED_FIFO  # what lff used to hand its recorder
    policy, nice = (int(x) for x in reset.split())
    assert policy == os.SCHED_OTHER and nice == 10


def test_thread_policies_lists_this_thread() -> None:
    rows = R.thread_policies()
    me = [r for r in rows if r["tid"] == threading.get_native_id()]
    assert me and me[0]["policy"] == "SCHED_OTHER" and me[0]["priority"] == 0
    assert {"tid", "name", "policy", "priority"} <= set(me[0])


@pytest.mark.parametrize("name, receive", [
    ("dds.udp.7411", True), ("dds.shm.7000", True), ("dds.shm.wdog", False), ("dds.ev.0", True),
    ("dds.asyn.0.0", False), ("python", False), ("dds.udp.", False),
])
def test_receive_threads_are_the_transport_ports(name: str, receive: bool) -> None:
    assert bool(R._RECEIVE_THREAD.match(name)) is receive


def test_rt_throttling_reads_the_kernel_budget() -> None:
    b = R.rt_throttling()
    assert set(b) == {"runtime_us", "period_us", "share"}
    if b["period_us"] is not None:  # Linux
        assert b["period_us"] > 0
        assert b["share"] is None or 0.0 <= b["share"] <= 1.0


@pytest.mark.parametrize("processes, cores, over", [
    (1, 1, False), (1, 2, False), (2, 2, False), (3, 2, True), (4, 2, True), (4, 4, False), (5, 4, True)])
def test_rt_overcommitted_when_control_processes_outnumber_the_cores(processes: int, cores: int, over: bool) -> None:
    why = R.rt_overcommitted(processes, cores)
    assert (why is not None) is over
    if over:
        assert f"{processes} real-time control processes on {cores} core(s)" in why and "RT throttling" in why


def test_rt_overcommitted_defaults_to_this_process_affinity() -> None:
    n = R.usable_cores()
    assert n == len(os.sched_getaffinity(0))
    assert R.rt_overcommitted(n) is None and R.rt_overcommitted(n + 1) is not None


@pytest.mark.parametrize("processes, cores", [(0, 2), (-1, 2), (1, 0)])
def test_rt_overcommitted_rejects_nonsense(processes: int, cores: int) -> None:
    with pytest.raises(ValueError):
        R.rt_overcommitted(processes, cores)


class _Clocks:
    """Wall and thread-CPU clocks a test drives: ``advance(wall_s, share)``."""

    def __init__(self) -> None:
        self.t = 100.0
        self.c = 5.0

    def advance(self, wall_s: float, share: float) -> None:
        self.t += wall_s
        self.c += wall_s * share


def test_budget_guard_demotes_only_a_loop_that_needs_a_whole_core(monkeypatch: pytest.MonkeyPatch) -> None:
    k = _Clocks()
    demotions: list[int] = []
    g = R.RtBudgetGuard(0.88, 2.0, 2, clock=lambda: k.t, cpu=lambda: k.c)
    monkeypatch.setattr(g, "_demote", lambda: demotions.append(1) or 3)
    for share in (0.95, 0.5, 0.95, 0.7):  # never two windows in a row over the limit
        k.advance(1.0, share)
        assert g.update() is None  # half a window: nothing judged yet
        k.advance(1.0, share)
        assert g.update() is None
    assert g.last_share == pytest.approx(0.7) and not demotions
    k.advance(2.0, 0.93)
    assert g.update() is None
    k.advance(2.0, 0.97)
    why = g.update()
    assert why and "0.97 of a core" in why and "3 real-time thread(s)" in why and "SCHED_OTHER" in why
    assert demotions == [1] and g.demoted and g.demoted["share"] == pytest.approx(0.97)
    k.advance(2.0, 1.0)
    assert g.update() is None and demotions == [1]  # once


def test_budget_guard_default_limit_is_below_the_kernel_share() -> None:
    share = R.rt_throttling()["share"]
    g = R.RtBudgetGuard()
    assert g.share_limit == pytest.approx((0.95 if share is None else share) - 0.07)


@pytest.mark.parametrize("kwargs", [{"share_limit": 0.0}, {"share_limit": 1.5}, {"window_s": 0.0}, {"windows": 0}])
def test_budget_guard_rejects_nonsense(kwargs: dict) -> None:
    with pytest.raises(ValueError):
        R.RtBudgetGuard(**kwargs)


def test_budget_guard_puts_this_process_realtime_threads_back_to_sched_other() -> None:
    """A real demotion: a FIFO thread that spins for its windows ends SCHED_OTHER, its FIFO sibling too."""
    ok, why = R.rt_permitted(1)
    if not ok:
        pytest.skip(why)
    stop = threading.Event()
    sibling_tid: list[int] = []

    def sibling() -> None:
        sibling_tid.append(threading.get_native_id())
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        stop.wait(10.0)

    t = threading.Thread(target=sibling, daemon=True)
    t.start()
    result: dict = {}

    def control() -> None:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        g = R.RtBudgetGuard(0.5, 0.05, 2)
        import time as _time

        end = _time.monotonic() + 5.0
        while _time.monotonic() < end and g.demoted is None:
            x = 0
            for i in range(20000):  # busy: well over half a core
                x += i
            g.update()
        result["demoted"] = g.demoted
        result["policy"] = os.sched_getscheduler(0)

    c = threading.Thread(target=control, daemon=True)
    c.start()
    c.join(10.0)
    try:
        assert result["demoted"] and result["demoted"]["threads"] >= 2, result
        assert result["policy"] == os.SCHED_OTHER
        assert os.sched_getscheduler(sibling_tid[0]) == os.SCHED_OTHER
    finally:
        stop.set()
        t.join(5.0)
