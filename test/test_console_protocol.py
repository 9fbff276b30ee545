"""The console's WebSocket protocol and its server-side numbers, without a running graph (issue 12).

- client messages: every malformed one gets a clear error (:class:`ClientError`), values are checked
  against the descriptors before anything is sent;
- batch frames round-trip; the per-client queue drops the oldest batch when full and counts it;
- the live decoder gives what rclpy's own deserialiser gives; tick statistics and the running RMSE;
- a real server (``ConsoleServer`` on a free port) replaying a bag written with the nodes' own CDR packers:
  malformed messages answered with an error while the replay goes on unchanged, every sample of the bag
  reaching a reading client, and a client that never reads costing a bounded queue (oldest batches dropped
  and counted) while the reading client loses nothing.
"""

from __future__ import annotations

import asyncio
import base64
import json
import math
import os
import socket
from pathlib import Path

import numpy as np
import pytest

from lff_bringup.console.protocol import (
    ClientError,
    ClientQueue,
    ParamDesc,
    check_value,
    pack_batch,
    parse_client_message,
    unpack_batch,
)
from lff_bringup.console.streams import MASTER, RunningRmse, TickStats

# ------------------------------------------------------------------------------------------- messages
BAD_MESSAGES = [
    ("not json", "not JSON"),
    ("[1, 2]", "JSON object"),
    ('{"op": "launch_missiles"}', "unknown op"),
    ('{"id": 1}', "unknown op"),
    ('{"op": "set_param", "node": "/master_controller", "name": "gain.k"}', "missing 'value'"),
    ('{"op": "set_param", "node": 3, "name": "gain.k", "value": 1}', "'node' has the wrong type"),
    ('{"op": "set_param", "node": "/m", "name": "gain.k", "value": {"a": 1}}', "'value' has the wrong type"),
    ('{"op": "set_param", "node": "/m", "name": "gain.k", "value": NaN}', "not JSON"),
    ('{"op": "estop", "extra": 1}', "unknown field(s) extra"),
    ('{"op": "estop", "id": [1]}', "'id' must be"),
    ('{"op": "replay", "action": "rewind"}', "not one of"),
    ('{"op": "replay", "action": "speed", "speed": 1000}', "0.05 .. 20"),
    ('{"op": "replay", "action": "seek", "position": "x"}', "finite number"),
    ('{"op": "estop", "pad": "' + "x" * 20000 + '"}', "too long"),
]


@pytest.mark.parametrize(("text", "expected"), BAD_MESSAGES, ids=[e for _, e in BAD_MESSAGES])
def test_malformed_client_messages_raise_a_clear_error(text: str, expected: str) -> None:
    with pytest.raises(ClientError) as info:
        parse_client_message(text)
    assert expected in str(info.value)


def test_good_client_messages_parse() -> None:
    r = parse_client_message('{"op": "set_param", "id": 7, "node": "/master_controller", "name": "gain.k", "value": 2.5}')
    assert (r.op, r.id, r.args) == ("set_param", 7, {"node": "/master_controller", "name": "gain.k", "value": 2.5})
    r = parse_client_message(b'{"op": "replay", "action": "seek", "position": 3}')
    assert r.args == {"action": "seek", "position": 3.0}
    assert parse_client_message('{"op": "estop"}').op == "estop"


ALPHA_MAX = ParamDesc("gain.alpha_max", "double", min=0.0, max=10.0)
N_DOF = ParamDesc("n_dof", "integer", read_only=True, min=1, max=6)
SEED = ParamDesc("seed", "integer", min=0, max=100)
METHOD = ParamDesc("passivity.method", "string", choices=("none", "full", "model_based", "tdpa"))


@pytest.mark.parametrize(("desc", "value", "expected"), [
    (ALPHA_MAX, 25.0, "25 is out of range [0, 10]"),
    (ALPHA_MAX, -0.1, "out of range"),
    (ALPHA_MAX, "abc", "'abc' is not a number"),
    (ALPHA_MAX, True, "expected a number"),
    (ALPHA_MAX, "inf", "not a finite number"),
    (N_DOF, 2, "read-only"),
    (SEED, 2.5, "expected an integer"),
    (METHOD, "magic", "not one of none, full, model_based, tdpa"),
    (METHOD, 3, "expected text"),
    (ParamDesc("wall.enabled", "bool"), "yes", "expected true or false"),
    (ParamDesc("topics", "string_array"), [1, 2], "every element must be of type string"),
])
def test_values_are_checked_against_the_descriptor(desc: ParamDesc, value, expected: str) -> None:
    with pytest.raises(ClientError) as info:
        check_value(desc, value)
    assert expected in str(info.value)
    assert desc.name in str(info.value)


