"""Issue 12, the Foxglove way in: ``lff-console --foxglove PORT`` on a running graph, driven by a real client of
the Foxglove WebSocket protocol (``@foxglove/ws-protocol`` and ``ws`` from the npm registry, run by node:
test/foxglove_client.mjs).

One ``lff-bringup`` (compose, sim, no wall) and one ``lff-console --foxglove`` (its own process) run for the
module; a private-context probe records every ``MasterState``. Checked: the lff channels are advertised with
their ros2msg schemas (the bag writer's definitions) and CDR encoding; the client's MasterState payloads decode
(rclpy) into the probe's very messages, every seq in a row at the graph's 1 kHz, with the header stamp as log
time; the parameters are listed as ``/node.param``, a get gives the node's value, a set changes the node
(read back with the parameter services), out-of-range, read-only and unknown ones are refused with the reason
and change nothing, a change made elsewhere reaches the subscribed client; the e-stop and reset services
stop and restart the master (seen in MasterState). ``lff-bringup --console-foxglove PORT`` serves the same
beside the graph and stops it with the graph.
"""

from __future__ import annotations

import itertools
import json
import os
import shutil
import signal
import socket
import struct
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

rclpy = pytest.importorskip("rclpy")
lff_msgs = pytest.importorskip("lff_interfaces.msg")
pytest.importorskip("aiohttp")
pytest.importorskip("foxglove")

from rclpy.context import Context  # noqa: E402
from rclpy.experimental import EventsExecutor  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from rclpy.task import Future  # noqa: E402

from lff_bringup.console.foxglove_bridge import (  # noqa: E402
    SERVICE_PREFIX,
    decode_trigger_response,
    lff_schemas,
)
from lff_bringup.console.ros_io import TOPIC_TYPES  # noqa: E402
from lff_bringup.console.server import UPLOT_DIR, WEB_DIR  # noqa: E402
from lff_common.qos import RECORDER_SUB_QOS  # noqa: E402

from live_helpers import DOMAIN_ID, child_env, until  # noqa: E402
from live_helpers import free_port as _free_port  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

NODE = shutil.which("node")
CLIENT = Path(__file__).resolve().parent / "foxglove_client.mjs"
if NODE is None:
    pytest.skip("node is not installed (the Foxglove client runs in node)", allow_module_level=True)
if not (WEB_DIR / "node_modules" / "@foxglove" / "ws-protocol" / "package.json").is_file() \
        or not (WEB_DIR / "node_modules" / "ws" / "package.json").is_file():
    pytest.skip("@foxglove/ws-protocol / ws not installed (make setup runs npm ci in the console's web/)",
                allow_module_level=True)
if not (UPLOT_DIR / "uPlot.iife.min.js").is_file():
    pytest.skip("uPlot not installed (make setup runs npm ci)", allow_module_level=True)

ALPHA_MAX = "/master_controller.gain.alpha_max"
STATE_TOPICS = ["/lff/master/state", "/lff/slave/state", "/lff/operator/target"]


def _env() -> dict[str, str]:
    return child_env(DOMAIN_ID)


def lff_param(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "lff_bringup.params.cli", "--timeout", "10", *args],
                          env=_env(), capture_output=True, text=True, timeout=40, check=False)


def param_value(node: str, name: str) -> float:
    res = lff_param("get", node, name)
    assert res.returncode == 0, res.stdout + res.stderr
    return float(res.stdout.split()[-1])


class Probe:
    """Every MasterState, SlaveState and OperatorTarget as raw bytes (decoded on demand, so none is lost to a
    slow Python callback)."""

    def __init__(self) -> None:
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=DOMAIN_ID)
        self.node = rclpy.create_node("lff_foxglove_probe", context=self.ctx)
        self.raw_by_topic: dict[str, list[bytes]] = {t: [] for t in STATE_TOPICS}
        self.raw = self.raw_by_topic["/lff/master/state"]
        self._decoded: dict[int, Any] = {}
        self._n = 0
        for topic, cls in zip(STATE_TOPICS, (lff_msgs.MasterState, lff_msgs.SlaveState, lff_msgs.OperatorTarget)):
            self.node.create_subscription(cls, topic, self.raw_by_topic[topic].append, RECORDER_SUB_QOS, raw=True)
        # C++ dispatch: 3 kHz of raw appends cost this process next to nothing (a SingleThreadedExecutor's
        # spin_once per message would take a good part of a core from the graph it measures)
        self.ex = EventsExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self._stop = False
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    @property
    def last(self) -> Any:
        return deserialize_message(self.raw[-1], lff_msgs.MasterState) if self.raw else None

    def stamps_ns(self, topic: str) -> list[int]:
        """The header stamps of every message of ``topic`` so far (each type starts with a std_msgs/Header:
        after the 4-byte CDR encapsulation, int32 sec and uint32 nanosec, little endian here)."""
        out = []
        for b in list(self.raw_by_topic[topic]):
            sec, nsec = struct.unpack_from("<iI", b, 4)
            out.append(sec * 1_000_000_000 + nsec)
        return out

    @property
    def by_seq(self) -> dict[int, Any]:
        n = len(self.raw)
        for b in self.raw[self._n:n]:
            m = deserialize_message(b, lff_msgs.MasterState)
            self._decoded[int(m.seq)] = m
        self._n = n
        return self._decoded

    def _spin(self) -> None:
        while not self._stop and self.ctx.ok():
            self.ex.spin_until_future_complete(Future(), timeout_sec=0.05)

    def close(self) -> None:
        self._stop = True
        self._thread.join(timeout=5.0)
        self.ex.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


