"""The console's Foxglove bridge at the protocol level, without ROS: a real :class:`FoxgloveBridge` (foxglove-sdk's
server) and a real client of the protocol (test/foxglove_client.mjs: ``@foxglove/ws-protocol`` run by node).

The ROS side is replaced by :class:`TableSource`, which offers what the bridge uses of the console's
``LiveSource`` (its listener lists, the control thread's ``values`` / ``descs`` caches and ``request()``) and
answers requests the way the console does: values checked by the console's own
:func:`~lff_bringup.console.protocol.check_value` at once, accepted ones answered later from another thread.
The live test (test_console_foxglove.py) runs the same client against the real graph.
"""

from __future__ import annotations

import itertools
import json
import shutil
import struct
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("foxglove")

import lff_bringup.console as console_pkg  # noqa: E402
from lff_bringup.console.cli import main as console_main  # noqa: E402
from lff_bringup.console.foxglove_bridge import (  # noqa: E402
    SERVICE_PREFIX,
    FoxgloveBridge,
    decode_trigger_response,
    encode_trigger_response,
    join_name,
    split_name,
)
from lff_bringup.console.protocol import ClientError, ParamDesc, Request, check_value  # noqa: E402

NODE = shutil.which("node")
WEB_DIR = Path(console_pkg.__file__).resolve().parent / "web"
CLIENT = Path(__file__).resolve().parent / "foxglove_client.mjs"
HAVE_CLIENT = NODE is not None and (WEB_DIR / "node_modules" / "@foxglove" / "ws-protocol" / "package.json").is_file()
needs_client = pytest.mark.skipif(not HAVE_CLIENT, reason="node or @foxglove/ws-protocol missing (make setup: npm ci)")

TOPIC = "/lff/test/state"
SCHEMA = ("lff_test/msg/State", "uint64 seq\nfloat64 x\n")
ALPHA = ParamDesc(name="gain.alpha_max", type="double", min=0.0, max=10.0)
N_DOF = ParamDesc(name="n_dof", type="integer", read_only=True)


class _Control:
    def __init__(self) -> None:
        self.descs = {"/master_controller": {"gain.alpha_max": ALPHA, "n_dof": N_DOF}}
        self.values: dict[str, dict[str, Any]] = {"/master_controller": {"gain.alpha_max": 1.4, "n_dof": 1}}


class TableSource:
    """What the bridge uses of LiveSource, answering like the console: checks at once, results later."""

    def __init__(self) -> None:
        self.sample_listeners: list[Any] = []
        self.message_listeners: list[Any] = []
        self.control = _Control()
        self.requests: list[Request] = []

    def _later(self, message: dict[str, Any]) -> None:
        def deliver() -> None:
            time.sleep(0.02)
            if message.get("type") == "result" and message.get("ok") and message.get("op") == "set_param":
                self.control.values[message["node"]][message["name"]] = message["value"]
            for f in list(self.message_listeners):
                f(message)

        threading.Thread(target=deliver, daemon=True).start()

    def request(self, req: Request) -> dict[str, Any] | None:
        self.requests.append(req)
        if req.op == "set_param":
            node, name = req.args["node"], req.args["name"]
            if node not in self.control.descs:
                raise ClientError(f"unknown node {node!r}", req.id)
            desc = self.control.descs[node].get(name)
            if desc is None:
                raise ClientError(f"{node} has no parameter {name!r}", req.id)
            try:
                value = check_value(desc, req.args["value"])
            except ClientError as exc:
                return {"type": "result", "id": req.id, "op": req.op, "ok": False, "message": str(exc)}
            self._later({"type": "result", "id": req.id, "op": req.op, "node": node, "name": name, "ok": True,
                         "value": value, "message": "set"})
            return None
        ok = req.op != "reset"
        self._later({"type": "result", "id": req.id, "op": req.op, "ok": ok,
                     "message": f"{req.op}: {'done' if ok else 'the node said no'}"})
        return None


