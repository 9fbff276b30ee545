"""``lff-bringup --console`` (composed layout): the console reads the state topics from its own bag tap in
shared memory, not over DDS, and still gets every sample.

On a running graph (sim, no wall): the console's ``/health`` names the tap as its source; a WebSocket client
receives the master and slave state samples with consecutive ``seq`` (none lost) at the loop's rate; at the
end the summary holds the console tap's counters (nothing dropped) and its shared-memory file is gone.
Uses the run's ROS_DOMAIN_ID, bounded waits, and kills the process group it started.
"""

from __future__ import annotations

import asyncio
import json
import os
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")
aiohttp = pytest.importorskip("aiohttp")

from lff_bringup.console.protocol import unpack_batch  # noqa: E402
from live_helpers import child_env, domain_id  # noqa: E402
from live_helpers import free_port as _free_port  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def _env() -> dict[str, str]:
    return child_env(domain_id())


def _health(port: int) -> dict | None:
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/health", timeout=2.0) as r:
            return json.loads(r.read())
    except OSError:
        return None


async def _receive(port: int, seconds: float) -> tuple[dict, dict[str, list[np.ndarray]]]:
    got: dict[str, list[np.ndarray]] = {"m": [], "s": []}
    hello: dict = {}
    async with aiohttp.ClientSession() as session:
        async with session.ws_connect(f"http://127.0.0.1:{port}/ws") as ws:
            t_end = time.monotonic() + seconds
            while time.monotonic() < t_end:
                msg = await ws.receive(timeout=5.0)
                if msg.type == aiohttp.WSMsgType.TEXT:
                    m = json.loads(msg.data)
                    if m.get("type") == "hello":
                        hello = m
                elif msg.type == aiohttp.WSMsgType.BINARY:
                    _, cols = unpack_batch(msg.data)
                    for stream in got:
                        if "seq" in cols.get(stream, {}):
                            got[stream].append(cols[stream]["seq"].copy())
                else:
                    break
    return hello, got


def test_the_console_beside_the_graph_reads_every_state_sample_from_its_tap(tmp_path: Path) -> None:
    port = _free_port()
    summary = tmp_path / "summary.json"
    graph = subprocess.Popen(
        [sys.executable, "-m", "lff_bringup.bringup", "--duration", "20", "--no-metrics", "--quiet",
         "--summary", str(summary), "--set", "slave.wall.enabled=false", "--console", str(port)],
        env=_env(), cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        start_new_session=True)
    health = None
    try:
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and graph.poll() is None:
            health = _health(port)
            if health is not None and health.get("frames", 0) > 30:
                break
            time.sleep(0.2)
        assert health is not None, graph.stdout.read() if graph.poll() is not None else "console never answered"
        assert health["mode"] == "live" and health["source"].startswith("tap "), health
        tap_path = Path(health["source"][len("tap "):])
        assert tap_path.exists()
        time.sleep(3.0)  # the loop is running (the graph needs a moment to match its peers)
        _, got = asyncio.run(_receive(port, 4.0))
        for stream in ("m", "s"):
            seq = np.concatenate(got[stream]) if got[stream] else np.zeros(0)
            assert seq.size > 0.6 * 4000, (stream, seq.size)  # ~1 kHz (a loaded machine runs a little slower)
            steps = np.diff(seq)
            # every sample, in order: no gap anywhere in what the page received
            assert np.all(steps == 1), (stream, np.unique(steps, return_counts=True))
        rc = graph.wait(timeout=90.0)
        out = graph.stdout.read()
        assert rc == 0, out[-3000:]
    finally:
        if graph.poll() is None:
            os.killpg(graph.pid, signal.SIGINT)
            try:
                graph.wait(timeout=20.0)
            except subprocess.TimeoutExpired:
                os.killpg(graph.pid, signal.SIGKILL)
                graph.wait(timeout=5.0)
        console_pid = (health or {}).get("pid")
        if console_pid:  # the console runs in a session of its own; bringup stops it, or this does
            deadline = time.monotonic() + 10.0
            while time.monotonic() < deadline and os.path.exists(f"/proc/{console_pid}"):
                time.sleep(0.1)
            try:
                os.killpg(console_pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
    s = json.loads(summary.read_text())
    stats = s["console_tap_stats"]
    assert stats["published"] > 3 * 15_000 and stats["dropped"] == 0, stats  # 3 state topics, ~20 s at 1 kHz
    assert stats["topics"] == 3, stats
    assert not tap_path.exists()  # unlinked once the console stopped
