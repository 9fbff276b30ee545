"""Hardware mode against stand-in drivers (issue 14): ``lff-bringup --mode hardware`` (the real master
controller, channel and slave) and two stand-in driver processes (test/standin_drivers.py: a device with its
operator, a robot) that speak exactly the declared message types at 1 kHz, each in its own process.

- every type combination closes the loop: the paper trajectory (one push) reaches the wall stably, the
  slave follows, the commands arrive in the declared types, and the per-phase RMSE falls in the live band
  of the offline lockstep (as test_bringup's sim-mode band, when the loops ran at ~1 kHz);
- malformed samples of each type are rejected and counted by kind, per input;
- a driver that stops publishing makes the command it receives fade to an exact zero (force) or to the
  measured pose (pose command) within the watchdog bound.

Timing-sensitive: run under the live lock (``flock /tmp/lff-live.lock scripts/run_tests.sh ...``). Each
test uses the run's ROS_DOMAIN_ID, bounded waits, and kills every process it started (process groups).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")

from live_helpers import DOMAIN_ID, child_env  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[1]
STANDIN = REPO / "test" / "standin_drivers.py"
# the band is asserted when every loop ran at least this fast (a starved machine runs the loops at half
# rate: then it is printed, as test_multihost does)
BAND_RATE_HZ = 900.0
# watchdog bound of a silent driver: input timeout 20 ms + fade 50 ms + one tick, plus delivery and a
# loaded machine's scheduling (the stand-in's own timer, the command's DDS hop)
FADE_BOUND_S = 0.020 + 0.050 + 0.001 + 0.030
# Scheduling of the stand-ins. Alone with the check (no graph) they run SCHED_FIFO 40, as real drivers run,
# so the check's rate step measures them, not the machine. Beside the real-time graph they run SCHED_OTHER:
# its control thread takes ~0.94 of a core in hardware mode and each Python stand-in ~0.35, more than the
# kernel's real-time budget (sched_rt_runtime_us, 95 %) on 2 cores; RT throttling then stalls every
# real-time thread for 20-35 ms at each 1 s period boundary (both drivers "silent" at the same instant
# every second), a delay inside the device's local LFF loop that drove it unstable (measured: cmd at the
# 60 N limit, the robot beyond 5 m/s). Real drivers cost a fraction of that.
STANDIN_RT_PRIORITY = 40
STANDIN_RT_BESIDE_GRAPH = 0


def _env() -> dict[str, str]:
    return child_env(DOMAIN_ID, drop=("LFF_BRINGUP_INJECT_FAULT",))


class Procs:
    """The processes of one test, each in its own session; :meth:`close` kills what is left."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, cmd: list[str]) -> subprocess.Popen:
        log = open(self.tmp / f"{name}.log", "w")
        p = subprocess.Popen(cmd, env=_env(), cwd=self.tmp, stdout=log, stderr=subprocess.STDOUT, text=True,
                             start_new_session=True)
        self.procs[name] = p
        return p

    def standin(self, role: str, *args: str, rt_priority: int = STANDIN_RT_BESIDE_GRAPH) -> Path:
        trace = self.tmp / f"{role}.npz"
        ready = self.tmp / f"{role}.ready"
        self.start(role, [sys.executable, str(STANDIN), "--role", role, "--trace", str(trace), "--ready-file",
                          str(ready), "--rt-priority", str(rt_priority), *args])
        deadline = time.monotonic() + 30.0
        while not ready.exists() and time.monotonic() < deadline:
            assert self.procs[role].poll() is None, self.log(role)
            time.sleep(0.05)
        assert ready.exists(), self.log(role)
        return trace

    def bringup(self, *args: str) -> None:
        self.start("bringup", [sys.executable, "-m", "lff_bringup.bringup", "--mode", "hardware", "--summary",
                               str(self.tmp / "summary.json"), "--quiet", *args])

    def wait(self, name: str, timeout_s: float) -> int:
        try:
            return self.procs[name].wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            pytest.fail(f"{name} still running after {timeout_s} s: {self.log(name)[-3000:]}")

    def log(self, name: str) -> str:
        path = self.tmp / f"{name}.log"
        return path.read_text(errors="replace") if path.exists() else ""

    def summary(self) -> dict:
        return json.loads((self.tmp / "summary.json").read_text())

    def close(self) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGINT)
                except ProcessLookupError:
                    continue
        deadline = time.monotonic() + 10.0
        for p in self.procs.values():
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=5.0)
        for p in self.procs.values():  # nothing of any group is left
            try:
                os.killpg(p.pid, 0)
            except ProcessLookupError:
                continue
            os.killpg(p.pid, signal.SIGKILL)
            pytest.fail(f"process group {p.pid} still alive after its leader exited")