def _stop(proc: subprocess.Popen, sig: int = signal.SIGINT) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, sig)
        try:
            proc.wait(timeout=20.0)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=5.0)


class Rig:
    def __init__(self, console: subprocess.Popen, fox_port: int, probe: Probe | None, lines: list[str]) -> None:
        self.console, self.fox_port, self.probe, self.lines = console, fox_port, probe, lines

    def client(self, plan: dict[str, Any], on_counting: Callable[[], None] | None = None,
               timeout_s: float = 120.0) -> dict[str, Any]:
        """Run test/foxglove_client.mjs with ``plan``; its report (the test fails on the client's error)."""
        proc = subprocess.Popen([NODE, str(CLIENT), str(WEB_DIR), str(self.fox_port), json.dumps(plan)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
        err: list[str] = []

        def read_stderr() -> None:
            for line in proc.stderr:
                err.append(line.rstrip())
                if line.strip() == "counting" and on_counting is not None:
                    on_counting()

        chunks: list[str] = []
        readers = [threading.Thread(target=read_stderr, daemon=True),
                   threading.Thread(target=lambda: chunks.append(proc.stdout.read()), daemon=True)]
        for r in readers:
            r.start()
        try:
            proc.wait(timeout=timeout_s)
        finally:
            _stop(proc, signal.SIGKILL)
        for r in readers:
            r.join(timeout=60.0)
        out = "".join(chunks)
        assert out.strip(), f"no report from the client (exit {proc.returncode}): {err[-20:]}\n" + "\n".join(self.lines[-20:])
        report = json.loads(out.strip().splitlines()[-1])
        assert "error" not in report, (report["error"], err[-20:], self.lines[-20:])
        assert proc.returncode == 0, err[-20:]
        return report


def test_bringup_console_foxglove_serves_foxglove_beside_the_graph(tmp_path: Path) -> None:
    """``lff-bringup --console-foxglove PORT`` (first in the module: before the rig's graph is up)."""
    fox_port = _free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "lff_bringup.bringup", "--duration", "12", "--no-metrics", "--quiet",
         "--summary", str(tmp_path / "summary.json"), "--console", str(_free_port()),
         "--console-foxglove", str(fox_port)],
        env=_env(), cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(x.rstrip() for x in proc.stdout), daemon=True).start()
    try:
        assert until(lambda: any("Foxglove WebSocket on" in x for x in lines), 60.0), "\n".join(lines[-30:])
        report = Rig(proc, fox_port, None, lines).client({"window_s": 0.5, "subscribe": ["/lff/master/state"]})
        assert report["counts"].get("/lff/master/state", 0) > 0, report["counts"]
        assert proc.wait(timeout=90) == 0, "\n".join(lines[-30:])
        assert any(f"and ws://127.0.0.1:{fox_port} (Foxglove)" in x for x in lines), "\n".join(lines[-30:])
    finally:
        _stop(proc)
    with pytest.raises(OSError):  # the console, and its Foxglove server, stopped with the graph
        socket.create_connection(("127.0.0.1", fox_port), timeout=2).close()