def _cdr(seq: int, x: float) -> bytes:
    return b"\x00\x01\x00\x00" + struct.pack("<Qd", seq, x)


def _client(port: int, plan: dict[str, Any]) -> dict[str, Any]:
    res = subprocess.run([NODE, str(CLIENT), str(WEB_DIR), str(port), json.dumps(plan)], capture_output=True,
                         text=True, timeout=60, check=False)
    report = json.loads(res.stdout.strip().splitlines()[-1])
    assert "error" not in report, (report["error"], res.stderr[-2000:])
    return report


@pytest.fixture
def bridge():
    source = TableSource()
    b = FoxgloveBridge(source, {TOPIC: SCHEMA}, host="127.0.0.1", port=0, timeout=2.0, name="lff-test")
    b.start()
    stop = threading.Event()

    def publish() -> None:  # a 1 kHz stream through the console's sample hook, 30 batches a second
        seq, t0 = 0, time.time()
        while not stop.is_set():
            batch = []
            while len(batch) < 33:
                batch.append(seq)
                seq += 1
            msgs = [_cdr(s, 0.5 * s) for s in batch]
            stamps = [t0 + s * 1e-3 for s in batch]
            for f in list(source.sample_listeners):
                f(TOPIC, SCHEMA[0], msgs, stamps)
            stop.wait(0.033)

    thread = threading.Thread(target=publish, daemon=True)
    thread.start()
    try:
        yield b, source
    finally:
        stop.set()
        thread.join(timeout=5.0)
        b.stop()
    assert b.on_samples not in source.sample_listeners and b.on_message not in source.message_listeners


def test_names_and_trigger_cdr() -> None:
    assert join_name("/master_controller", "gain.alpha_max") == "/master_controller.gain.alpha_max"
    assert split_name("/master_controller.gain.alpha_max") == ("/master_controller", "gain.alpha_max")
    assert split_name("/ns/slave.wall.k") == ("/ns/slave", "wall.k")
    for bad in ("alpha_max", "/master_controller", "/master_controller.", "master_controller.x", "/.x"):
        with pytest.raises(ClientError, match="is not '/node.param'"):
            split_name(bad)
    data = encode_trigger_response(True, "/slave/estop: e-stop latched")
    assert decode_trigger_response(data) == (True, "/slave/estop: e-stop latched")
    assert decode_trigger_response(encode_trigger_response(False, "")) == (False, "")
    # the same bytes as rosbags' CDR serializer of std_srvs/srv/Trigger_Response (ROS-free cross-check)
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    typename = "std_srvs/msg/Trigger_Response"  # the response's fields as a message type
    store.register(get_types_from_msg("bool success\nstring message\n", typename))
    msg = store.deserialize_cdr(data, typename)
    assert (msg.success, msg.message) == (True, "/slave/estop: e-stop latched")
    cls = store.types[typename]
    assert store.serialize_cdr(cls(success=False, message="no"), typename) \
        == encode_trigger_response(False, "no")