@pytest.fixture
def procs(tmp_path: Path):
    p = Procs(tmp_path)
    try:
        yield p
    finally:
        p.close()


# type combinations: (bringup --set overrides, device stand-in args, robot stand-in args)
COMBOS = {
    "stamped": (
        {"master_controller": {"types.ft_wrench": "WrenchStamped", "types.device_twist": "TwistStamped",
                               "types.force_command": "Float64MultiArray", "types.device_position": "PoseStamped"},
         "slave": {"types.robot_twist": "TwistStamped", "types.robot_wrench": "WrenchStamped",
                   "types.command": "Float64MultiArray", "types.robot_position": "PoseStamped"}},
        ["--ft-type", "WrenchStamped", "--twist-type", "TwistStamped", "--command-type", "Float64MultiArray",
         "--position-type", "PoseStamped", "--base", "0.3", "-0.1", "0.2"],
        ["--ft-type", "WrenchStamped", "--twist-type", "TwistStamped", "--command-type", "Float64MultiArray",
         "--position-type", "PoseStamped", "--base", "0.5", "0.0", "0.4"],
    ),
    "unstamped": (
        {"master_controller": {"types.ft_wrench": "Wrench", "types.device_twist": "Twist",
                               "types.force_command": "Wrench", "types.device_position": "Point"},
         "slave": {"types.robot_twist": "Twist", "types.robot_wrench": "Wrench", "types.command": "Wrench",
                   "types.robot_position": "Point"}},
        ["--ft-type", "Wrench", "--twist-type", "Twist", "--command-type", "Wrench", "--position-type", "Point",
         "--base", "-0.2", "0.0", "0.0"],
        ["--ft-type", "Wrench", "--twist-type", "Twist", "--command-type", "Wrench", "--position-type", "Point"],
    ),
    "pose": (
        {"slave": {"command": "pose", "types.robot_twist": "TwistStamped", "types.robot_wrench": "Wrench",
                   "types.robot_position": "PoseStamped"}},
        [],
        ["--ft-type", "Wrench", "--twist-type", "TwistStamped", "--command-type", "PoseStamped",
         "--position-type", "PoseStamped", "--base", "0.45", "0.1", "0.3"],
    ),
}


def _sets(overrides: dict) -> list[str]:
    return [a for node, params in overrides.items() for k, v in params.items() for a in ("--set", f"{node}.{k}={v}")]


def _metrics(t, f_h, f_e, x_m, x_s) -> dict:
    """Per-run metrics computed alike for the live traces and the lockstep (contact from F_e)."""
    from lff_bringup.offline.metrics import summarize

    return summarize(t=t, f_h=f_h, f_e=f_e, x_m=x_m, x_s=x_s, gamma=np.zeros_like(t), violation_perceived_J=0.0,
                     violation_power_J=0.0, method="tdpa", phase_contact=None)