def test_good_values_come_back_typed() -> None:
    assert check_value(ALPHA_MAX, 2) == 2.0 and isinstance(check_value(ALPHA_MAX, 2), float)
    assert check_value(ALPHA_MAX, " 1.25 ") == 1.25
    assert check_value(SEED, 3.0) == 3 and isinstance(check_value(SEED, 3.0), int)
    assert check_value(METHOD, "tdpa") == "tdpa"
    assert check_value(ParamDesc("x", "double_array"), [1, 2.5]) == [1.0, 2.5]


# ------------------------------------------------------------------------------------------- frames
def test_batch_frames_round_trip() -> None:
    cols = [("m", "t", np.arange(5) * 1e-3), ("m", "alpha", np.linspace(0, 1.4, 5)), ("s", "t", np.zeros(0))]
    frame = pack_batch({"type": "batch", "seq": 3, "status": {"x": 1}}, cols)
    assert len(frame) % 8 == 0  # float64 columns aligned for the browser's Float64Array views
    header, got = unpack_batch(frame)
    assert header["seq"] == 3 and header["status"] == {"x": 1}
    np.testing.assert_array_equal(got["m"]["alpha"], cols[1][2])
    assert got["s"]["t"].size == 0
    with pytest.raises(ValueError):
        unpack_batch(frame + b"\0" * 8)


def test_client_queue_drops_the_oldest_batch_and_counts() -> None:
    q = ClientQueue(maxlen=3)
    q.put("hello")
    for i in range(10):
        q.put(bytes([i]) * 100)
    assert len(q) == 3 and q.dropped == 8 and q.bytes == 200 + len("hello")
    assert q.get() == "hello"  # text frames (answers) survive while batches can go
    assert q.get() == bytes([8]) * 100 and q.get() == bytes([9]) * 100 and q.get() is None


# ------------------------------------------------------------------------------------------- numbers
def test_tick_stats_count_late_missed_and_gaps() -> None:
    ts = TickStats(period_s=1e-3)
    t = np.arange(100) * 1e-3
    t[50:] += 3e-3  # one period of 4 ms: late, 3 periods missed
    seq = np.arange(100, dtype=float)
    seq[60:] += 2  # two samples never reached us
    ts.update(t[:30], seq[:30])
    ts.update(t[30:], seq[30:])
    s = ts.summary()
    assert (s["samples"], s["late"], s["missed"], s["seq_gaps"]) == (100, 1, 3, 2)
    assert s["late_fraction"] == pytest.approx(1 / 99)
    assert s["rate_hz"] == pytest.approx(99 / (t[-1] - t[0]))


def test_running_rmse_per_phase_matches_the_direct_formula() -> None:
    rng = np.random.default_rng(1)
    t = np.arange(4000) * 1e-3
    f_h = np.sin(t)
    f_e = np.sin(t) + rng.normal(0, 0.3, t.size)
    phase = (t >= 2.0).astype(float)
    traj_t = t - 0.5  # the trajectory starts at 0.5 s
    r = RunningRmse()
    for lo in range(0, t.size, 37):  # batches of any size, streams in any order
        sl = slice(lo, lo + 37)
        r.add(slave=(t[sl], f_e[sl]))
        r.add(target=(t[sl], phase[sl], traj_t[sl]))
        r.add(master=(t[sl], f_h[sl]))
    got = r.summary()
    for code, name in enumerate(("free", "contact")):
        sel = (phase == code) & (traj_t >= 0)  # only while the trajectory runs
        want = math.sqrt(np.mean((f_e[sel] - f_h[sel]) ** 2))
        assert got[name]["rmse"] == pytest.approx(want, rel=1e-9)
        assert got[name]["nrmse"] == pytest.approx(want / 20.0)
        assert got[name]["samples"] == sel.sum()
    # a master sample newer than the slave's newest waits (F_e is interpolated, never extrapolated)
    r.add(master=(np.array([t[-1] + 1e-3]), np.array([0.0])))
    assert r.summary()["contact"]["samples"] == got["contact"]["samples"]


