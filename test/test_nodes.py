"""The three control nodes on ROS: composed in one process (private Context, one EventsExecutor, the
channel replaced by a zero-delay remap), live parameters, e-stop, input rejection, and one node alone in
its own process (starts, honours --ros-args, exits 0 on SIGINT).

Every wait is bounded and waits on a condition (matching, a state), never on a fixed sleep.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.experimental import EventsExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from std_msgs.msg import Bool  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from lff_channel.params import DEFAULT_TOPICS  # noqa: E402
from lff_common.qos import CONTROL_PUB_QOS, CONTROL_SUB_QOS, LATCHED_QOS  # noqa: E402
from lff_interfaces.msg import MasterState  # noqa: E402

from live_helpers import DOMAIN_ID  # noqa: E402

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[1]


def _remaps(direction: str) -> list[str]:
    """--ros-args remapping the receiver's inputs of ``direction`` onto the sender's outputs."""
    inputs, outputs = DEFAULT_TOPICS[direction]
    args = ["--ros-args"]
    for src, dst in zip(inputs, outputs):
        args += ["-r", f"{dst}:={src}"]
    return args


def _spin_until(executor: EventsExecutor, cond: Callable[[], bool], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        executor.spin_once(timeout_sec=0.01)
    return cond()


def _call(executor: EventsExecutor, client, request, timeout_s: float = 5.0):
    assert _spin_until(executor, lambda: client.service_is_ready(), timeout_s), f"{client.srv_name} not ready"
    future = client.call_async(request)
    assert _spin_until(executor, future.done, timeout_s), f"{client.srv_name} did not answer"
    return future.result()


@pytest.fixture
def graph():
    from lff_master.master_controller_node import MasterControllerNode
    from lff_master.master_device_sim_node import MasterDeviceSimNode
    from lff_slave.slave_node import SlaveNode

    ctx = Context()
    rclpy.init(context=ctx, domain_id=DOMAIN_ID)
    nodes = []
    executor = EventsExecutor(context=ctx)
    try:
        dev = MasterDeviceSimNode(context=ctx, parameter_overrides=[Parameter("trajectory.start_delay", value=0.0)])
        mc = MasterControllerNode(context=ctx, cli_args=_remaps("backward"))
        sl = SlaveNode(context=ctx, cli_args=_remaps("forward"))
        probe = rclpy.create_node("lff_test_probe", context=ctx)
        nodes = [dev, mc, sl, probe]
        for n in (dev, mc, sl):
            n.enable_trace(20000)
        for n in nodes:
            executor.add_node(n)
        yield ctx, executor, dev, mc, sl, probe
    finally:
        executor.shutdown()
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_composed_graph_runs_the_loop(graph):
    ctx, ex, dev, mc, sl, probe = graph
    states: list[MasterState] = []
    probe.create_subscription(MasterState, "/lff/master/state", states.append, CONTROL_SUB_QOS)
    assert _spin_until(ex, lambda: mc.state == "active", 15.0), f"master never active: {mc.stats()}"
    assert _spin_until(ex, lambda: sl.state == "active", 5.0), sl.stats()
    assert _spin_until(ex, lambda: len(states) > 50, 10.0), "no MasterState received"

    # ~2.5 s of the trajectory: the first free-motion stroke (x_d up to 0.12 m after the 0.5 s rest)
    # (trajectory time runs in device ticks: a starved process needs longer than 2.5 s of wall time)
    assert _spin_until(ex, lambda: dev.trajectory_time_s > 2.5, 30.0), dev.stats()

    # (on a loaded machine a stall of the whole process can trip a watchdog for a moment: the states
    # seen must then be the fault/recovery ones, with a reason, and mostly active)
    active = [m for m in states if m.state == "active"]
    assert len(active) > 0.8 * len(states), {m.fault_reason for m in states}
    assert all(m.fault_reason == "" for m in active)
    assert all(m.fault_reason for m in states if m.state != "active")
    s = active[-1]
    assert s.gain_schedule == "logistic" and s.passivity_method == "tdpa"
    for name in ("alpha", "alpha_dot", "gamma", "p_obs", "e_obs_gain", "e_obs_channel", "beta", "f_h", "f_e",
                 "f_m", "force_command", "position", "velocity", "pc_active"):
        assert len(getattr(s, name)) == 1, name  # per-DoF arrays, n_dof 1
    assert s.seq > 0 and s.header.frame_id == "lff_master"
    # rejections only for samples a stall made stale
    assert set(mc.stats()["rejected_by_input"].get("ft", {})) <= {"old"}, mc.stats()
    assert max(m.alpha[0] for m in active) == pytest.approx(1.4, abs=0.01)  # free motion: alpha ~ alpha_max

    mt, st, dt_ = mc.trace(), sl.trace(), dev.trace()
    u = mt["force_command"]
    assert np.all(np.isfinite(u)) and np.max(np.abs(u)) <= mc.params.master.force_limit_N
    # the slave follows the master
    assert np.max(mt["x_m"]) > 0.08 and np.max(st["x_s"]) > 0.08
    t_common = st["t"][(st["t"] > mt["t"][0]) & (st["t"] < mt["t"][-1])]
    err = np.interp(t_common, st["t"], st["x_s"]) - np.interp(t_common, mt["t"], mt["x_m"])
    assert np.sqrt(np.mean(err**2)) < 0.01, f"x_s does not follow x_m: rms {np.sqrt(np.mean(err ** 2))}"
    # the controller's x_m (integrated from V_m per controller tick) tracks the simulated device; ticks
    # the two timers lose differently under load make it drift a little (docs/nodes.md, open problems)
    dev_err = np.interp(t_common, dt_["t"], dt_["x_m"]) - np.interp(t_common, mt["t"], mt["x_m"])
    assert np.max(np.abs(dev_err)) < 0.05, f"x_m drifted {np.max(np.abs(dev_err))} m from the device"
    # timing: the nodes tick at ~1 kHz. Loose bounds: this is a functional test, and other test runs
    # sharing a 2-core box starve it (p50 1.8 ms was seen); it catches a wrong period, not jitter
    # (the benchmark measures that)
    for node in (dev, mc, sl):
        stats = node.stats()
        for key in ("ticks", "period_ms_p50", "period_ms_p99", "period_ms_max", "late_fraction", "rejected_samples"):
            assert key in stats
        assert 0.8 < stats["period_ms_p50"] < 3.0, stats
    assert dev.trajectory_duration_s == pytest.approx(dev.trajectory.duration_s) and not dev.finished


def test_rejects_bad_input_and_estop(graph):
    ctx, ex, dev, mc, sl, probe = graph
    assert _spin_until(ex, lambda: mc.state == "active", 15.0), mc.stats()

    # malformed F/T samples: NaN, huge, wrong frame -> rejected, counted, never reach the command
    pub = probe.create_publisher(WrenchStamped, "/lff/master/ft_wrench", CONTROL_PUB_QOS)
    assert _spin_until(ex, lambda: pub.get_subscription_count() > 0, 10.0)
    bad = [(math.nan, "lff_handle_ft"), (math.inf, "lff_handle_ft"), (1e7, "lff_handle_ft"), (1.0, "world")]
    for value, frame in bad:
        m = WrenchStamped()
        m.header.stamp = probe.get_clock().now().to_msg()
        m.header.frame_id = frame
        m.wrench.force.x = value
        pub.publish(m)
    assert _spin_until(ex, lambda: mc.rejected_samples >= len(bad), 5.0), mc.stats()
    reasons = mc.stats()["rejected_by_input"]["ft"]
    assert reasons.get("non_finite") == 2 and reasons.get("limit") == 1 and reasons.get("frame") == 1
    assert np.all(np.isfinite(mc.trace()["force_command"]))

    # e-stop service: the command reaches zero within the 10 ms e-stop fade (+ rate limit), latched
    client = probe.create_client(Trigger, "/master_controller/estop")
    assert _call(ex, client, Trigger.Request()).success
    t_stop = time.monotonic()
    assert _spin_until(ex, lambda: mc.state == "estop", 2.0)
    assert _spin_until(ex, lambda: mc.stats()["force_command"] == 0.0, 2.0)
    assert time.monotonic() - t_stop < 1.0
    tr = mc.trace()
    k_stop = int(np.argmax(tr["fade"] < 1.0 - 1e-12))  # first tick of the e-stop fade
    zero_after = np.flatnonzero((np.arange(tr["t"].size) >= k_stop) & (tr["force_command"] == 0.0))
    # 10 ms fade on the steady clock = at most ~10 ticks, + the force-rate limit's last steps
    assert zero_after.size and zero_after[0] - k_stop <= 14, (k_stop, zero_after[:3])
    assert "estop" in mc.stats()["fault_reason"]

    # the latched topic: true keeps it stopped and refuses a reset; false + reset re-engages
    estop_pub = probe.create_publisher(Bool, "/lff/estop", LATCHED_QOS)
    estop_pub.publish(Bool(data=True))
    assert _spin_until(ex, lambda: mc.estop.topic_value, 10.0)
    reset = probe.create_client(Trigger, "/master_controller/reset")
    answer = _call(ex, reset, Trigger.Request())
    assert not answer.success and "still true" in answer.message
    estop_pub.publish(Bool(data=False))
    assert _spin_until(ex, lambda: not mc.estop.topic_value, 5.0)
    assert _call(ex, reset, Trigger.Request()).success
    assert _spin_until(ex, lambda: mc.state == "active", 2.0), mc.stats()
    assert _spin_until(ex, lambda: mc.stats()["fade"] == 1.0, 3.0)


def test_live_parameters_validated_and_applied_at_a_tick(graph):
    ctx, ex, dev, mc, sl, probe = graph
    assert _spin_until(ex, lambda: mc.state == "active", 15.0), mc.stats()

    # cross-parameter check (ft.saturation > ft.max_abs): rejected with the reason, value unchanged
    res = mc.set_parameters([Parameter("ft.max_abs", value=50.0)])[0]
    assert not res.successful and "ft.saturation" in res.reason and "ft.max_abs" in res.reason, res.reason
    assert mc.get_parameter("ft.max_abs").value == 1000.0
    assert mc.params.master.ft.max_abs_N == 1000.0
    assert mc.stats()["param_rejections"] == 1
    # an atomic batch that is inconsistent as a whole (estop fade slower than the watchdog fade)
    res = mc.set_parameters_atomically([
        Parameter("safety.fade_time_s", value=0.02), Parameter("safety.estop_fade_time_s", value=0.03)])
    assert not res.successful and "estop_fade_time_s" in res.reason
    assert mc.get_parameter("safety.fade_time_s").value == 0.05
    # rclpy's own descriptor checks (range, type, read-only)
    assert not mc.set_parameters([Parameter("gain.alpha_max", value=-1.0)])[0].successful
    assert not mc.set_parameters([Parameter("rate_hz", value=500.0)])[0].successful
    assert not mc.set_parameters([Parameter("gain.schedule", value="quadratic")])[0].successful
    assert mc.get_parameter("gain.schedule").value == "logistic"
    # slave: its own cross check
    res = sl.set_parameters([Parameter("controller.force_limit", value=5000.0)])[0]
    assert not res.successful and "safety.max_force" in res.reason

    # a valid change (an integer for a double parameter is accepted) lands at the next tick
    version = mc.stats()["param_version"]
    assert mc.set_parameters([Parameter("gain.alpha_max", value=1)])[0].successful
    assert mc.get_parameter("gain.alpha_max").value == 1.0
    assert mc.stats()["param_version"] == version + 1
    # alpha follows through the rate limit (a ramp the passivity controller sees as alpha_dot); on a
    # stalled machine the slave-data fallback may hold it lower still, never above the new alpha_max
    assert mc.params.master.schedule.alpha_max == 1.0
    assert _spin_until(ex, lambda: mc.stats()["alpha"] < 1.0 + 0.02, 5.0), mc.stats()
    # a method switch live
    assert mc.set_parameters([Parameter("passivity.method", value="model_based")])[0].successful
    assert _spin_until(ex, lambda: mc.stats()["passivity_method"] == "model_based", 1.0)
    assert np.all(np.isfinite(mc.trace()["force_command"]))


def test_node_alone_in_its_process_exits_cleanly_on_sigint(tmp_path):
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(DOMAIN_ID)
    env["PYTHONUNBUFFERED"] = "1"
    env["PYTHONPATH"] = os.pathsep.join([str(REPO / "src"), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    log = tmp_path / "node.log"
    cmd = [sys.executable, "-m", "lff_master.master_controller_node", "--ros-args",
           "-r", "__node:=mc_smoke", "-p", "gain.alpha_max:=1.2", "-p", "rate_hz:=1000", "--log-level", "info"]
    with open(log, "wb") as out:
        proc = subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and b"master controller:" not in log.read_bytes():
            assert proc.poll() is None, log.read_text()
            time.sleep(0.05)
        text = log.read_text()
        assert "[mc_smoke]" in text and "waiting for ft and twist" in text, text
        time.sleep(0.3)  # a few hundred ticks
        proc.send_signal(signal.SIGINT)
        t0 = time.monotonic()
        rc = proc.wait(timeout=5.0)
        assert rc == 0, log.read_text()
        assert time.monotonic() - t0 < 5.0
        assert "Traceback" not in log.read_text(), log.read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5.0)

    # an out-of-range parameter refuses to start, with the reason
    bad = subprocess.run(
        [sys.executable, "-m", "lff_slave.slave_node", "--ros-args", "-p", "wall.stiffness:=-5.0"],
        env=env, capture_output=True, timeout=30.0,
    )
    assert bad.returncode != 0 and b"wall.stiffness" in bad.stderr + bad.stdout


def test_silent_ft_fades_the_command_within_50ms(graph):
    ctx, ex, dev, mc, sl, probe = graph
    assert _spin_until(ex, lambda: mc.state == "active" and mc.stats()["fade"] == 1.0, 15.0), mc.stats()
    assert _spin_until(ex, lambda: dev.trajectory_time_s > 1.0, 10.0)  # moving: a non-zero command
    dev._timer.cancel()  # the device stops: no F/T, no twist
    assert _spin_until(ex, lambda: mc.state == "fault", 2.0), mc.stats()
    assert "silent" in mc.stats()["fault_reason"]
    assert _spin_until(ex, lambda: mc.stats()["force_command"] == 0.0, 2.0), mc.stats()
    tr, dtr = mc.trace(), dev.trace()
    t_last_sample = dtr["t"][-1]
    # first tick after the last sample whose fade went down (a stall before may have left a re-engagement
    # ramp going up)
    falling = np.r_[False, np.diff(tr["fade"]) < 0.0]
    k_fade = int(np.argmax((tr["t"] > t_last_sample) & falling))
    k_zero = int(np.argmax((tr["t"] > t_last_sample) & (tr["force_command"] == 0.0)))
    detect_s = tr["t"][k_fade] - t_last_sample
    fade_s = tr["t"][k_zero] - tr["t"][k_fade]
    assert 0.015 < detect_s < 0.2, detect_s  # 20 ms timeout (+ scheduling)
    # fade_time_s 50 ms on the steady clock: zero at the first tick after 50 ms (a late tick on a loaded
    # machine may come a few ms after that, but the tick before it must still be inside the 50 ms)
    assert tr["t"][k_zero - 1] - tr["t"][k_fade] < 0.05 + 1e-3, (fade_s, tr["t"][k_zero - 1] - tr["t"][k_fade])
    assert fade_s < 0.1, fade_s
    assert np.all(np.isfinite(tr["force_command"]))


def test_master_waits_for_ft_in_the_expected_frame():
    from geometry_msgs.msg import Twist

    from lff_master.master_controller_node import MasterControllerNode

    ctx = Context()
    rclpy.init(context=ctx, domain_id=DOMAIN_ID)
    ex = EventsExecutor(context=ctx)
    mc = probe = None
    try:
        mc = MasterControllerNode(context=ctx, node_name="mc_frames")
        probe = rclpy.create_node("lff_test_frames", context=ctx)
        ex.add_node(mc)
        ex.add_node(probe)
        ft = probe.create_publisher(WrenchStamped, "/lff/master/ft_wrench", CONTROL_PUB_QOS)
        tw = probe.create_publisher(Twist, "/lff/master/device_twist", CONTROL_PUB_QOS)
        frame = ["sensor_somewhere"]

        def publish():
            m = WrenchStamped()
            m.header.stamp = probe.get_clock().now().to_msg()
            m.header.frame_id = frame[0]
            m.wrench.force.x = 1.0
            ft.publish(m)
            tw.publish(Twist())

        probe.create_timer(0.002, publish)
        assert _spin_until(ex, lambda: ft.get_subscription_count() > 0 and tw.get_subscription_count() > 0, 10.0)
        assert _spin_until(ex, lambda: mc.stats()["rejected_by_input"].get("ft", {}).get("frame", 0) > 20, 5.0)
        s = mc.stats()
        assert s["state"] == "waiting" and "ft" in s["fault_reason"], s
        assert "lff_handle_ft" in s["last_rejection"]["ft"]
        frame[0] = "lff_handle_ft"
        assert _spin_until(ex, lambda: mc.state == "ready", 5.0), mc.stats()  # no slave yet: safe fallback
        assert "slave" in mc.stats()["fault_reason"]
    finally:
        ex.shutdown()
        for n in (mc, probe):
            if n is not None:
                n.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_slave_hardware_mode_needs_robot_inputs_in_frame():
    from geometry_msgs.msg import Twist

    from lff_interfaces.msg import PortEnergy
    from lff_slave.slave_node import SlaveNode

    ctx = Context()
    rclpy.init(context=ctx, domain_id=DOMAIN_ID)
    ex = EventsExecutor(context=ctx)
    sl = probe = None
    try:
        sl = SlaveNode(context=ctx, node_name="slave_hw", parameter_overrides=[Parameter("mode", value="hardware")])
        probe = rclpy.create_node("lff_test_hw", context=ctx)
        for n in (sl, probe):
            ex.add_node(n)
        commands: list[WrenchStamped] = []
        probe.create_subscription(WrenchStamped, "/lff/slave/command_wrench", commands.append, CONTROL_SUB_QOS)
        rw = probe.create_publisher(WrenchStamped, "/lff/slave/robot_wrench", CONTROL_PUB_QOS)
        rt = probe.create_publisher(Twist, "/lff/slave/robot_twist", CONTROL_PUB_QOS)
        me = probe.create_publisher(PortEnergy, "/lff/slave/from_master/energy", CONTROL_PUB_QOS)
        mt = probe.create_publisher(Twist, "/lff/slave/from_master/twist", CONTROL_PUB_QOS)
        frame = ["wrong_frame"]
        seq = [0]
        master_on = [False]

        def publish():
            now = probe.get_clock().now().to_msg()
            w = WrenchStamped()
            w.header.stamp = now
            w.header.frame_id = frame[0]
            rw.publish(w)
            rt.publish(Twist())
            if master_on[0]:
                seq[0] += 1
                e = PortEnergy()
                e.header.stamp = now
                e.header.frame_id = "lff_master"
                e.seq = seq[0]
                e.energy_in = [1.0]
                e.energy_out = [0.0]
                e.position = [0.01]  # x_cmd 1 cm ahead of the robot
                me.publish(e)
                mt.publish(Twist())

        probe.create_timer(0.002, publish)
        assert _spin_until(ex, lambda: rw.get_subscription_count() > 0 and me.get_subscription_count() > 0, 10.0)
        assert _spin_until(ex, lambda: len(commands) > 50, 10.0), "no command on /lff/slave/command_wrench"
        assert sl.state == "waiting" and "robot_wrench" in sl.stats()["fault_reason"], sl.stats()
        assert all(c.wrench.force.x == 0.0 for c in commands)
        assert commands[-1].header.frame_id == "lff_slave_tool"
        frame[0] = "lff_slave_ft"
        assert _spin_until(ex, lambda: sl.state == "ready", 5.0), sl.stats()
        master_on[0] = True
        assert _spin_until(ex, lambda: sl.state == "active", 5.0), sl.stats()
        # K_p 2500 N/m x 1 cm = 25 N toward x_cmd once the start-up ramp is through
        assert _spin_until(ex, lambda: commands[-1].wrench.force.x > 20.0, 5.0), commands[-1].wrench.force.x
        assert all(math.isfinite(c.wrench.force.x) and abs(c.wrench.force.x) <= 200.0 for c in commands)
    finally:
        ex.shutdown()
        for n in (sl, probe):
            if n is not None:
                n.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_config_yaml_lists_every_parameter_with_its_default():
    from lff_bringup.config import NODE_SPECS, load_config_file

    cfg = load_config_file(REPO / "config" / "lff.yaml")
    for node in ("master_controller", "master_device_sim", "slave"):
        specs = {s.name: s for s in NODE_SPECS[node]}
        assert set(cfg[node]) == set(specs), (node, set(cfg[node]) ^ set(specs))
        for name, value in cfg[node].items():
            assert value == specs[name].default and type(value) is type(specs[name].default), (node, name, value)


def test_four_channel_inputs_are_subscribed_only_when_used(graph):
    """P-Fc (the default) does not subscribe the four-channel streams (each would cost a 1 kHz callback);
    the architecture is read-only, and setting the slave's C3 live subscribes F_h, which then arrives."""
    ctx, ex, dev, mc, sl, probe = graph
    assert _spin_until(ex, lambda: sl.state == "active", 15.0), sl.stats()
    assert sl._master_wrench_sub is None
    twist_s = mc.resolve_topic_name("/lff/master/from_slave/twist")  # (this graph remaps, no channel)
    wrench_m = sl.resolve_topic_name("/lff/slave/from_master/wrench")
    assert mc.count_subscribers(twist_s) == 0 and mc.count_publishers(twist_s) >= 1  # published, not taken
    assert sl.count_subscribers(wrench_m) == 0 and sl.count_publishers(wrench_m) >= 1
    assert not mc.set_parameters([Parameter("bilateral.architecture", value="four_channel")])[0].successful
    assert sl.set_parameters([Parameter("controller.c3", value=0.5)])[0].successful
    assert sl._master_wrench_sub is not None
    # the master sends its conditioned F_h; the trajectory's operator pushes, so it is non-zero soon
    assert _spin_until(ex, lambda: abs(float(sl._f_h_cmd[0])) > 0.0, 10.0), sl.stats()