def _offline(overrides: dict, extra_delay_s: float = 0.0) -> dict:
    from lff_bringup.config import resolve_graph
    from lff_bringup.offline.lockstep import run_lockstep

    ov = {"master_device_sim": {"trajectory.pushes": 1}}
    if overrides.get("slave", {}).get("command") == "pose":
        ov["slave"] = {"command": "pose"}
    if extra_delay_s:
        ov["channel"] = {"forward.delay_s": 0.015 + extra_delay_s, "backward.delay_s": 0.015 + extra_delay_s}
    s = run_lockstep(resolve_graph(ov)).series
    start = np.argmax(np.abs(s["x_d"]) > 0.0)
    sl = slice(start, None)
    return _metrics(s["t"][sl], s["f_h"][sl], s["f_e"][sl], s["x_m"][sl], s["x_s"][sl])


@pytest.mark.parametrize("combo", sorted(COMBOS))
def test_each_type_combination_closes_the_loop_like_the_sim(procs: Procs, combo: str) -> None:
    overrides, dev_args, robot_args = COMBOS[combo]
    # the operator starts 4 s after the device's first command: the master commands the device from its
    # fallback on, before the slave side is up; with 1 s the robot's first command came up to 0.9 s after
    # the operator had started (slave discovery on a busy machine), the pose slave then took up the loop with
    # the device 60-90 mm ahead, an offset the channel's TDPA let close only over seconds (no jump at the
    # engagement), and the tracking check failed on a start-up race, not on the loop
    run_s, start_delay_s = 26.0, 4.0
    robot = procs.standin("robot", "--run-s", str(run_s + 15), *robot_args)
    device = procs.standin("device", "--run-s", str(run_s + 15), "--operator", "trajectory", "--pushes", "1",
                           "--start-delay", str(start_delay_s), *dev_args)
    procs.bringup("--duration", str(run_s), *_sets(overrides))
    rc = procs.wait("bringup", run_s + 90.0)
    assert rc == 0, procs.log("bringup")[-4000:]
    procs.close()  # the stand-ins write their traces on SIGINT
    s = procs.summary()
    assert "hardware inputs ok" in procs.log("bringup")
    d, r = np.load(device), np.load(robot)
    mc, sl = s["nodes"]["master_controller"], s["nodes"]["slave"]
    assert mc["driver_types"] == {k.split(".", 1)[1]: v for k, v in {
        "types.ft_wrench": "WrenchStamped", "types.device_twist": "Twist", "types.force_command": "WrenchStamped",
        "types.device_position": "none", **overrides.get("master_controller", {})}.items()}
    # the commands arrived in the declared types (the stand-ins subscribe only those) at about the loop rate
    assert len(d["cmd"]) > 0.5 * run_s * 1000 * 0.5 and len(r["cmd"]) > 0.5 * run_s * 1000 * 0.5
    if overrides.get("master_controller", {}).get("types.device_position", "none") != "none":
        # x_m from the measured position (ticks that had a new sample: samples arrive in bursts between
        # the ticks of two unsynchronised 1 kHz loops, the ticks in between integrate from the last one)
        assert mc["x_measured_ticks"] > 0.05 * mc["ticks"], mc
    if overrides.get("slave", {}).get("types.robot_position", "none") != "none":
        assert sl["x_measured_ticks"] > 0.05 * sl["ticks"], sl
    # rejections: only samples a stall made stale
    for node in (mc, sl):
        kinds = {k for reasons in node["rejected_by_input"].values() for k in reasons}
        assert kinds <= {"old"}, node["rejected_by_input"]

    # the live loop from the drivers' side: the device's handle force and position, the robot's F_e and x
    t0 = d["t"][np.argmax(np.abs(d["x_d"]) > 0.0)]
    assert np.any(np.abs(d["x_d"]) > 0.0), "the trajectory never started (no command reached the device)"
    assert len(r["cmd_t"]) and r["cmd_t"][0] < t0, (
        f"the robot's first command came {r['cmd_t'][0] - t0:+.2f} s after the operator started: the slave side "
        f"was not up {start_delay_s:g} s after the device's first command")
    sel = d["t"] >= t0
    t = d["t"][sel]
    f_e = np.interp(t, r["t"], r["f"])
    x_s = np.interp(t, r["t"], r["x"])
    live = _metrics(t, d["f"][sel], f_e, d["x"][sel], x_s)
    assert live["stable"], live
    assert live["peak_fe_N"] > 5.0 and live["contact_episodes"] >= 1, live
    assert np.max(d["x"]) > 0.2, "the device never reached the wall"
    # in free motion (robot force < 0.5 N): in contact the wall holds the robot while the operator pushes the
    # device deeper, a position difference that is the contact (seen: 50-67 mm at the push's peak, so the
    # whole-run figure went from 14 to 34 mm with how hard a run pushed)
    free = np.abs(f_e) < 0.5
    assert free.mean() > 0.5, f"free motion only {free.mean():.0%} of the run"
    err = np.interp(t + 0.015, r["t"], r["x"]) - d["x"][sel]
    lag = np.sqrt(np.mean(err[free] ** 2))
    print(f"[drivers] {combo}: robot - device position in free motion rms {lag * 1e3:.1f} mm "
          f"(whole run {np.sqrt(np.mean(err ** 2)) * 1e3:.1f} mm)")
    assert lag < 0.02, f"the robot does not follow the device in free motion: rms {lag * 1e3:.1f} mm"

    nominal, slow = _offline(overrides), _offline(overrides, 3e-3)
    rates = {n: s["nodes"][n]["rate_hz"] for n in ("master_controller", "slave")}
    line = (f"[drivers] {combo}: live RMSE free {live['rmse_free_N']:.3f} N contact {live['rmse_contact_N']:.3f} N; "
            f"offline {nominal['rmse_free_N']:.3f}/{nominal['rmse_contact_N']:.3f} (+3 ms: "
            f"{slow['rmse_free_N']:.3f}/{slow['rmse_contact_N']:.3f}); loop rates {rates}; stand-in missed ticks "
            f"device {int(d['missed_ticks'])} robot {int(r['missed_ticks'])}")
    print(line)
    if min(rates.values()) < BAND_RATE_HZ:
        print(f"[drivers] {combo}: RMSE band NOT asserted, loops at {rates} (< {BAND_RATE_HZ:g} Hz)")
        return
    for key in ("rmse_free_N", "rmse_contact_N"):
        lo, hi = sorted((nominal[key], slow[key]))
        margin = 0.15 * nominal[key] + 0.1
        assert lo - margin <= live[key] <= hi + margin, (key, live[key], nominal[key], slow[key], line)