@pytest.fixture(scope="module")
def rig(tmp_path_factory) -> Iterator[Rig]:
    tmp = tmp_path_factory.mktemp("foxglove")
    fox_port = _free_port()
    graph = subprocess.Popen(
        [sys.executable, "-m", "lff_bringup.bringup", "--duration", "300", "--no-metrics", "--quiet",
         "--summary", str(tmp / "summary.json"), "--set", "slave.wall.enabled=false"],
        env=_env(), cwd=tmp, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
    console = subprocess.Popen([sys.executable, "-m", "lff_bringup.console", "--port", "0", "--foxglove", str(fox_port)],
                               env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                               start_new_session=True)
    lines: list[str] = []
    for stream in (graph.stderr, console.stdout):
        threading.Thread(target=lambda s=stream: lines.extend(x.rstrip() for x in s), daemon=True).start()
    probe = Probe()
    try:
        assert until(lambda: probe.last is not None and probe.last.state == "active", 90.0), \
            "graph did not become active:\n" + "\n".join(lines[-40:])
        assert until(lambda: any(f"Foxglove WebSocket on ws://127.0.0.1:{fox_port}" in x for x in lines), 30.0), \
            "\n".join(lines[-40:])
        yield Rig(console, fox_port, probe, lines)
    finally:
        probe.close()
        _stop(graph)
        _stop(console)


def test_lists_the_lff_channels_and_sends_every_master_state(rig: Rig) -> None:
    window = 3.0
    report = rig.client({"window_s": window, "subscribe": [*STATE_TOPICS, "/lff/channel/stats"],
                         "keep": {"/lff/master/state": 5000}})
    assert report["server_info"]["name"] == "lff-console"
    assert {"parameters", "services"} <= set(report["server_info"]["capabilities"])
    schemas = lff_schemas(TOPIC_TYPES)
    channels = {c["topic"]: c for c in report["channels"]}
    assert set(TOPIC_TYPES) <= set(channels), sorted(channels)
    for topic, type_name in TOPIC_TYPES.items():
        ch = channels[topic]
        assert (ch["schemaEncoding"], ch["encoding"], ch["schemaName"]) == ("ros2msg", "cdr", type_name), ch
        assert ch["schema"] == schemas[topic][1]
        assert "MSG: std_msgs/Header" in ch["schema"]  # the dependencies are concatenated, as rosbag2 stores them
    assert {s["name"] for s in report["services"]} == {SERVICE_PREFIX + op for op in ("estop", "reset", "start")}
    # every sample the graph published, at its rate (1 kHz per state topic on a quiet machine): the console
    # drains them all, the bridge sends them all. Judged against what the graph published in the window (the
    # seqs of its MasterState, 841-881 Hz on a loaded CI machine), not against a fixed 1 kHz
    rates = {t: report["counts"].get(t, 0) / report["window_s"] for t in STATE_TOPICS}
    w0, w1 = (int(x) for x in report["window_stamps"]["/lff/master/state"])
    kept = report["kept"]["/lff/master/state"]
    msgs = [deserialize_message(bytes.fromhex(k["hex"]), lff_msgs.MasterState) for k in kept]
    in_window = [m for k, m in zip(kept, msgs) if w0 <= int(k["timestamp"]) <= w1]
    graph_hz = (len(in_window) - 1) / max(1e-9, (w1 - w0) * 1e-9)
    print(f"messages per second received by the Foxglove client: {rates}; the graph published MasterState at "
          f"{graph_hz:.1f} Hz (seq {in_window[0].seq}..{in_window[-1].seq})")
    assert len(kept) < 5000, len(kept)  # the kept ones cover the window
    n_master = report["counts"]["/lff/master/state"]
    assert n_master == len(in_window) == int(in_window[-1].seq) - int(in_window[0].seq) + 1, (
        n_master, len(in_window), in_window[0].seq, in_window[-1].seq)
    assert graph_hz > 500.0, graph_hz  # the loop ran (its own rate is test_bringup's and the benchmarks')
    # the other state topics: every message the graph published within the client's span of that topic, as
    # this process's own reader of it counted them (they come from other timers than MasterState: CI once
    # saw OperatorTarget at 846 msg/s beside MasterState's 1006, so MasterState's count is no measure of it)
    for t in STATE_TOPICS[1:]:
        a, b = (int(x) for x in report["window_stamps"][t])
        published = sum(1 for ns in rig.probe.stamps_ns(t) if a <= ns <= b)
        print(f"{t}: the client received {report['counts'].get(t, 0)}, the probe saw {published} in its span")
        assert published > 500 * (b - a) * 1e-9, (t, published, (b - a) * 1e-9)  # the topic flowed
        assert report["counts"].get(t, 0) >= published, (t, report["counts"], published)
    assert report["counts"].get("/lff/channel/stats", 0) >= 1  # 1 Hz
    # the payloads decode into MasterState (rclpy), seq without a gap, the header stamp as log time
    assert len(kept) > 0.5 * 1000 * window, len(kept)
    seqs = [int(m.seq) for m in msgs]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), [b - a for a, b in itertools.pairwise(seqs) if b - a != 1][:10]
    assert {m.state for m in msgs} == {"active"}
    for k, m in zip(kept, msgs):
        stamp_ns = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
        assert abs(int(k["timestamp"]) - stamp_ns) <= 1000, (k["timestamp"], stamp_ns)
    # ... and they are the probe's very messages (same seq, same fields)
    by_seq = rig.probe.by_seq
    common = [m for m in msgs if int(m.seq) in by_seq]
    assert len(common) > 0.5 * len(msgs), (len(common), len(msgs))
    for m in common:
        assert m == by_seq[int(m.seq)], int(m.seq)


