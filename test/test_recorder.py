"""The recorder as a process: every message at 1 kHz, SIGINT/SIGTERM finalise, kill -9 + recover, parameters.

The recorder (``python -m lff_bringup.bag.recorder_node`` / ``lff_bringup.bag.cli record``) runs in a subprocess
on this run's ROS_DOMAIN_ID; this process publishes with the graph's publisher QoS (CONTROL_PUB_QOS:
RELIABLE, KEEP_LAST 10) and sequence numbers in the payload. Waits are bounded and event based: matching
(``get_subscription_count``), ``wait_for_all_acked`` before stopping the recorder, the recorder's exit.
Every process started here is stopped here.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
import yaml

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("mcap")
pytest.importorskip("rosbags")

from geometry_msgs.msg import Twist, WrenchStamped  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.duration import Duration  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from lff_bringup.bag import BagReader, bag_info, check_bag, read_metadata_yaml, recover  # noqa: E402
from lff_common.qos import CONTROL_PUB_QOS  # noqa: E402

from live_helpers import DOMAIN_ID, child_env  # noqa: E402

lff_msgs = pytest.importorskip("lff_interfaces.msg")
PortEnergy, MasterState = lff_msgs.PortEnergy, lff_msgs.MasterState

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[1]
TARGET_SCRIPT = REPO / "test" / "param_target_node.py"


def _child_env() -> dict[str, str]:
    return child_env(DOMAIN_ID, src_path=True)


def _start(cmd: list[str], log: Path) -> subprocess.Popen:
    with open(log, "wb") as out:
        return subprocess.Popen(cmd, env=_child_env(), stdout=out, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL)


def _recorder(bag: Path, log: Path, *ros_args: str) -> subprocess.Popen:
    return _start([sys.executable, "-m", "lff_bringup.bag.recorder_node", "--ros-args", "-p", f"bag:={bag}",
                   "-p", "parameter_timeout_s:=1.0", *ros_args], log)


def _stop(proc: subprocess.Popen, sig: int = signal.SIGINT, timeout: float = 30.0) -> int:
    """Signal ``proc`` and wait for it (kill it if it does not end); returns its exit code."""
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10.0)
    return proc.returncode


@pytest.fixture(scope="module")
def context() -> Iterator[Context]:
    ctx = Context()
    rclpy.init(context=ctx, domain_id=DOMAIN_ID)
    yield ctx
    ctx.try_shutdown()


@pytest.fixture
def procs() -> Iterator[list[subprocess.Popen]]:
    """Processes a test starts; whatever is still running at the end is stopped."""
    started: list[subprocess.Popen] = []
    yield started
    for p in started:
        _stop(p, signal.SIGTERM, timeout=10.0)


class Source:
    """Publishers of four message types under a unique prefix; sequence numbers in the payload."""

    def __init__(self, context: Context, prefix: str) -> None:
        self.node = rclpy.create_node(f"rec_src_{uuid.uuid4().hex[:6]}", context=context,
                                      start_parameter_services=False)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.topics = {
            f"{prefix}/wrench": WrenchStamped, f"{prefix}/twist": Twist,
            f"{prefix}/energy": PortEnergy, f"{prefix}/state": MasterState,
        }
        self.pubs = {t: self.node.create_publisher(c, t, CONTROL_PUB_QOS) for t, c in self.topics.items()}
        self.sent = 0

    def wait_matched(self, timeout: float = 30.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if all(p.get_subscription_count() > 0 for p in self.pubs.values()):
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return False

    def publish(self, seconds: float, rate_hz: float = 1000.0, on_tick: Callable[[int], bool] | None = None) -> int:
        """Publish every topic at ``rate_hz`` for ``seconds`` (absolute pacing); ``on_tick(seq)`` may stop."""
        w, tw, e, ms = WrenchStamped(), Twist(), PortEnergy(), MasterState()
        e.energy_in, e.energy_out, e.position = [0.0], [0.0], [0.0]
        ms.alpha = [0.0]
        period = 1.0 / rate_hz
        n = int(seconds * rate_hz)
        t_next = time.monotonic()
        pw, pt, pe, pm = self.pubs.values()
        for _ in range(n):
            seq = self.sent
            w.header.stamp.sec = seq
            w.wrench.force.x = float(seq)
            tw.linear.x = float(seq)
            e.seq = seq
            ms.seq = seq
            ms.alpha = [float(seq)]
            pw.publish(w)
            pt.publish(tw)
            pe.publish(e)
            pm.publish(ms)
            self.sent += 1
            if on_tick is not None and on_tick(seq):
                break
            t_next += period
            delay = t_next - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        return self.sent

    def wait_acked(self, timeout: float = 10.0) -> bool:
        return all(p.wait_for_all_acked(Duration(seconds=timeout)) for p in self.pubs.values())

    def type_hash(self, topic: str) -> str:
        return str(self.node.get_publishers_info_by_topic(topic)[0].topic_type_hash)

    def destroy(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()


@pytest.fixture
def source(context: Context) -> Iterator[Source]:
    src = Source(context, f"/lff/test_rec_{uuid.uuid4().hex[:8]}")
    yield src
    src.destroy()


def _seqs(reader: BagReader, topic: str) -> np.ndarray:
    cols = reader.arrays(topic)
    if topic.endswith("/wrench"):
        return cols["header.stamp.sec"].astype(np.int64)
    if topic.endswith("/twist"):
        return cols["linear.x"].astype(np.int64)
    return cols["seq"].astype(np.int64)


def test_records_every_message_at_1khz(tmp_path: Path, procs: list, source: Source) -> None:
    bag = tmp_path / "every"
    log = tmp_path / "recorder.log"
    procs.append(rec := _recorder(bag, log, "-p", "all_lff:=true"))
    assert source.wait_matched(), f"recorder did not subscribe; log:\n{log.read_text(errors='replace')}"
    n = source.publish(3.0)
    assert source.wait_acked(), "the recorder did not acknowledge every sample"
    assert _stop(rec) == 0, log.read_text(errors="replace")

    assert check_bag(bag) == [], log.read_text(errors="replace")
    reader = BagReader(bag)
    meta = read_metadata_yaml(bag)
    by_name = {t["topic_metadata"]["name"]: t for t in meta["topics_with_message_count"]}
    for topic in source.topics:
        seqs = _seqs(reader, topic)
        assert len(seqs) == n, f"{topic}: {len(seqs)} of {n} recorded"
        assert np.array_equal(seqs, np.arange(n)), f"{topic}: gaps or reordering"
        tm = by_name[topic]["topic_metadata"]
        assert by_name[topic]["message_count"] == n
        assert tm["type_description_hash"] == source.type_hash(topic)
        assert tm["offered_qos_profiles"][0]["reliability"] == "reliable"
        lt = reader.arrays(topic)["log_time"]
        assert np.all(np.diff(lt) >= 0) and abs((lt[-1] - lt[0]) * 1e-9 - 3.0) < 1.0
    # the standard topics of --all-lff and the recorder's own parameter document
    assert {"/parameter_events", "/rosout", "/lff/recorder/parameters"} <= set(reader.topics)
    docs = [yaml.safe_load(str(d)) for d in reader.arrays("/lff/recorder/parameters")["data"]]
    own = [d for d in docs if "/lff_recorder" in d]
    assert own and own[0]["/lff_recorder"]["ros__parameters"]["bag"] == str(bag)

    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([bag], default_typestore=get_typestore(Stores.EMPTY)) as ar:
        conns = [c for c in ar.connections if c.topic in source.topics]
        assert sum(1 for _ in ar.messages(connections=conns)) == 4 * n


def test_sigterm_finalises(tmp_path: Path, procs: list, source: Source) -> None:
    bag = tmp_path / "term"
    log = tmp_path / "recorder.log"
    procs.append(rec := _recorder(bag, log, "-p", "all_lff:=true", "-p", "compression:=lz4"))
    assert source.wait_matched(), log.read_text(errors="replace")
    n = source.publish(1.0)
    assert source.wait_acked()
    assert _stop(rec, signal.SIGTERM) == 0, log.read_text(errors="replace")
    assert check_bag(bag) == []
    info = bag_info(bag)
    assert info["finalised"]
    assert all(info["topics"][t]["count"] == n for t in source.topics)


def test_kill9_loses_at_most_about_a_second_and_recovers(tmp_path: Path, procs: list, source: Source) -> None:
    bag = tmp_path / "killed"
    log = tmp_path / "recorder.log"
    flush = 0.5
    procs.append(rec := _recorder(bag, log, "-p", "all_lff:=true", "-p", f"flush_period_s:={flush}"))
    assert source.wait_matched(), log.read_text(errors="replace")
    killed_at: list[int] = []

    def kill_at_2_5_s(seq: int) -> bool:
        if seq == 2500 and not killed_at:
            rec.kill()  # SIGKILL, mid-stream
            killed_at.append(seq)
        return seq >= 2700

    source.publish(5.0, on_tick=kill_at_2_5_s)
    assert rec.wait(timeout=10.0) == -signal.SIGKILL
    assert not (bag / "metadata.yaml").exists()
    assert check_bag(bag)  # unfinished: no summary, no metadata

    report = recover(bag)
    assert report.action == "rewritten", report.summary()
    assert check_bag(bag) == [], report.summary()
    reader = BagReader(bag)
    lost = {}
    for topic in source.topics:
        seqs = _seqs(reader, topic)
        assert np.array_equal(seqs, np.arange(len(seqs))), f"{topic}: a gap inside the recovered part"
        lost[topic] = killed_at[0] - len(seqs)
    print(f"kill -9 at seq {killed_at[0]} (flush period {flush} s): lost per topic {lost}")
    # flushed every 0.5 s: at most one flush period plus what was in flight; <= 1 s + one chunk
    assert all(0 <= v <= 1000 * (1.0 + flush) for v in lost.values()), lost
    assert recover(bag).action == "none"


def test_parameters_and_live_changes_are_recorded(tmp_path: Path, procs: list, context: Context) -> None:
    from lff_bringup.params.client import ParamSession

    name = f"rec_target_{uuid.uuid4().hex[:6]}"
    ns = "/lff_test"
    full = f"{ns}/{name}"
    tlog = tmp_path / "target.log"
    procs.append(target := _start([sys.executable, str(TARGET_SCRIPT), name, ns], tlog))
    deadline = time.monotonic() + 30.0
    while "READY" not in tlog.read_text(errors="replace"):
        assert target.poll() is None and time.monotonic() < deadline, tlog.read_text(errors="replace")
        time.sleep(0.05)

    node = rclpy.create_node(f"rec_watch_{uuid.uuid4().hex[:6]}", context=context, start_parameter_services=False)
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(node)
    docs: list[str] = []
    events: list[object] = []
    latched = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    from rcl_interfaces.msg import ParameterEvent

    node.create_subscription(String, "/lff/recorder/parameters", lambda m: docs.append(m.data), latched)
    node.create_subscription(ParameterEvent, "/parameter_events", events.append,
                             QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))

    def spin_until(cond: Callable[[], bool], timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if cond():
                return True
            ex.spin_once(timeout_sec=0.05)
        return cond()

    bag = tmp_path / "params"
    log = tmp_path / "recorder.log"
    try:
        procs.append(rec := _recorder(bag, log, "-p", "all_lff:=true"))
        assert spin_until(lambda: any(full in d for d in docs), 40.0), log.read_text(errors="replace")
        # the recorder subscribes /parameter_events once it sees it: wait until the target's publisher has it
        assert spin_until(lambda: _recorder_on_parameter_events(node), 20.0), log.read_text(errors="replace")
        with ParamSession(domain_id=DOMAIN_ID, timeout=10.0) as session:
            outcomes = session.client(full).set_from_text({"gain.k_p": "2.5"})[0]
            assert outcomes[0].successful, outcomes
        assert spin_until(lambda: any(getattr(e, "node", "") == full and e.changed_parameters for e in events), 20.0)
        assert _stop(rec) == 0, log.read_text(errors="replace")
    finally:
        ex.shutdown()
        node.destroy_node()

    assert check_bag(bag) == []
    reader = BagReader(bag)
    snapshots = [yaml.safe_load(str(d)) for d in reader.arrays("/lff/recorder/parameters")["data"]]
    mine = [d[full]["ros__parameters"] for d in snapshots if full in d]
    assert mine and mine[0]["gain"]["k_p"] == pytest.approx(1.4)
    changes = [
        (m.node, p.name, p.value.double_value)
        for m in reader.messages("/parameter_events") for p in m.changed_parameters
    ]
    assert (full, "gain.k_p", 2.5) in changes, changes


def _recorder_on_parameter_events(node) -> bool:
    return any(i.node_name == "lff_recorder" for i in node.get_subscriptions_info_by_topic("/parameter_events"))


def test_bag_cli_records_only_the_listed_topics(tmp_path: Path, procs: list, source: Source) -> None:
    bag = tmp_path / "listed"
    log = tmp_path / "cli.log"
    wrench, twist = list(source.topics)[:2]
    procs.append(rec := _start([sys.executable, "-m", "lff_bringup.bag.cli", "record", "-o", str(bag), wrench,
                                "--no-parameters", "--flush-period", "0.2"], log))
    deadline = time.monotonic() + 30.0
    while source.pubs[wrench].get_subscription_count() == 0:
        assert rec.poll() is None and time.monotonic() < deadline, log.read_text(errors="replace")
        source.executor.spin_once(timeout_sec=0.05)
    n = source.publish(0.5)
    assert source.pubs[wrench].wait_for_all_acked(Duration(seconds=10.0))
    assert _stop(rec) == 0, log.read_text(errors="replace")
    assert source.pubs[twist].get_subscription_count() == 0
    info = bag_info(bag)
    assert set(info["topics"]) == {wrench}
    assert info["topics"][wrench]["count"] == n
    assert check_bag(bag) == []