# ------------------------------------------------------------------------------------------- decoder
def test_live_decoder_matches_rclpy() -> None:
    pytest.importorskip("rclpy")
    msgs_mod = pytest.importorskip("lff_interfaces.msg")
    from rclpy.serialization import serialize_message

    from lff_bringup.console.streams import StreamDecoder

    out = []
    for i in range(40):
        m = msgs_mod.MasterState()
        m.header.stamp.sec, m.header.stamp.nanosec = 100, 1_000_000 * i
        m.seq = 1000 + i
        m.state = "active" if i < 30 else "estop"
        m.gain_schedule, m.passivity_method = "logistic", "tdpa"
        for name in ("alpha", "alpha_dot", "gamma", "p_obs", "e_obs_gain", "e_obs_channel", "beta", "f_h", "f_e",
                     "f_m", "force_command", "position", "velocity"):
            setattr(m, name, [float(i) + len(name) / 10.0])
        m.pc_active = [bool(i % 2)]
        m.rejected_samples = i // 7
        m.fault_reason = "" if i < 30 else "service ~/estop"
        out.append(bytes(serialize_message(m)))
    t, fields, text = StreamDecoder().decode(MASTER, out)
    np.testing.assert_allclose(t, 100 + np.arange(40) * 1e-3)
    np.testing.assert_array_equal(fields["seq"], 1000 + np.arange(40))
    np.testing.assert_array_equal(fields["f_h"], np.arange(40) + 0.3)
    np.testing.assert_array_equal(fields["u"], np.arange(40) + len("force_command") / 10.0)
    np.testing.assert_array_equal(fields["state"], [2.0] * 30 + [4.0] * 10)
    np.testing.assert_array_equal(fields["pc"], np.arange(40) % 2)
    assert text["state"][-1] == "estop" and text["fault_reason"][-1] == "service ~/estop"