@pytest.mark.parametrize("combo", ["stamped", "unstamped"])
def test_malformed_samples_of_each_type_are_rejected_and_counted(procs: Procs, combo: str) -> None:
    overrides, dev_args, robot_args = COMBOS[combo]
    n = 20
    bad = ["--malformed-at", "2.0", "--malformed-count", str(n)]
    robot = procs.standin("robot", "--run-s", "30", *robot_args, *bad)
    device = procs.standin("device", "--run-s", "30", "--operator", "idle", *dev_args, *bad)
    procs.bringup("--duration", "6", *_sets(overrides))
    # (the stand-ins send them from 2 s after the first command they receive: the nodes are running)
    rc = procs.wait("bringup", 90.0)
    assert rc == 0, procs.log("bringup")[-4000:]
    procs.close()
    s = procs.summary()
    sent = {"device": json.loads(str(np.load(device)["malformed_sent"])),
            "robot": json.loads(str(np.load(robot)["malformed_sent"]))}
    stamped = combo == "stamped"
    expected = {  # node, input key, stand-in, stand-in stream
        ("master_controller", "ft", "device", "ft"), ("master_controller", "twist", "device", "twist"),
        ("master_controller", "position", "device", "position"), ("slave", "robot_twist", "robot", "twist"),
        ("slave", "robot_wrench", "robot", "ft"), ("slave", "robot_position", "robot", "position"),
    }
    for node, key, role, stream in sorted(expected):
        got = s["nodes"][node]["rejected_by_input"].get(key, {})
        kinds = sent[role][stream]
        assert kinds.get("bytes", 0) == n and kinds.get("nan", 0) == n, (role, stream, kinds)
        # (best-effort delivery on a loaded machine may lose a few)
        assert 0.8 * n <= got.get("malformed", 0) <= n, (node, key, got)
        assert 0.8 * n <= got.get("non_finite", 0) <= n, (node, key, got)
        if stamped:
            assert kinds.get("frame", 0) == n
            assert 0.8 * n <= got.get("frame", 0) <= n, (node, key, got)
        else:
            assert "frame" not in got, (node, key, got)  # no header, no frame to check
    print(f"[drivers] malformed, {combo}: " + json.dumps({n: s["nodes"][n]["rejected_by_input"]
                                                           for n in ("master_controller", "slave")}))
    for node in ("master_controller", "slave"):  # the total the node reports (MasterState.rejected_samples)
        by_input = s["nodes"][node]["rejected_by_input"]
        assert s["nodes"][node]["rejected_samples"] == sum(sum(v.values()) for v in by_input.values()), node