def test_cli_refuses_foxglove_with_bag_and_bad_ports(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        console_main(["--bag", "/nonexistent", "--foxglove", "8765"])
    assert exc.value.code == 2
    assert "--foxglove serves the live graph only" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        console_main(["--foxglove", "70000"])
    assert "--foxglove 70000: must be 0 .. 65535" in capsys.readouterr().err


@needs_client
def test_channel_samples_and_log_times(bridge) -> None:
    b, _ = bridge
    report = _client(b.port, {"window_s": 1.0, "subscribe": [TOPIC], "keep": {TOPIC: 500}})
    assert report["server_info"]["name"] == "lff-test"
    (ch,) = [c for c in report["channels"] if c["topic"] == TOPIC]
    assert (ch["schemaName"], ch["schemaEncoding"], ch["schema"], ch["encoding"]) == (SCHEMA[0], "ros2msg", SCHEMA[1], "cdr")
    kept = report["kept"][TOPIC]
    assert len(kept) == 500
    seqs = [struct.unpack_from("<Q", bytes.fromhex(k["hex"]), 4)[0] for k in kept]
    assert seqs == list(range(seqs[0], seqs[0] + 500))  # every sample, in order, the bytes as handed over
    for k, s in zip(kept, seqs):
        assert bytes.fromhex(k["hex"]) == _cdr(s, 0.5 * s)
    t = [int(k["timestamp"]) for k in kept]
    steps = {round((b2 - a) / 1e3) for a, b2 in itertools.pairwise(t)}
    assert steps == {1000}, steps  # the header stamps (1 ms apart) as log time [ns], within 1 us
    assert report["counts"][TOPIC] / report["window_s"] > 800


@needs_client
def test_parameters_get_set_and_refusals(bridge) -> None:
    b, source = bridge
    name = "/master_controller.gain.alpha_max"
    report = _client(b.port, {"window_s": 0.1, "subscribe": [TOPIC], "get": [name, "/nope.x"],
                              "sets": [{"name": name, "value": 2.5}, {"name": name, "value": 25},
                                       {"name": "/master_controller.n_dof", "value": 3},
                                       {"name": "/slave.gain.alpha_max", "value": 1.0}]})
    assert {p["name"]: p.get("value") for p in report["params_all"]} == {name: 1.4, "/master_controller.n_dof": 1}
    assert report["params_get"] == [{"name": name, "type": "float64", "value": 1.4}]
    ok, out_of_range, read_only, unknown = report["sets"]
    assert ok["reply"] == [{"name": name, "type": "float64", "value": 2.5}] and ok["status"] == []
    assert source.control.values["/master_controller"]["gain.alpha_max"] == 2.5
    assert out_of_range["reply"] == [{"name": name, "type": "float64", "value": 2.5}]
    assert out_of_range["status"] == ["/master_controller: gain.alpha_max: 25 is out of range [0, 10]"]
    assert read_only["reply"] == [{"name": "/master_controller.n_dof", "value": 1}]
    assert "read-only" in read_only["status"][0]
    assert unknown["reply"] == [] and unknown["status"] == ["unknown node '/slave'"]
    # only the in-range set reached the source as a request for the node (the others were refused first)
    sets = [r for r in source.requests if r.op == "set_param"]
    assert [r.args["value"] for r in sets] == [2.5, 25, 3, 1.0]
    assert source.control.values["/master_controller"] == {"gain.alpha_max": 2.5, "n_dof": 1}


@needs_client
def test_parameter_events_reach_subscribers(bridge) -> None:
    b, source = bridge
    name = "/master_controller.gain.alpha_max"

    def change_elsewhere() -> None:
        time.sleep(1.0)  # the client subscribes before its window; this lands within it or after
        source.control.values["/master_controller"]["gain.alpha_max"] = 3.25
        for f in list(source.message_listeners):
            f({"type": "param_event", "node": "/master_controller", "changed": {"gain.alpha_max": 3.25}})

    threading.Thread(target=change_elsewhere, daemon=True).start()
    report = _client(b.port, {"window_s": 0.5, "subscribe": [TOPIC], "get": [name],
                              "await_update": {"name": name, "value": 3.25}})
    assert {"name": name, "type": "float64", "value": 3.25} in report["param_updates"]


@needs_client
def test_services_answer_with_the_console_result(bridge) -> None:
    b, source = bridge
    report = _client(b.port, {"window_s": 0.1, "subscribe": [TOPIC],
                              "calls": [SERVICE_PREFIX + "estop", SERVICE_PREFIX + "reset", SERVICE_PREFIX + "start"]})
    assert {s["name"] for s in report["services"]} == {SERVICE_PREFIX + op for op in ("estop", "reset", "start")}
    assert all(s["type"] == "std_srvs/srv/Trigger" for s in report["services"])
    got = [decode_trigger_response(bytes.fromhex(c["hex"])) for c in report["calls"]]
    assert got == [(True, "estop: done"), (False, "reset: the node said no"), (True, "start: done")]
    assert [r.op for r in source.requests] == ["estop", "reset", "start"]
