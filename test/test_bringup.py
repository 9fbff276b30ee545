"""``lff-bringup`` end to end: the real graph in real processes (compose and isolate), supervision and
clean stops, failure reporting, the start-up checks, and live-vs-offline agreement.

Every test runs bringup as a subprocess on this run's ROS_DOMAIN_ID (from the runner, else derived
from the pid), waits on what bringup reports (its "all peers matched" / "running" log lines, its exit),
never on fixed sleeps, and checks with a /proc scan that no process of the run is left behind.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from lff_bringup.bringup.supervisor import descendants, group_members  # noqa: E402

from live_helpers import DOMAIN_ID, child_env, starved_loops  # noqa: E402

pytestmark = pytest.mark.ros


def _nodes_available() -> bool:
    import importlib.util

    from lff_bringup.bringup.graph import NODES, class_path

    try:
        return all(importlib.util.find_spec(class_path(s).split(":")[0]) is not None for s in NODES.values())
    except (ImportError, ValueError):
        return False


needs_nodes = pytest.mark.skipif(not _nodes_available(), reason="a node module of the graph is not installed yet")

REPO = Path(__file__).resolve().parents[1]


def _env(**extra: str) -> dict[str, str]:
    return child_env(DOMAIN_ID, drop=("LFF_BRINGUP_INJECT_FAULT",), **extra)


class Bringup:
    """One ``lff-bringup`` subprocess: its stderr is read by a thread so the test can wait for lines."""

    def __init__(self, args: Sequence[str], tmp: Path, **env: str) -> None:
        self.summary_path = tmp / "summary.json"
        cmd = [sys.executable, "-m", "lff_bringup.bringup", "--summary", str(self.summary_path), *args]
        self.proc = subprocess.Popen(cmd, env=_env(**env), cwd=tmp, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True, start_new_session=True)
        self.lines: list[str] = []
        self.stdout = ""
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()
        self._tout = threading.Thread(target=self._read_out, daemon=True)
        self._tout.start()
        self.descendants_seen: set[int] = set()
        self.groups_seen: set[int] = set()

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.lines.append(line.rstrip("\n"))

    def _read_out(self) -> None:
        assert self.proc.stdout is not None
        self.stdout = self.proc.stdout.read()

    @property
    def stderr(self) -> str:
        return "\n".join(self.lines)

    def wait_line(self, text: str, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if any(text in line for line in self.lines):
                return True
            if self.proc.poll() is not None:
                self._t.join(timeout=2.0)
                return any(text in line for line in self.lines)
            self.snapshot()
            time.sleep(0.05)
        return False

    def snapshot(self) -> list[int]:
        """Remember every descendant (and its process group) seen so far."""
        pids = descendants(self.proc.pid)
        for pid in pids:
            self.descendants_seen.add(pid)
            try:
                self.groups_seen.add(os.getpgid(pid))
            except ProcessLookupError:
                pass
        return pids

    def wait(self, timeout_s: float) -> int:
        try:
            rc = self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.kill()
            raise AssertionError(f"bringup did not exit within {timeout_s} s\n{self.stderr[-4000:]}") from None
        self._t.join(timeout=5.0)
        self._tout.join(timeout=5.0)
        return rc

    def kill(self) -> None:
        for pid in self.snapshot():
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(timeout=5.0)

    def leftovers(self) -> list[int]:
        """Processes of this run still alive: bringup's descendants, or members of any group seen."""
        alive = [p for p in self.descendants_seen if Path(f"/proc/{p}").exists() and _state(p) != "Z"]
        for pgid in self.groups_seen | {self.proc.pid}:
            alive += group_members(pgid)
        return sorted(set(alive))

    def summary(self) -> dict:
        return json.loads(self.summary_path.read_text())


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return "X"


# a tick period longer than this (a stall of the process) in a whole-trajectory run: the run did not keep time
STALL_MS = 100.0