@pytest.mark.parametrize("robot_kind", ["force", "pose"])
def test_a_silent_driver_makes_the_command_fade_within_the_watchdog_bound(procs: Procs, robot_kind: str) -> None:
    """The operator pushes along +x from 4.0 s to 5.0 s after the first command (bringup's start-up check
    is done by then): the device moves, the slave follows, both commands are nonzero. The robot's driver
    goes silent 0.3 s after the first nonzero command it receives, the device's 4.6 s after its first
    command, in the push. Each stand-in records the commands it
    receives: from its last sample to an exact zero force (or, for the pose command, a reference equal to
    the robot's last measured position: zero spring force) within FADE_BOUND_S."""
    overrides = COMBOS["pose"][0] if robot_kind == "pose" else {}
    robot_args = COMBOS["pose"][2] if robot_kind == "pose" else []
    robot = procs.standin("robot", "--run-s", "40", *robot_args, "--times-from", "motion", "--silent-after", "0.3")
    device = procs.standin("device", "--run-s", "40", "--operator", "push", "--push-at", "4.0",
                           "--silent-after", "4.6")
    procs.bringup("--duration", "7", *_sets(overrides))
    rc = procs.wait("bringup", 90.0)
    assert rc == 0, procs.log("bringup")[-4000:]
    procs.close()
    log = procs.log("bringup")
    assert "silent" in log
    for trace, what in ((device, "device force command"), (robot, f"robot {robot_kind} command")):
        z = np.load(trace)
        t_last = float(z["last_publish_s"])
        t, cmd = z["cmd_t"], z["cmd"]
        before = cmd[(t > t_last - 0.2) & (t <= t_last)]
        if what.startswith("robot pose"):
            # the slave holds the last position it received: one of the last the robot published (best
            # effort: the very last may be lost), exactly (the pose reference minus the base)
            sent = z["x"][(z["t"] <= t_last + 1e-6) & (z["t"] > t_last - 0.02)]
            x_last = float(sent[-1])
            assert before.size and np.max(np.abs(before - x_last)) > 5e-4, (what, before[-5:], x_last)
            held = t > t_last + FADE_BOUND_S
            assert held.any()
            target = float(cmd[held][-1])
            assert np.min(np.abs(sent - target)) < 1e-9, (what, target, sent[-5:])
            done = t[(t > t_last) & (np.abs(cmd - target) < 1e-9)]
        else:
            assert before.size and np.max(np.abs(before)) > 0.2, (what, before[-5:])  # nonzero when it went silent
            done = t[(t > t_last) & (cmd == 0.0)]
        assert done.size, f"{what}: never faded after the driver went silent"
        fade = float(done[0] - t_last)
        print(f"[drivers] {what}: faded {fade * 1e3:.1f} ms after the driver's last sample (bound "
              f"{FADE_BOUND_S * 1e3:.0f} ms)")
        assert fade <= FADE_BOUND_S, (what, fade)
        after = cmd[t > done[0]]
        if what.startswith("robot pose"):
            assert np.all(np.abs(after - target) < 1e-9), what
        else:
            assert np.all(after == 0.0), what