def test_gets_and_sets_a_parameter(rig: Rig) -> None:
    before = param_value("/master_controller", "gain.alpha_max")
    elsewhere = 1.3 if before != 1.3 else 1.35
    done = threading.Event()

    def change_elsewhere() -> None:  # while the client is subscribed to alpha_max's updates
        lff_param("set", "/master_controller", "gain.alpha_max", str(elsewhere))
        done.set()

    report = rig.client({"window_s": 0.5, "subscribe": ["/lff/master/state"], "get": [ALPHA_MAX],
                         "await_update": {"name": ALPHA_MAX, "value": elsewhere}}, on_counting=change_elsewhere)
    assert done.wait(60.0)
    # the change made elsewhere reached the subscribed client (/parameter_events)
    assert elsewhere in [p["value"] for p in report["param_updates"] if p["name"] == ALPHA_MAX], report["param_updates"]
    names = {p["name"]: p for p in report["params_all"]}
    for node in ("/master_controller", "/slave", "/channel", "/master_device_sim"):
        assert any(n.startswith(node + ".") for n in names), (node, sorted(names)[:10])
    assert names[ALPHA_MAX]["type"] == "float64"
    assert names["/master_controller.n_dof"]["value"] == 1 and "type" not in names["/master_controller.n_dof"]
    assert param_value("/master_controller", "gain.alpha_max") == elsewhere
    later = rig.client({"window_s": 0.3, "subscribe": ["/lff/master/state"], "get": [ALPHA_MAX],
                        "sets": [{"name": ALPHA_MAX, "value": 1.2},
                                 {"name": ALPHA_MAX, "value": 25},
                                 {"name": "/master_controller.n_dof", "value": 3},
                                 {"name": "/master_controller.no_such_param", "value": 1.0},
                                 {"name": "alpha_max", "value": 1.0}]})
    assert later["params_get"] == [{"name": ALPHA_MAX, "type": "float64", "value": elsewhere}]
    ok, out_of_range, read_only, unknown, bad_name = later["sets"]
    # in range: the node's parameter changes (read back with the parameter services)
    assert ok["reply"] == [{"name": ALPHA_MAX, "type": "float64", "value": 1.2}], ok
    assert ok["status"] == []
    assert param_value("/master_controller", "gain.alpha_max") == 1.2
    # out of range: refused with the reason, the reply holds the unchanged value, the node is unchanged
    assert out_of_range["reply"] == [{"name": ALPHA_MAX, "type": "float64", "value": 1.2}], out_of_range
    assert any("out of range [0, 10]" in s for s in out_of_range["status"]), out_of_range
    assert read_only["reply"][0]["value"] == 1 and any("read-only" in s for s in read_only["status"]), read_only
    assert unknown["reply"] == [] and any("no parameter 'no_such_param'" in s for s in unknown["status"]), unknown
    assert bad_name["reply"] == [] and any("is not '/node.param'" in s for s in bad_name["status"]), bad_name
    assert param_value("/master_controller", "gain.alpha_max") == 1.2
    assert lff_param("set", "/master_controller", "gain.alpha_max", str(before)).returncode == 0


def test_estop_and_reset_services(rig: Rig) -> None:
    from std_srvs.srv import Trigger

    assert rig.probe.last.state == "active"
    report = rig.client({"window_s": 0.2, "subscribe": ["/lff/master/state"], "calls": [SERVICE_PREFIX + "estop"]})
    (call,) = report["calls"]
    assert call["encoding"] == "cdr", call
    response = deserialize_message(bytes.fromhex(call["hex"]), Trigger.Response)
    assert response.success, response.message
    assert (response.success, response.message) == decode_trigger_response(bytes.fromhex(call["hex"]))
    assert "/master_controller/estop" in response.message and "/slave/estop" in response.message
    assert until(lambda: rig.probe.last.state == "estop", 5.0), rig.probe.last.state
    report = rig.client({"window_s": 0.2, "subscribe": ["/lff/master/state"], "calls": [SERVICE_PREFIX + "reset"]})
    response = deserialize_message(bytes.fromhex(report["calls"][0]["hex"]), Trigger.Response)
    assert response.success, response.message
    assert until(lambda: rig.probe.last.state == "active", 10.0), rig.probe.last.state