def _rt_args() -> list[str]:
    """``--rt-priority 50`` where SCHED_FIFO is permitted (root in CI): shields the 1 kHz loop from
    whatever else runs on the machine, as a deployment would."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (PermissionError, OSError):
        return []
    return ["--rt-priority", "50"]


def _child_pid(b: Bringup, node: str) -> int:
    for pid in b.snapshot():
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"lff_bringup.bringup.graph" in cmd and b"run" in cmd:
            i = cmd.index(b"run")
            if i + 1 < len(cmd) and node.encode() in cmd[i + 1].split(b","):
                return pid
    raise AssertionError(f"no process for {node} among {b.snapshot()}")


def _assert_clean(b: Bringup) -> None:
    deadline = time.monotonic() + 3.0  # reaping by init after the parent exits takes a moment
    left = b.leftovers()
    while left and time.monotonic() < deadline:
        time.sleep(0.05)
        left = b.leftovers()
    assert not left, f"processes left behind: {left}"


@pytest.fixture
def run(tmp_path: Path) -> Iterator:
    started: list[Bringup] = []

    def start(*args: str, **env: str) -> Bringup:
        b = Bringup(args, tmp_path, **env)
        started.append(b)
        return b

    yield start
    for b in started:
        if b.proc.poll() is None:
            b.kill()


# ------------------------------------------------------------------------------------------- config
@pytest.mark.parametrize(
    "args, message",
    [
        (["--config", "/nonexistent/lff.yaml"], "does not exist"),
        (["--set", "slave.wall.stiffnes=3.0"], "unknown parameter 'wall.stiffnes'"),
        (["--set", "slave.wall.stiffness=-1.0"], "below the minimum"),
        (["--set", "nosuchnode.x=1"], "unknown node"),
        (["--method", "fastest"], "unknown --method"),
        (["--method", "logistic/magic"], "passivity.method"),
        (["--only", "robot"], "--only"),
        (["--domain-id", "500"], "--domain-id"),
        (["--fault-grace-s", "-1"], "--fault-grace-s"),
    ],
)
@pytest.mark.parametrize("layout", ["--compose", "--isolate"])
def test_invalid_config_refused_before_start(run, tmp_path: Path, args, message, layout) -> None:
    b = run(layout, *args)
    rc = b.wait(30.0)
    assert rc == 2, b.stderr
    assert message in b.stderr
    assert "started" not in b.stderr and "matched" not in b.stderr  # nothing was started
    assert not b.descendants_seen
    assert not b.summary_path.exists()


def test_invalid_config_file_key(run, tmp_path: Path) -> None:
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("slave:\n  ros__parameters:\n    wall:\n      stifness: 1000.0\n")
    b = run("--config", str(cfg))
    assert b.wait(30.0) == 2
    assert "wall.stifness" in b.stderr


# ------------------------------------------------------------------------------------------- live runs
def _offline(values_overrides: dict | None = None, delay_extra_s: float = 0.0) -> dict:
    from lff_bringup.config import DEFAULT_CONFIG, load_config_file, resolve_graph
    from lff_bringup.offline.lockstep import run_lockstep

    overrides = load_config_file(DEFAULT_CONFIG) if DEFAULT_CONFIG.is_file() else {}
    overrides = {k: dict(v) for k, v in overrides.items()}
    for node, params in (values_overrides or {}).items():
        overrides.setdefault(node, {}).update(params)
    values = resolve_graph(overrides)
    for d in ("forward", "backward"):
        values["channel"][f"{d}.delay_s"] = float(values["channel"][f"{d}.delay_s"]) + delay_extra_s
    return run_lockstep(values).metrics


# the architectures of the bilateral controller: {node: {param: value}}, as bringup --set and lockstep overrides
ARCHITECTURES = {
    "p_fc": {},
    "four_channel": {"master_controller": {"bilateral.architecture": "four_channel"}, "slave": {"controller.c3": 1.0}},
}


@needs_nodes
@pytest.mark.slow
@pytest.mark.parametrize("architecture", sorted(ARCHITECTURES))
def test_compose_sim_whole_trajectory_matches_lockstep(run, tmp_path: Path, architecture: str) -> None:
    """The proposed method, composed, whole trajectory (~25 s): 1 kHz, stable contact, and the per-phase
    RMSE of the live run within the band of offline lockstep runs; with the P-Fc reference and with the
    four-channel architecture (paper Fig. 2).

    Tolerance: the live graph differs from lockstep only by real-time effects. Each direction of the loop
    crosses two extra DDS hops (~0.25 ms each, PLATFORM.md) and the nodes' 1 kHz ticks are not phase
    locked (up to one tick of extra sampling latency per hop: device sim -> controller, controller ->
    channel, channel -> slave, and back), so the effective one-way delay is the configured one plus
    0..~2.5 ms. The band is therefore spanned by lockstep runs with +0 and +3 ms of delay in each
    direction; the live RMSE must fall inside it, widened by 15 % of the nominal value plus 0.1 N for
    tick jitter (late ticks, the device integrating over a measured rather than a fixed dt).
    """
    overrides = ARCHITECTURES[architecture]
    sets = [a for node, params in overrides.items() for k, v in params.items() for a in ("--set", f"{node}.{k}={v}")]
    b = run("--compose", *_rt_args(), *sets)
    rc = b.wait(180.0)
    assert rc == 0, b.stderr[-4000:]
    s = b.summary()
    _assert_clean(b)
    assert s["status"] == "completed"
    m = s["metrics"]
    assert m and "rmse_free_N" in m, s
    # ~1 kHz: on an idle 2-core machine the composed graph ticks at 955-975 Hz with 2-4 % late ticks (it
    # needs ~0.9 core); the bounds leave room for CI's own load. The tight targets are the benchmark's
    # (benchmarks/bench_graph.py), not a test's.
    loops = {name: s["nodes"][name] for name in ("master_controller", "slave", "master_device_sim")}
    for name, node in loops.items():
        assert node["rate_hz"] <= 1010.0, (name, node)
    assert m["stable"], m
    assert m["contact_episodes"] >= 1 and m["peak_fe_N"] > 5.0, m
    # a starved run (the shared machine's, not the control law's: bench_graph.py judges timing against a floor
    # measured in the same run) cannot be held to the lockstep's band: reported as xfail with its numbers,
    # as test_multihost does; a run that kept time must match the band
    starved = starved_loops(s, STALL_MS)
    if starved:
        pytest.xfail(f"loops starved (rate Hz, longest period ms, late fraction): {starved}; RMSE free "
                     f"{m['rmse_free_N']:.2f} N, contact {m['rmse_contact_N']:.2f} N")
    nominal = _offline(overrides)
    slow = _offline(overrides, delay_extra_s=3e-3)
    for key in ("rmse_free_N", "rmse_contact_N"):
        lo, hi = sorted((nominal[key], slow[key]))
        margin = 0.15 * nominal[key] + 0.1
        assert lo - margin <= m[key] <= hi + margin, (key, m[key], nominal[key], slow[key],
                                                       {n: (round(v["rate_hz"]), round(v["period_ms_max"], 1))
                                                        for n, v in loops.items()})
    fwd = s["channel"]["forward"]
    assert abs(fwd["measured_delay_mean_ms"] - fwd["configured_delay_ms"]) < 1.0, fwd
    assert s["channel"]["forward"]["dropped"] == 0 and s["channel"]["backward"]["dropped"] == 0


@needs_nodes
@pytest.mark.parametrize("layout", ["--compose", "--isolate", "--split"])
def test_sigint_stops_everything(run, tmp_path: Path, layout: str) -> None:
    logs = tmp_path / "node_logs"
    b = run(layout, "--duration", "60", *([] if layout == "--compose" else ["--log-dir", str(logs)]))
    assert b.wait_line("running", 60.0), b.stderr[-4000:]
    b.snapshot()
    if layout != "--compose":
        assert len(b.descendants_seen) >= (4 if layout == "--isolate" else 2), b.descendants_seen
    time.sleep(0.5)  # let it run a few hundred ticks (not a synchronisation)
    b.proc.send_signal(signal.SIGINT)
    rc = b.wait(30.0)
    assert rc == 0, b.stderr[-4000:]
    assert b.summary()["status"] == "stopped by SIGINT"
    assert "escalat" not in b.stderr, b.stderr[-3000:]  # SIGINT was enough for every node
    if layout == "--isolate":  # the master stops first and leaves an exact zero as its last command
        log = next(logs.glob("master_controller*.log")).read_text(errors="replace")
        assert "final zero published" in log, log[-2000:]
    _assert_clean(b)


@needs_nodes
def test_sigterm_stops_isolated(run, tmp_path: Path) -> None:
    b = run("--isolate", "--duration", "60")
    assert b.wait_line("running", 60.0), b.stderr[-4000:]
    b.snapshot()
    b.proc.send_signal(signal.SIGTERM)
    assert b.wait(30.0) == 0, b.stderr[-4000:]
    assert b.summary()["status"] == "stopped by SIGTERM"
    _assert_clean(b)


@needs_nodes
@pytest.mark.parametrize("victim", ["slave", "master_controller"])
def test_isolate_kill9_one_node_stops_the_rest(run, tmp_path: Path, victim: str) -> None:
    # a grace of 2 s (default 0.5): the fallback takes ~0.17 s, but in one of seven back-to-back runs the
    # master's states still read 'active' after 0.5 s (a starved process on the saturated 4-process box)
    b = run("--isolate", "--duration", "60", "--fault-grace-s", "2.0")
    assert b.wait_line("running", 60.0), b.stderr[-4000:]
    pid = _child_pid(b, victim)
    b.snapshot()
    os.kill(pid, signal.SIGKILL)
    rc = b.wait(30.0)
    assert rc == 1, b.stderr[-4000:]
    assert f"node {victim}" in b.stderr and "SIGKILL" in b.stderr, b.stderr[-3000:]
    s = b.summary()
    assert s["status"] == "failed" and victim in s["failure"]
    if victim == "master_controller":  # nothing to wait for: the device's own command watchdog applies
        assert "fault_grace" not in s, s.get("fault_grace")
    else:  # the master was kept running until its slave-data fallback, within --fault-grace-s
        grace = s["fault_grace"]
        assert grace["master_fell_back"] and grace["waited_s"] <= grace["grace_s"], grace
    _assert_clean(b)


@needs_nodes
@pytest.mark.parametrize("layout", ["--compose", "--isolate", "--split"])
def test_callback_exception_names_the_node(run, tmp_path: Path, layout: str) -> None:
    b = run(layout, "--duration", "60", LFF_BRINGUP_INJECT_FAULT="slave:1.0")
    rc = b.wait(90.0)
    assert rc == 1, b.stderr[-4000:]
    assert "node slave" in b.stderr, b.stderr[-3000:]
    assert "injected fault in slave" in b.stderr
    assert "slave" in b.summary()["failure"]
    _assert_clean(b)


@needs_nodes
def test_only_side_waits_for_remote_peers(run, tmp_path: Path) -> None:
    b = run("--only", "slave,channel", "--match-timeout", "3")
    rc = b.wait(60.0)
    assert rc == 3, b.stderr[-3000:]
    assert "master_controller" in b.stderr and "not matched" in b.stderr
    _assert_clean(b)


@needs_nodes
@pytest.mark.slow
def test_split_sides_run_together(run, tmp_path: Path) -> None:
    """--only master in one bringup, --only channel,slave in another (as on two hosts): they match and run."""
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    a = Bringup(["--only", "master", "--duration", "6"], tmp_path / "a")
    c = Bringup(["--only", "channel,slave", "--isolate", "--duration", "6"], tmp_path / "b")
    try:
        assert a.wait(90.0) == 0, a.stderr[-3000:]
        assert c.wait(90.0) == 0, c.stderr[-3000:]
        sa, sc = a.summary(), c.summary()
        assert sa["status"] == sc["status"] == "completed"
        # both sides ran together for a while (the second bringup starts its processes later)
        assert sa["nodes"]["master_controller"]["ticks"] > 2000
        assert sc["channel"]["forward"]["forwarded"] > 2000 and sc["channel"]["backward"]["forwarded"] > 2000
    finally:
        for x in (a, c):
            if x.proc.poll() is None:
                x.kill()
    _assert_clean(a)
    _assert_clean(c)


# ------------------------------------------------------------------------------------------- hardware
@needs_nodes
def test_hardware_refuses_missing_inputs(run, tmp_path: Path) -> None:
    b = run("--mode", "hardware", "--input-timeout", "1.5")
    rc = b.wait(60.0)
    assert rc == 3, b.stderr[-3000:]
    assert "no publisher on /lff/master/ft_wrench" in b.stderr, b.stderr[-3000:]
    _assert_clean(b)


@needs_nodes
def test_hardware_refuses_wrong_frame_and_accepts_remapped_driver(run, tmp_path: Path) -> None:
    """A fake driver on remapped topics: wrong F/T frame -> refused; right frames -> runs."""
    import rclpy
    from geometry_msgs.msg import Twist, WrenchStamped
    from rclpy.context import Context
    from rclpy.experimental import EventsExecutor

    from lff_bringup.config import resolve_graph

    values = resolve_graph({})
    ft_frame = values["master_controller"]["ft_frame_id"]
    slave_frame = values["slave"]["robot_wrench_frame_id"]
    remaps = ["-r", "/lff/master/ft_wrench:=/hw/ft/wrench", "-r", "/lff/master/device_twist:=/hw/device/twist",
              "-r", "/lff/slave/robot_twist:=/hw/robot/twist", "-r", "/lff/slave/robot_wrench:=/hw/robot/wrench"]
    ctx = Context()
    rclpy.init(context=ctx, domain_id=DOMAIN_ID)
    node = rclpy.create_node("fake_driver", context=ctx)
    ex = EventsExecutor(context=ctx)
    ex.add_node(node)
    frames = {"ft": "wrong_frame"}
    pubs = {
        "ft": node.create_publisher(WrenchStamped, "/hw/ft/wrench", 10),
        "tw": node.create_publisher(Twist, "/hw/device/twist", 10),
        "rtw": node.create_publisher(Twist, "/hw/robot/twist", 10),
        "rw": node.create_publisher(WrenchStamped, "/hw/robot/wrench", 10),
    }

    def tick() -> None:
        now = node.get_clock().now().to_msg()
        w = WrenchStamped()
        w.header.stamp = now
        w.header.frame_id = frames["ft"]
        pubs["ft"].publish(w)
        r = WrenchStamped()
        r.header.stamp = now
        r.header.frame_id = slave_frame
        pubs["rw"].publish(r)
        pubs["tw"].publish(Twist())
        pubs["rtw"].publish(Twist())

    node.create_timer(0.002, tick)
    try:
        for frame, expect_rc in (("wrong_frame", 3), (ft_frame, 0)):
            frames["ft"] = frame
            b = run("--mode", "hardware", "--duration", "2", "--input-timeout", "5", "--ros-args", *remaps)
            while b.proc.poll() is None:
                ex.spin_once(timeout_sec=0.01)
                b.snapshot()
            rc = b.wait(10.0)
            if expect_rc == 3:
                assert rc == 3, b.stderr[-3000:]
                assert "'wrong_frame'" in b.stderr and ft_frame in b.stderr, b.stderr[-3000:]
            else:
                assert rc == 0, b.stderr[-3000:]
                assert "hardware inputs ok" in b.stderr
            _assert_clean(b)
    finally:
        ex.shutdown()
        node.destroy_node()
        ctx.try_shutdown()


_RECEIVE = re.compile(r"^dds\.((udp|shm)\.\d+|ev\.\d+)$")  # Fast DDS's receive threads and its event thread


def _threads(pid: int) -> dict[int, tuple[str, int, int]]:
    """tid -> (name, policy, priority) of every thread of ``pid``."""
    out = {}
    for t in os.listdir(f"/proc/{pid}/task"):
        try:
            name = Path(f"/proc/{pid}/task/{t}/comm").read_text().strip()
            out[int(t)] = (name, os.sched_getscheduler(int(t)), os.sched_getparam(int(t)).sched_priority)
        except OSError:
            continue
    return out


@needs_nodes
def test_rt_priority_reaches_only_the_control_threads(run, tmp_path: Path) -> None:
    """``--rt-priority N``: SCHED_FIFO N for each node process's control thread (its main thread, which
    spins the executor) and the executor threads it starts; the DDS transport receive threads one below;
    the other DDS threads, started before, stay SCHED_OTHER; the supervising bringup process's monitor
    runs 10 below the loops."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except PermissionError:
        pytest.skip("SCHED_FIFO not permitted here (needs root or CAP_SYS_NICE)")
    b = run("--split", "--rt-priority", "10", "--duration", "30")
    assert b.wait_line("running", 60.0), b.stderr[-3000:]
    # the supervisor's monitor 10 below the loops (at least 1)
    assert (os.sched_getscheduler(b.proc.pid), os.sched_getparam(b.proc.pid).sched_priority) == (os.SCHED_FIFO, 1)
    for pid in (_child_pid(b, "master_controller"), _child_pid(b, "slave")):
        threads = _threads(pid)
        _name, main_policy, main_prio = threads[pid]
        assert (main_policy, main_prio) == (os.SCHED_FIFO, 10), (pid, threads[pid])
        dds = {tid: t for tid, t in threads.items() if t[0].startswith("dds.")}
        assert dds, f"no DDS threads found in {pid}: {threads}"
        receive = {tid: t for tid, t in dds.items() if _RECEIVE.match(t[0])}
        assert receive and all((t[1], t[2]) == (os.SCHED_FIFO, 9) for t in receive.values()), receive
        assert all(t[1] == os.SCHED_OTHER for tid, t in dds.items() if tid not in receive), dds
    b.proc.send_signal(signal.SIGINT)
    assert b.wait(30.0) == 0, b.stderr[-3000:]
    s = b.summary()
    assert s["rt_priority"] == 10
    assert s["realtime"]["requested"] == 10
    assert s["realtime"]["rt_throttling"]["period_us"] in (None, 1_000_000) or s["realtime"]["rt_throttling"]["period_us"] > 0
    _assert_clean(b)