# ------------------------------------------------------------------------------------------- --check
def _check(procs: Procs, *args: str, timeout_s: float = 120.0) -> tuple[int, str, dict]:
    procs.start("check", [sys.executable, "-m", "lff_bringup.bringup", "--mode", "hardware", "--check-only",
                          "--summary", str(procs.tmp / "summary.json"), "--settle", "0.5", "--input-timeout", "10",
                          *args])
    rc = procs.wait("check", timeout_s)
    out = procs.log("check")
    path = procs.tmp / "check.json"
    return rc, out, json.loads(path.read_text()) if path.exists() else {}


def _steps(result: dict) -> dict[str, dict]:
    return {s["step"]: s for s in result.get("steps", [])}


def test_check_passes_every_step_with_good_drivers_and_consent(procs: Procs) -> None:
    """Both sides' drivers as configured, the operator lets go, then pushes along +x (14 s after the
    stand-in started: after the bias step), and consents to the test force: every step passes, each with
    its measured numbers."""
    procs.standin("robot", "--run-s", "120", rt_priority=STANDIN_RT_PRIORITY)
    procs.standin("device", "--run-s", "120", "--operator", "push", "--times-from", "start", "--push-at", "14",
                   rt_priority=STANDIN_RT_PRIORITY)
    rc, out, result = _check(procs, "--consent-test-force", "--push-timeout", "30")
    assert rc == 0, out[-4000:]
    assert "[check] all checks passed" in out
    steps = _steps(result)
    assert list(steps) == ["inputs", "frames/stamps", "ft bias", "sign", "command path", "e-stop / watchdog"], out
    assert all(s["passed"] for s in steps.values()), out
    rates = steps["inputs"]["numbers"]
    assert set(rates) == {"/lff/master/ft_wrench", "/lff/master/device_twist", "/lff/slave/robot_twist",
                          "/lff/slave/robot_wrench"}
    assert all(r["rate_hz"] >= 0.9 * r["expected_hz"] for r in rates.values()), rates
    assert steps["sign"]["numbers"]["f_h_x_N"] > 2.0 and steps["sign"]["numbers"]["v_m_x_m_s"] > 0.0
    cp = steps["command path"]["numbers"]
    assert 0.0 < cp["test_force_N"] <= 2.0 + 1e-9 and cp["dx_twist_m"] > 2e-4, cp
    for side in ("master", "slave"):  # both controllers, one after the other
        ew = steps["e-stop / watchdog"]["numbers"][side]
        assert ew["estop_ms"] <= ew["estop_bound_ms"] and ew["watchdog_ms"] <= ew["watchdog_bound_ms"], (side, ew)
    print("[drivers] check:", json.dumps({k: v["measured"] for k, v in steps.items()}, indent=1))


def test_check_refuses_without_consent_at_the_command_path(procs: Procs) -> None:
    procs.standin("robot", "--run-s", "120", rt_priority=STANDIN_RT_PRIORITY)
    procs.standin("device", "--run-s", "120", "--operator", "push", "--times-from", "start", "--push-at", "14",
                   rt_priority=STANDIN_RT_PRIORITY)
    rc, out, result = _check(procs, "--push-timeout", "30")
    assert rc == 3, out[-4000:]
    assert "FAILED at step 'command path'" in out and "--consent-test-force" in out, out[-3000:]
    steps = _steps(result)
    assert [k for k, s in steps.items() if s["passed"]] == ["inputs", "frames/stamps", "ft bias", "sign"]
    assert "e-stop / watchdog" not in steps  # nothing after the failed step ran