# ------------------------------------------------------------------------------------------- server
def _write_bag(path: Path, seconds: float = 30.0) -> dict[str, int]:
    """A bag of the three state topics at 1 kHz, serialized with the nodes' own packers."""
    pytest.importorskip("rosbags")
    from lff_bringup.bag.metadata import qos_dict
    from lff_bringup.bag.writer import BagWriter
    from lff_common.msg_convert import (
        MasterStatePacker,
        OperatorTargetPacker,
        SlaveStatePacker,
    )

    n = int(seconds * 1000)
    w = BagWriter(path)
    q = [qos_dict()]
    cm = w.add_topic("/lff/master/state", "lff_interfaces/msg/MasterState", offered_qos_profiles=q)
    cs = w.add_topic("/lff/slave/state", "lff_interfaces/msg/SlaveState", offered_qos_profiles=q)
    cd = w.add_topic("/lff/operator/target", "lff_interfaces/msg/OperatorTarget", offered_qos_profiles=q)
    mp, sp, dp = MasterStatePacker("lff_master", 1), SlaveStatePacker("lff_slave", "sim", 1), OperatorTargetPacker("lff_master")
    t0 = 1_700_000_000_000_000_000
    for i in range(n):
        ns = t0 + i * 1_000_000
        sec, nsec = divmod(ns, 1_000_000_000)
        x = 0.1 * math.sin(i * 1e-3)
        w.write(cm, ns, mp.pack(sec, nsec, i, "active", "logistic", "tdpa", tuple([x + k] for k in range(13)), [False],
                                0, ""))
        w.write(cs, ns + 1000, sp.pack(sec, nsec + 1000, i, tuple([x + k] for k in range(7)), [False]))
        w.write(cd, ns + 2000, dp.pack(sec, nsec + 2000, x, 0.0, "free" if i < n // 2 else "contact", 0, i * 1e-3))
    w.close()
    return {"m": n, "s": n, "d": n}


def _slow_handshake(port: int) -> socket.socket:
    """A WebSocket client that never reads (tiny receive buffer): the server's queue for it must stay bounded."""
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    s.connect(("127.0.0.1", port))
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall((f"GET /ws HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
               f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n").encode())
    return s


def test_server_replays_every_sample_answers_bad_messages_and_bounds_a_slow_client(tmp_path: Path) -> None:
    aiohttp = pytest.importorskip("aiohttp")
    from lff_bringup.console.replay import ReplaySource
    from lff_bringup.console.server import UPLOT_DIR, ConsoleServer

    if not (UPLOT_DIR / "uPlot.iife.min.js").is_file():
        pytest.skip("uPlot not installed (make setup runs npm ci)")
    counts = _write_bag(tmp_path / "bag")
    source = ReplaySource(tmp_path / "bag")
    assert source.duration == pytest.approx(29.999, abs=1e-3)
    server = ConsoleServer(source, host="127.0.0.1", port=0, queue_len=4)

    async def scenario() -> dict:
        stop = asyncio.Event()
        urls: list[str] = []
        task = asyncio.ensure_future(server.run(urls.append, stop))
        while not urls:
            await asyncio.sleep(0.01)
        slow = _slow_handshake(server.port)
        got = {"m": 0, "s": 0, "d": 0}
        errors, results, resets, dropped = [], [], 0, []
        async with aiohttp.ClientSession() as session, session.ws_connect(f"http://127.0.0.1:{server.port}/ws") as ws:
            for bad in ('{"op": "set_param", "id": 1, "node": "/master_controller", "name": "gain.k", "value": 3}',
                        '{"op": "estop", "id": 2}', "garbage", '{"op": "replay", "id": 3, "action": "speed", "speed": 99}'):
                await ws.send_str(bad)
            await ws.send_str('{"op": "replay", "id": 4, "action": "speed", "speed": 20}')
            last_pos = 0.0
            while True:
                msg = await asyncio.wait_for(ws.receive(), 10.0)
                if msg.type == aiohttp.WSMsgType.TEXT:
                    m = json.loads(msg.data)
                    if m["type"] == "error":
                        errors.append(m["message"])
                    elif m["type"] == "result":
                        results.append(m)
                    elif m["type"] == "dropped":
                        dropped.append(m)
                    continue
                header, cols = unpack_batch(msg.data)
                if header["reset"]:
                    resets += 1
                    got = {"m": 0, "s": 0, "d": 0}
                for k, n in header["counts"].items():
                    got[k] += n
                    if n:  # times in order, within the bag
                        assert np.all(np.diff(cols[k]["t"]) > 0)
                if "status" not in header:  # the status rides on every third batch
                    continue
                last_pos = header["status"]["replay"]["position"]
                if not header["status"]["replay"]["playing"] and last_pos >= source.duration:
                    break
            slow_client = [c for c in server.clients if tuple(c.peer[:2]) == slow.getsockname()[:2]]
            health = {"queued": [len(c.queue) for c in slow_client], "dropped": [c.queue.dropped for c in slow_client],
                      "bytes": [c.queue.bytes for c in slow_client]}
        slow.close()
        stop.set()
        await task
        return {"got": got, "errors": errors, "results": results, "resets": resets, "dropped": dropped,
                "health": health, "last_pos": last_pos}

    out = asyncio.run(scenario())
    # every malformed or impossible request got an error, the valid one a result, and the replay ran on
    assert any("no live graph" in e for e in out["errors"]), out["errors"]
    assert any("not JSON" in e for e in out["errors"]) and any("0.05 .. 20" in e for e in out["errors"])
    assert [r["id"] for r in out["results"] if r["ok"]] == [4]
    # every sample of the bag reached the reading client, none dropped for it
    assert out["got"] == counts, (out["got"], counts)
    assert out["dropped"] == []
    # the silent client: at most queue_len frames held for it, the rest dropped and counted
    assert out["health"]["queued"] and max(out["health"]["queued"]) <= 4
    assert min(out["health"]["dropped"]) > 10
    assert max(out["health"]["bytes"]) < 4 * 2_000_000


def test_cli_warns_off_localhost_and_refuses_a_bad_bag(tmp_path: Path, capsys) -> None:
    from lff_bringup.console.cli import main

    assert main(["--host", "0.0.0.0", "--bag", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert "WARNING" in err and "anyone who can reach this address can stop and retune the robot" in err
    assert "cannot read bag" in err
    assert main(["--bag", str(tmp_path / "missing")]) == 2
    assert "WARNING" not in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--port", "70000"])


def test_token_guards_the_page_and_the_websocket(tmp_path: Path) -> None:
    aiohttp = pytest.importorskip("aiohttp")
    from lff_bringup.console.replay import ReplaySource
    from lff_bringup.console.server import UPLOT_DIR, ConsoleServer

    if not (UPLOT_DIR / "uPlot.iife.min.js").is_file():
        pytest.skip("uPlot not installed (make setup runs npm ci)")
    _write_bag(tmp_path / "bag", seconds=1.0)
    server = ConsoleServer(ReplaySource(tmp_path / "bag"), port=0, token="s3cret")

    async def scenario() -> list:
        stop = asyncio.Event()
        urls: list[str] = []
        task = asyncio.ensure_future(server.run(urls.append, stop))
        while not urls:
            await asyncio.sleep(0.01)
        base = f"http://127.0.0.1:{server.port}"
        out = []
        async with aiohttp.ClientSession() as s:
            for path in ("/", "/ws", "/health", "/?token=wrong", "/?token=s3cret", "/static/console.js",
                         "/vendor/uPlot.iife.min.js", "/static/../server.py"):
                async with s.get(base + path) as r:
                    out.append(r.status)
            async with s.ws_connect(base + "/ws?token=s3cret") as ws:
                hello = json.loads((await ws.receive(timeout=5.0)).data)
                out.append(hello["type"])
        stop.set()
        await task
        return out

    assert asyncio.run(scenario()) == [403, 403, 403, 403, 200, 200, 200, 404, "hello"]
    assert server.url.endswith("?token=s3cret")


def test_describe_all_reads_values_beside_an_uninitialised_parameter() -> None:
    """The channel declares ``forward.types`` without a value; rclpy then answers a get of all names with
    nothing. The console's parameter panel still needs every other value (ParameterClient.describe_all)."""
    rclpy = pytest.importorskip("rclpy")
    import threading

    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from lff_bringup.params.client import ParamSession

    domain = int(os.environ.get("ROS_DOMAIN_ID", "0") or 0)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node(f"lff_uninit_{os.getpid()}", context=ctx)
    node.declare_parameter("delay_s", 0.015)
    node.declare_parameter("types", Parameter.Type.STRING_ARRAY)  # declared, no value
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    stop = threading.Event()
    spinner = threading.Thread(target=lambda: [ex.spin_once(timeout_sec=0.05) for _ in iter(stop.is_set, True)])
    spinner.start()
    try:
        with ParamSession(timeout=10.0, domain_id=domain) as session:
            infos = session.client(f"/lff_uninit_{os.getpid()}").describe_all()
        assert infos["delay_s"].python_value == 0.015
        assert infos["types"].python_value is None
    finally:
        stop.set()
        spinner.join(timeout=5)
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def test_layout_fast_path_matches_the_general_decoder_on_mixed_batches() -> None:
    """Batches where a string changes length (or not: 'free' and 'contact' pad to one size) or a per-DoF
    array is empty in some messages decode exactly as the bag reader's general decoder does."""
    pytest.importorskip("rclpy")
    msgs_mod = pytest.importorskip("lff_interfaces.msg")
    from rclpy.serialization import serialize_message

    from lff_bringup.bag.reader import decode_columns
    from lff_bringup.console.streams import SLAVE, STREAM_TYPES, TARGET, StreamDecoder

    rng = np.random.default_rng(3)
    d = StreamDecoder()
    batches = {MASTER: [], SLAVE: [], TARGET: []}
    for i in range(60):
        m = msgs_mod.MasterState()
        m.seq, m.state = i, ("waiting", "active", "estop", "ready", "fault")[i % 5]
        for name in ("alpha", "gamma", "f_h", "f_e", "force_command", "position", "e_obs_channel", "beta"):
            setattr(m, name, [float(rng.normal())])
        m.fault_reason = "x" * (i % 3)
        batches[MASTER].append(bytes(serialize_message(m)))
        s = msgs_mod.SlaveState()
        s.seq = i
        for name in ("x_cmd", "position", "f_e", "e_obs_channel"):
            setattr(s, name, [float(rng.normal())] if i % 4 else [])
        batches[SLAVE].append(bytes(serialize_message(s)))
        t = msgs_mod.OperatorTarget()
        t.position, t.phase, t.trajectory_time = float(rng.normal()), ("free", "contact")[i % 2], i * 1e-3
        batches[TARGET].append(bytes(serialize_message(t)))
    for stream, msgs in batches.items():
        for lo, hi in ((0, 60), (0, 1), (10, 45)):
            fast = d.decode(stream, msgs[lo:hi])
            slow = d.from_columns(stream, decode_columns(msgs[lo:hi], STREAM_TYPES[stream], d.store))
            np.testing.assert_array_equal(fast[0], slow[0])
            for k in slow[1]:
                np.testing.assert_array_equal(fast[1][k], slow[1][k], err_msg=f"{stream}.{k}")
            for k in slow[2]:
                assert list(fast[2][k]) == list(slow[2][k]), (stream, k)
    assert d._layouts  # the fast path was taken