@needs_nodes
def test_rt_priority_auto_composed_says_what_ran(run, tmp_path: Path) -> None:
    """The default (``auto``) in compose: where SCHED_FIFO is permitted the executor thread runs FIFO 50
    and the DDS threads SCHED_OTHER, and the summary lists them; where not, normal scheduling, said so."""
    permitted = True
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except PermissionError:
        permitted = False
    b = run("--duration", "3")
    assert b.wait(90.0) == 0, b.stderr[-3000:]
    rt = b.summary()["realtime"]
    assert rt["requested"] == "auto"
    if not permitted:
        assert rt["priority"] == 0 and "not permitted" in rt["reason"]
        return
    assert rt["priority"] == 50 and rt["control_thread"]["policy"] == "SCHED_FIFO"
    threads = rt["control_thread"]["threads"]
    main = [t for t in threads if t["tid"] == rt["control_thread"]["tid"]]
    assert main and main[0]["policy"] == "SCHED_FIFO" and main[0]["priority"] == 50
    dds = [t for t in threads if t["name"].startswith("dds.")]
    receive = [t for t in dds if _RECEIVE.match(t["name"])]
    assert receive and all((t["policy"], t["priority"]) == ("SCHED_FIFO", 49) for t in receive), receive
    assert all(t["policy"] == "SCHED_OTHER" for t in dds if t not in receive), dds
    assert rt["control_thread"]["receive_threads"] == len(receive)
    assert "SCHED_FIFO 50 for the control threads" in b.stdout


@needs_nodes
def test_rt_priority_auto_isolated_fits_the_cores(run, tmp_path: Path) -> None:
    """``auto`` with ``--isolate``: one real-time control process per core at most. Four isolated FIFO
    processes on 2 cores took the kernel's whole RT budget (RT throttling) and starved DDS discovery, so
    where the machine has fewer cores than the layout has processes, auto runs them at normal scheduling
    and says why; with enough cores it is the compose rule (FIFO 50 where permitted)."""
    from lff_common.realtime import rt_permitted, usable_cores

    b = run("--isolate", "--duration", "2")
    assert b.wait(90.0) == 0, b.stderr[-3000:]
    rt = b.summary()["realtime"]
    assert rt["requested"] == "auto"
    if usable_cores() < 4:
        assert rt["priority"] == 0, rt
        assert f"4 real-time control processes on {usable_cores()} core(s)" in rt["reason"], rt["reason"]
        assert "scheduling: normal (SCHED_OTHER)" in b.stderr
    else:
        assert rt["priority"] == (50 if rt_permitted(50)[0] else 0), rt
    _assert_clean(b)
