"""Issue 4 on the running graph: gains and delays tuned live with ``lff-param`` (the standard
rcl_interfaces services) show up in the controller's diagnostics and the channel's measured delay; an
out-of-range and an inconsistent set are rejected with the value unchanged; dump then load round-trips.

One ``lff-bringup`` (compose, sim) runs for the whole test module; the checks read ``/lff/master/state``
and ``/lff/channel/stats`` with a private-context subscriber on the same ROS_DOMAIN_ID.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")
lff_msgs = pytest.importorskip("lff_interfaces.msg")

from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402

from lff_common.qos import CONTROL_SUB_QOS  # noqa: E402

import live_helpers as live  # noqa: E402
from live_helpers import DOMAIN_ID, child_env  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def _env() -> dict[str, str]:
    return child_env(DOMAIN_ID)


def lff_param(*args: str, timeout: float = 30.0) -> subprocess.CompletedProcess[str]:
    return live.lff_param(*args, env=_env(), timeout=timeout)


class Observer:
    """Newest MasterState and ChannelStats of the running graph."""

    def __init__(self) -> None:
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=DOMAIN_ID)
        self.node = rclpy.create_node("lff_live_tuning_probe", context=self.ctx)
        self.state = None
        self.stats = None
        self.node.create_subscription(lff_msgs.MasterState, "/lff/master/state", self._on_state, CONTROL_SUB_QOS)
        self.node.create_subscription(lff_msgs.ChannelStats, "/lff/channel/stats", self._on_stats, 10)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self._stop = False
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _on_state(self, msg) -> None:
        self.state = msg

    def _on_stats(self, msg) -> None:
        self.stats = msg

    def _spin(self) -> None:
        while not self._stop and self.ctx.ok():
            self.ex.spin_once(timeout_sec=0.05)

    def until(self, pred: Callable[[], bool], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                if pred():
                    return True
            except (AttributeError, IndexError, TypeError):
                pass
            time.sleep(0.05)
        return False

    def forward_delay(self) -> float:
        s = self.stats
        vals = [d for d, direction in zip(s.measured_delay_mean, s.directions) if direction == "forward" and d > 0]
        return sum(vals) / len(vals) if vals else math.nan

    def close(self) -> None:
        self._stop = True
        self._thread.join(timeout=5.0)
        self.ex.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


@pytest.fixture(scope="module")
def graph(tmp_path_factory) -> Iterator[Observer]:
    tmp = tmp_path_factory.mktemp("live")
    # no wall: alpha stays at its free-motion value alpha_max / (1 + exp(-k F_e0)) the whole run
    cmd = [sys.executable, "-m", "lff_bringup.bringup", "--duration", "120", "--no-metrics", "--quiet",
           "--summary", str(tmp / "summary.json"), "--set", "slave.wall.enabled=false"]
    proc = subprocess.Popen(cmd, env=_env(), cwd=tmp, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(l.rstrip() for l in proc.stderr), daemon=True)  # type: ignore[union-attr]
    reader.start()
    obs = Observer()
    try:
        ok = obs.until(lambda: obs.state is not None and obs.state.state == "active", 60.0)
        assert ok, "graph did not become active:\n" + "\n".join(lines[-40:])
        yield obs
    finally:
        obs.close()
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
            try:
                proc.wait(timeout=20.0)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=5.0)


def _alpha(obs: Observer) -> float:
    return float(obs.state.alpha[0])


def test_alpha_max_k_and_f_e0_take_effect_in_the_diagnostics(graph: Observer) -> None:
    # free motion, F_e = 0: alpha = alpha_max / (1 + exp(-k F_e0)); defaults 1.4, 1 /N, 10 N -> 1.39994
    assert graph.until(lambda: abs(_alpha(graph) - 1.4 / (1 + math.exp(-10.0))) < 1e-3, 10.0), _alpha(graph)
    assert lff_param("set", "/master_controller", "gain.alpha_max", "0.7").returncode == 0
    assert graph.until(lambda: abs(_alpha(graph) - 0.7 / (1 + math.exp(-10.0))) < 1e-3, 10.0), _alpha(graph)
    # F_e0 = 1 N: alpha = 0.7 / (1 + e^-1) = 0.51175
    assert lff_param("set", "/master_controller", "gain.f_e0", "1.0").returncode == 0
    assert graph.until(lambda: abs(_alpha(graph) - 0.7 / (1 + math.exp(-1.0))) < 1e-3, 10.0), _alpha(graph)
    # k = 3 /N: alpha = 0.7 / (1 + e^-3) = 0.66676
    assert lff_param("set", "/master_controller", "gain.k", "3").returncode == 0
    assert graph.until(lambda: abs(_alpha(graph) - 0.7 / (1 + math.exp(-3.0))) < 1e-3, 10.0), _alpha(graph)
    # the passivity method switches live too
    assert lff_param("set", "/master_controller", "passivity.method", "model_based").returncode == 0
    assert graph.until(lambda: graph.state.passivity_method == "model_based", 10.0)


def test_channel_delay_changes_live_and_is_measured(graph: Observer) -> None:
    assert graph.until(lambda: abs(graph.forward_delay() - 0.015) < 0.003, 15.0), graph.stats
    assert lff_param("set", "/channel", "forward.delay_s", "0.05").returncode == 0
    # the report window after the change holds only 50 ms deliveries (stats every 1 s)
    assert graph.until(lambda: abs(graph.forward_delay() - 0.05) < 0.003, 15.0), graph.stats
    assert lff_param("set", "/channel", "forward.delay_s", "0.015").returncode == 0


def test_out_of_range_and_inconsistent_sets_are_rejected_unchanged(graph: Observer) -> None:
    before = lff_param("get", "/master_controller", "gain.k", "--yaml").stdout
    res = lff_param("set", "/master_controller", "gain.k", "-2.0")
    assert res.returncode == 4, res.stdout + res.stderr
    assert lff_param("get", "/master_controller", "gain.k", "--yaml").stdout == before
    # ft.max_abs below ft.saturation (100 N) is inconsistent: the node's reason names both
    res = lff_param("set", "/master_controller", "ft.max_abs", "50.0")
    assert res.returncode == 4 and "ft.saturation" in (res.stdout + res.stderr), res.stdout + res.stderr
    assert "1000.0" in lff_param("get", "/master_controller", "ft.max_abs").stdout
    # the channel rejects an inconsistent spike (duration longer than its period) with its reason
    assert lff_param("set", "/channel", "forward.spike_period_s", "1.0").returncode == 0
    res = lff_param("set", "/channel", "forward.spike_duration_s", "2.0")
    assert res.returncode == 4 and "spike_duration_s" in (res.stdout + res.stderr), res.stdout + res.stderr
    assert "0.0" in lff_param("get", "/channel", "forward.spike_duration_s").stdout
    assert lff_param("set", "/channel", "forward.spike_period_s", "0.0").returncode == 0
    assert graph.state.state == "active"


def test_dump_then_load_round_trips(graph: Observer, tmp_path: Path) -> None:
    path = tmp_path / "mc.yaml"
    assert lff_param("dump", "/master_controller", "--output", str(path)).returncode == 0
    assert lff_param("set", "/master_controller", "bilateral.c2", "1.3").returncode == 0
    assert "1.3" in lff_param("get", "/master_controller", "bilateral.c2").stdout
    res = lff_param("load", "/master_controller", str(path))
    assert res.returncode == 0, res.stdout + res.stderr
    out = lff_param("get", "/master_controller", "bilateral.c2", "--yaml").stdout
    assert out.strip().endswith("1.0"), out
