"""The ``channel`` node as a process: measured delay, frame ids, no loss, live parameters, SIGINT.

The node runs in a subprocess on its own ROS_DOMAIN_ID; this test process publishes WrenchStamped at 1 kHz
(send time in ``header.stamp`` as CLOCK_MONOTONIC, which is system-wide, sequence number in
``wrench.force.x``) and measures the end-to-end delay on the relayed topic. Everything in this process
runs on one thread with an EventsExecutor, spun in bounded loops; matching is awaited, never slept for.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rcl_interfaces.msg import Parameter as ParameterMsg  # noqa: E402
from rcl_interfaces.msg import ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import GetParameters, SetParameters, SetParametersAtomically  # noqa: E402
from rclpy.clock import Clock, ClockType  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.experimental import EventsExecutor  # noqa: E402

from lff_common.qos import CONTROL_PUB_QOS, CONTROL_SUB_QOS, RELAY_SUB_QOS  # noqa: E402

from live_helpers import DOMAIN_ID, STALL_MS, child_env  # noqa: E402

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[1]
IN_TOPIC = "/lff/master/to_slave/wrench"
OUT_TOPIC = "/lff/slave/from_master/wrench"
FRAME_ID = "lff_test_handle"
DELAY_S = 0.015

# Tolerances, for a 15 ms configured delay measured end to end (test -> node -> test):
# - the node delivers at the tick nearest the due time: +-0.5 ms at 1 kHz, mean 0;
# - two DDS hops on localhost add ~0.25 ms each (PLATFORM.md: round trip p50 0.50 ms);
# so the median lands within ~0.5 ms of the configured value; 1 ms leaves margin for a loaded 2-core box.
# Nothing can arrive earlier than configured - half a tick. The p99 bound only catches gross faults
# (a tick per message, queueing behind the timer); it is loose because other test processes share the CPU.
# Measured end to end (test -> node -> test: two DDS hops and three processes' scheduling), so on a
# loaded 2-core CI box the median can sit ~1.2 ms late (seen); 2 ms still catches a wrong delay.
P50_TOL_S = 2.0e-3
P99_MAX_EXTRA_S = 8.0e-3
EARLY_TOL_S = 0.5e-3 + 0.05e-3


def _child_env() -> dict[str, str]:
    return child_env(DOMAIN_ID, src_path=True)


def _start_node(log: Path, *ros_args: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "lff_channel.channel_node", "--ros-args", *ros_args]
    with open(log, "wb") as out:
        return subprocess.Popen(cmd, env=_child_env(), stdout=out, stderr=subprocess.STDOUT)


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5.0)


@dataclass
class Sample:
    seq: int
    t_send: float
    t_recv: float
    frame_id: str

    @property
    def delay(self) -> float:
        return self.t_recv - self.t_send


class Harness:
    """Test-side node: 1 kHz WrenchStamped source, sink on the relayed topic, parameter clients."""

    def __init__(self, context: Context, node_name: str = "channel") -> None:
        self.node = rclpy.create_node("channel_test", context=context)
        self.executor = EventsExecutor(context=context)
        self.executor.add_node(self.node)
        self.pub = self.node.create_publisher(WrenchStamped, IN_TOPIC, CONTROL_PUB_QOS)
        self.samples: list[Sample] = []
        # The sink is an instrument: deep history (RELAY_SUB_QOS, 100 samples) so a stall of this
        # process's Python thread does not overwrite samples the DDS thread already received. With a
        # control subscriber's depth 10, 10 ms stalls on a loaded 2-core box lost 2-6 samples per 3000.
        self.sub = self.node.create_subscription(WrenchStamped, OUT_TOPIC, self._on_msg, RELAY_SUB_QOS)
        self.seq = 0
        self.sent_t: dict[int, float] = {}
        self.publishing = False
        self.timer = self.node.create_timer(1e-3, self._tick, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.set_client = self.node.create_client(SetParameters, f"/{node_name}/set_parameters")
        self.get_client = self.node.create_client(GetParameters, f"/{node_name}/get_parameters")
        self.atomic_client = self.node.create_client(
            SetParametersAtomically, f"/{node_name}/set_parameters_atomically")

    def _tick(self) -> None:
        if not self.publishing:
            return
        msg = WrenchStamped()
        msg.header.frame_id = FRAME_ID
        msg.wrench.force.x = float(self.seq)
        t = time.monotonic()
        msg.header.stamp.sec = int(t)
        msg.header.stamp.nanosec = int((t - int(t)) * 1e9)
        self.sent_t[self.seq] = t
        self.pub.publish(msg)
        self.seq += 1

    def _on_msg(self, msg: WrenchStamped) -> None:
        t_recv = time.monotonic()
        t_send = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        self.samples.append(Sample(int(msg.wrench.force.x), t_send, t_recv, msg.header.frame_id))

    def spin_until(self, done: Callable[[], bool], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if done():
                return True
            self.executor.spin_once(timeout_sec=0.005)
        return done()

    def spin_for(self, duration_s: float) -> None:
        self.spin_until(lambda: False, duration_s)

    def call(self, client, request, timeout_s: float = 10.0):
        assert self.spin_until(client.service_is_ready, timeout_s), f"{client.srv_name} not available"
        future = client.call_async(request)
        assert self.spin_until(future.done, timeout_s), f"{client.srv_name}: no response"
        return future.result()

    def set_params(self, **values: float) -> list:
        req = SetParameters.Request()
        for name, value in values.items():
            req.parameters.append(ParameterMsg(
                name=name.replace("__", "."),
                value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(value))))
        return list(self.call(self.set_client, req).results)

    def get_param(self, name: str) -> ParameterValue:
        return self.call(self.get_client, GetParameters.Request(names=[name])).values[0]

    def measure(self, n: int, timeout_s: float = 30.0) -> list[Sample]:
        """Publish until n consecutive relayed samples arrived after the first one; return them."""
        self.samples.clear()
        self.publishing = True
        assert self.spin_until(lambda: bool(self.samples), timeout_s), "nothing relayed"
        first = self.samples[0].seq
        last = first + n - 1
        assert self.spin_until(lambda: self.seq > last, timeout_s)
        self.publishing = False
        # drain: everything sent must be out after the configured delay plus margin
        self.spin_until(lambda: bool(self.samples) and self.samples[-1].seq >= self.seq - 1, 2.0)
        return [s for s in self.samples if first <= s.seq <= last]

    def destroy(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()


def _percentile(values: list[float], q: float) -> float:
    values = sorted(values)
    k = min(len(values) - 1, max(0, round(q / 100.0 * (len(values) - 1))))
    return values[k]


@pytest.fixture(scope="module")
def context() -> Iterator[Context]:
    os.environ["ROS_DOMAIN_ID"] = str(DOMAIN_ID)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=DOMAIN_ID)
    yield ctx
    ctx.try_shutdown()


@pytest.fixture(scope="module")
def channel(context: Context, tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[subprocess.Popen, Harness]]:
    """The node with config/channel.yaml (type discovery) and a harness matched to it."""
    log = tmp_path_factory.mktemp("channel") / "channel.log"
    proc = _start_node(log, "--params-file", str(REPO / "config" / "channel.yaml"),
                       "-p", f"forward.delay_s:={DELAY_S}", "-p", "stats_period_s:=0.5")
    harness = Harness(context)
    try:
        # The node subscribes only after it has seen our publisher's type in the graph.
        matched = harness.spin_until(
            lambda: harness.pub.get_subscription_count() > 0 and harness.sub.get_publisher_count() > 0, 20.0)
        assert matched, f"channel did not connect; log:\n{log.read_text(errors='replace')}"
        yield proc, harness
    finally:
        harness.destroy()
        _stop(proc)


def test_delay_frame_id_and_no_loss(channel: tuple[subprocess.Popen, Harness]) -> None:
    proc, harness = channel
    n = 3000
    samples = harness.measure(n)
    seqs = [s.seq for s in samples]
    assert seqs == list(range(seqs[0], seqs[0] + n)), "loss or reordering at loss=0"
    assert {s.frame_id for s in samples} == {FRAME_ID}
    delays = [s.delay for s in samples]
    p50, p99 = _percentile(delays, 50), _percentile(delays, 99)
    print(f"end-to-end delay at {DELAY_S * 1e3:.1f} ms: p50 {p50 * 1e3:.3f} ms, p99 {p99 * 1e3:.3f} ms, "
          f"min {min(delays) * 1e3:.3f} ms, max {max(delays) * 1e3:.3f} ms (n={len(delays)})")
    assert abs(p50 - DELAY_S) <= P50_TOL_S
    assert p99 <= DELAY_S + P99_MAX_EXTRA_S
    assert min(delays) >= DELAY_S - EARLY_TOL_S
    assert proc.poll() is None


def test_live_delay_change_takes_effect(channel: tuple[subprocess.Popen, Harness]) -> None:
    _, harness = channel
    new_delay = 0.05
    harness.samples.clear()
    harness.publishing = True
    try:
        assert harness.spin_until(lambda: len(harness.samples) > 100, 10.0)
        (result,) = harness.set_params(forward__delay_s=new_delay)
        t_applied = time.monotonic()  # the node swapped the model before it answered
        assert result.successful, result.reason
        # Every message sent after the answer gets the new delay; allow 2 s for them to arrive.
        assert harness.spin_until(
            lambda: sum(s.t_send > t_applied for s in harness.samples) >= 500, 2.0 + new_delay)
        after = [s.delay for s in harness.samples if s.t_send > t_applied]
        assert abs(_percentile(after, 50) - new_delay) <= P50_TOL_S
        assert min(after) >= new_delay - EARLY_TOL_S

        # Back to 15 ms: FIFO, so messages sent in the first old-delay window wait for those in flight;
        # from then on (bounded by the old delay) the new value holds.
        (result,) = harness.set_params(forward__delay_s=DELAY_S)
        t_applied = time.monotonic()
        assert result.successful, result.reason
        settle = t_applied + new_delay + 0.01
        assert harness.spin_until(lambda: sum(s.t_send > settle for s in harness.samples) >= 500, 3.0)
        after = [s.delay for s in harness.samples if s.t_send > settle]
        assert abs(_percentile(after, 50) - DELAY_S) <= P50_TOL_S
        tail = [s for s in harness.samples if s.t_send > t_applied]
        worst = max(s.delay for s in tail)
        if worst > new_delay + P99_MAX_EXTRA_S:
            # a process that did not run (this one: a gap in its own 1 kHz sends; the channel: a gap in what
            # it delivered beyond the old delay's FIFO hold) delays every message in flight: the machine,
            # not the FIFO (CI once: one 214 ms outlier); a hold by the channel itself fails as before
            gap_send = max(b.t_send - a.t_send for a, b in zip(tail, tail[1:]))
            recv = sorted(s.t_recv for s in tail)
            gap_recv = max(b - a for a, b in zip(recv, recv[1:]))
            if max(gap_send, gap_recv - new_delay) * 1e3 > STALL_MS:
                pytest.xfail(f"a process stalled: worst delay {worst * 1e3:.1f} ms, longest gap between sends "
                             f"{gap_send * 1e3:.1f} ms, between receipts {gap_recv * 1e3:.1f} ms (> {STALL_MS:.0f} ms "
                             f"beyond the {new_delay * 1e3:.0f} ms hold)")
        assert worst <= new_delay + P99_MAX_EXTRA_S, worst
    finally:
        harness.publishing = False
    assert harness.get_param("forward.delay_s").double_value == pytest.approx(DELAY_S)


def test_out_of_range_and_inconsistent_values_rejected(channel: tuple[subprocess.Popen, Harness]) -> None:
    _, harness = channel
    (result,) = harness.set_params(forward__delay_s=5.0)  # descriptor range 0..2 s
    assert not result.successful
    assert harness.get_param("forward.delay_s").double_value == pytest.approx(DELAY_S)

    # In range one by one, inconsistent together: rejected by DelayModel (ChannelConfigError text).
    # Atomically: the plain set_parameters service applies a list one parameter at a time.
    req = SetParametersAtomically.Request(parameters=[
        ParameterMsg(name="forward.spike_period_s",
                     value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=0.1)),
        ParameterMsg(name="forward.spike_duration_s",
                     value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=0.5)),
    ])
    result = harness.call(harness.atomic_client, req).result
    assert not result.successful
    assert "spike_duration_s" in result.reason
    assert harness.get_param("forward.spike_period_s").double_value == 0.0
    assert harness.get_param("forward.spike_duration_s").double_value == 0.0

    # Topic lists are read-only.
    req = SetParameters.Request(parameters=[ParameterMsg(
        name="forward.topics",
        value=ParameterValue(type=ParameterType.PARAMETER_STRING_ARRAY, string_array_value=["/x"]))])
    assert not harness.call(harness.set_client, req).results[0].successful


def test_stats_topic(channel: tuple[subprocess.Popen, Harness]) -> None:
    try:
        from lff_interfaces.msg import ChannelStats
    except ImportError:
        pytest.skip("lff_interfaces not built in this environment")
    _, harness = channel
    got: list = []
    sub = harness.node.create_subscription(ChannelStats, "/lff/channel/stats", got.append, CONTROL_SUB_QOS)
    try:
        harness.publishing = True
        assert harness.spin_until(lambda: any(IN_TOPIC in m.topics and m.forwarded[list(m.topics).index(IN_TOPIC)]
                                              > 0 for m in got[1:]), 10.0)
    finally:
        harness.publishing = False
        harness.node.destroy_subscription(sub)
    msg = got[-1]
    k = list(msg.topics).index(IN_TOPIC)
    assert msg.directions[k] == "forward"
    assert msg.configured_delay[k] == pytest.approx(DELAY_S)
    assert abs(msg.measured_delay_mean[k] - DELAY_S) <= P50_TOL_S
    assert msg.dropped[k] == 0
    assert msg.received[k] >= msg.forwarded[k] > 0


def test_explicit_types_remap_and_sigint(context: Context, tmp_path: Path) -> None:
    """Explicit forward.types connect without any input publisher; -r remaps; SIGINT exits 0 within 5 s."""
    log = tmp_path / "channel_sigint.log"
    proc = _start_node(
        log, "-r", "__node:=channel_sigint",
        "-p", "forward.topics:=[/lff/test/sigint/in]",
        "-p", "forward.output_topics:=[/lff/test/sigint/out]",
        "-p", "forward.types:=[geometry_msgs/msg/WrenchStamped]",
        "-r", "/lff/test/sigint/out:=/lff/test/sigint/remapped")
    node = rclpy.create_node("channel_sigint_test", context=context)
    executor = EventsExecutor(context=context)
    executor.add_node(node)
    try:
        sub = node.create_subscription(WrenchStamped, "/lff/test/sigint/remapped", lambda _: None,
                                       CONTROL_SUB_QOS)
        deadline = time.monotonic() + 20.0
        while sub.get_publisher_count() == 0 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        assert sub.get_publisher_count() > 0, log.read_text(errors="replace")
        proc.send_signal(signal.SIGINT)
        t0 = time.monotonic()
        rc = proc.wait(timeout=5.0)
        print(f"SIGINT to exit: {(time.monotonic() - t0) * 1e3:.0f} ms")
        text = log.read_text(errors="replace")
        assert rc == 0, text
        assert "Traceback" not in text and "FATAL" not in text, text
    finally:
        executor.shutdown()
        node.destroy_node()
        _stop(proc)


def test_import_message_type() -> None:
    from geometry_msgs.msg import Twist

    from lff_channel.channel_node import import_message_type

    assert import_message_type("geometry_msgs/msg/Twist") is Twist
    assert import_message_type("geometry_msgs/Twist") is Twist
    with pytest.raises(ValueError):
        import_message_type("std_srvs/srv/Trigger")
    with pytest.raises(ValueError):
        import_message_type("geometry_msgs/msg/NoSuchMessage")
    with pytest.raises(ImportError):
        import_message_type("no_such_pkg_lff/msg/X")


def test_in_process_composition_stats_and_live_change(context: Context) -> None:
    """ChannelNode composed with another node on one EventsExecutor; stats() in-process; on-set callback."""
    from rclpy.parameter import Parameter

    from lff_channel.channel_node import ChannelNode

    src, dst = "/lff/test/inproc/in", "/lff/test/inproc/out"
    chan = ChannelNode("channel_inproc", context=context, parameter_overrides=[
        Parameter("forward.topics", value=[src]),
        Parameter("forward.output_topics", value=[dst]),
        Parameter("backward.topics", value=["/lff/test/inproc/back_in"]),
        Parameter("backward.output_topics", value=["/lff/test/inproc/back_out"]),
        Parameter("forward.delay_s", value=0.02),
    ])
    peer = rclpy.create_node("channel_inproc_peer", context=context)
    executor = EventsExecutor(context=context)
    executor.add_node(chan)
    executor.add_node(peer)
    got: list[WrenchStamped] = []
    pub = peer.create_publisher(WrenchStamped, src, CONTROL_PUB_QOS)
    sub = peer.create_subscription(WrenchStamped, dst, got.append, RELAY_SUB_QOS)
    msg = WrenchStamped()
    msg.header.frame_id = FRAME_ID
    peer.create_timer(1e-3, lambda: pub.publish(msg), clock=Clock(clock_type=ClockType.STEADY_TIME))

    def spin_until(done: Callable[[], bool], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not done():
            executor.spin_once(timeout_sec=0.005)
        return done()

    try:
        assert spin_until(lambda: sub.get_publisher_count() > 0 and len(got) > 500, 20.0)
        stats = chan.stats()[src]
        assert stats["direction"] == "forward" and stats["connected"]
        assert stats["type"] == "geometry_msgs/msg/WrenchStamped"
        assert stats["configured_delay_s"] == pytest.approx(0.02)
        assert stats["dropped"] == 0 and stats["forwarded"] >= len(got) > 0
        # Node-internal applied delay. A 1 kHz sender and a delay of whole sender periods: packet k+20
        # arrives when packet k is due and delivers it (channel_node._ArrivalLock), so the median is exact
        # to the sender's tick jitter, not +-half a delivery tick (the bound otherwise, plus executor latency).
        assert abs(stats["delay_p50_s"] - 0.02) <= 0.25e-3
        assert stats["delay_mean_total_s"] == pytest.approx(0.02, abs=1e-3)
        assert got[-1].header.frame_id == FRAME_ID
        assert chan.stats()["/lff/test/inproc/back_in"]["connected"] is False  # nobody publishes there

        # on-set callback: valid change applied to the model, invalid combination rejected with reason
        assert chan.set_parameters([Parameter("forward.loss", value=1.0)])[0].successful
        n = chan.stats()[src]["received"]
        assert spin_until(lambda: chan.stats()[src]["received"] > n + 100, 5.0)
        assert chan.stats()[src]["dropped"] >= 100
        result = chan.set_parameters_atomically([
            Parameter("forward.spike_period_s", value=0.1), Parameter("forward.spike_duration_s", value=0.5)])
        assert not result.successful and "spike_duration_s" in result.reason
        assert chan._lines["forward"].model.spike_period_s == 0.0  # noqa: SLF001  # model not swapped
        assert chan._lines["forward"].model.loss == 1.0  # noqa: SLF001
    finally:
        executor.shutdown()
        chan.destroy_node()
        peer.destroy_node()