@pytest.mark.parametrize("failure", ["missing input", "silent driver", "wrong frame", "stale stamps", "inverted sign"])
def test_check_detects_each_failure_mode_by_name(procs: Procs, failure: str) -> None:
    robot = ["--run-s", "120"]
    device = ["--run-s", "120", "--operator", "push", "--times-from", "start", "--push-at", "12"]
    if failure == "silent driver":
        device += ["--silent-after", "0"]  # its publishers exist, it never publishes
    elif failure == "wrong frame":
        device += ["--ft-frame", "wrong_ft_frame"]
    elif failure == "stale stamps":
        device += ["--stamp-offset", "-0.2"]  # its clock 200 ms behind this machine's (max_age_s 50 ms)
    elif failure == "inverted sign":
        device += ["--ft-sign", "-1"]
    procs.standin("robot", *robot, rt_priority=STANDIN_RT_PRIORITY)
    if failure != "missing input":
        procs.standin("device", *device, rt_priority=STANDIN_RT_PRIORITY)
    # (a missing input is waited for --input-timeout: 3 s here, 10 s, for discovery on a loaded machine, else)
    extra = ["--input-timeout", "3"] if failure == "missing input" else []
    rc, out, result = _check(procs, "--consent-test-force", "--push-timeout", "30", *extra)
    assert rc == 3, out[-4000:]
    steps = _steps(result)
    failed = [k for k, s in steps.items() if not s["passed"]]
    assert len(failed) == 1, steps
    step = steps[failed[0]]
    expect = {
        "missing input": ("inputs", ["/lff/master/ft_wrench", "missing"]),
        "silent driver": ("inputs", ["handle F/T sensor wrench", "0 Hz", "silent"]),
        "wrong frame": ("frames/stamps", ["'wrong_ft_frame'", "expected 'lff_handle_ft'", "ft_frame_id"]),
        "stale stamps": ("frames/stamps", ["/lff/master/ft_wrench: stamp age p50 2", "safety.max_age_s = 50 ms"]),
        "inverted sign": ("sign", ["inverted sign"]),
    }[failure]
    assert step["step"] == expect[0], (failure, step)
    for text in expect[1]:
        assert text in step["why"] + step["measured"], (failure, text, step)
    assert f"FAILED at step '{expect[0]}'" in out and "refusing to go on" in out
    print(f"[drivers] check, {failure}: " + next(line for line in out.splitlines() if " FAIL " in line))
    assert "command path" not in steps or failure == "command path"  # no test force after a failed step


def test_check_passed_then_the_loop_closes(procs: Procs) -> None:
    """``--check`` (not ``--check-only``): once every step passed, bringup goes on and runs the graph."""
    procs.standin("robot", "--run-s", "120", rt_priority=STANDIN_RT_PRIORITY)
    procs.standin("device", "--run-s", "120", "--operator", "push", "--times-from", "start", "--push-at", "14",
                   rt_priority=STANDIN_RT_PRIORITY)
    procs.start("run", [sys.executable, "-m", "lff_bringup.bringup", "--mode", "hardware", "--check",
                        "--consent-test-force", "--push-timeout", "30", "--settle", "0.5", "--duration", "3",
                        "--summary", str(procs.tmp / "summary.json"), "--quiet"])
    rc = procs.wait("run", 150.0)
    out = procs.log("run")
    assert rc == 0, out[-4000:]
    assert "[check] all checks passed" in out and "bring-up check passed: closing the loop" in out
    assert out.index("closing the loop") < out.index("hardware inputs ok")
    s = procs.summary()
    assert s["status"] == "completed" and s["nodes"]["master_controller"]["ticks"] > 1000, s["status"]
