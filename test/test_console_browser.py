"""Issue 12 in a real browser: lff-console on a running graph, driven by headless Chromium (Debian's
``chromium`` + ``chromium-driver``, selenium from PyPI; nothing downloaded at run time).

One ``lff-bringup`` (compose, sim, no wall so alpha stays at its free-motion value) and one ``lff-console``
(its own process) run for the module; a private-context probe records every ``MasterState`` by ``seq``.
Checked: the plots update and the values drawn are the MasterState samples (same seq, same numbers,
received within a few batches); the alpha_max slider sets the node's parameter (read back with the parameter
services); out-of-range, non-numeric and inconsistent values show the reason (the node's own for the last)
and leave the node unchanged; malformed WebSocket messages get an error and change no parameter; the e-stop
button takes the force command to 0 within the e-stop fade and the page shows ``estop`` from the topics;
reset brings it back; killing the graph shows the stale overlay at once. A screenshot of the running page
is taken (``LFF_CONSOLE_SCREENSHOT=PATH`` keeps it, e.g. docs/console.png). ``lff-bringup --console PORT``
serves the console beside the graph and stops it with the graph.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")
lff_msgs = pytest.importorskip("lff_interfaces.msg")
webdriver = pytest.importorskip("selenium.webdriver")
pytest.importorskip("aiohttp")

from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402

from lff_bringup.console.server import UPLOT_DIR  # noqa: E402
from lff_common.qos import RECORDER_SUB_QOS  # noqa: E402

import live_helpers as live  # noqa: E402
from live_helpers import DOMAIN_ID, child_env, until  # noqa: E402
from live_helpers import free_port as _free_port  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMEDRIVER = shutil.which("chromedriver")
if not (CHROMIUM and CHROMEDRIVER):
    pytest.skip("Debian's chromium and chromium-driver are not installed (make setup installs them as root)",
                allow_module_level=True)
if not (UPLOT_DIR / "uPlot.iife.min.js").is_file():
    pytest.skip("uPlot not installed (make setup runs npm ci)", allow_module_level=True)


def _env() -> dict[str, str]:
    return child_env(DOMAIN_ID)


def lff_param(*args: str) -> subprocess.CompletedProcess[str]:
    return live.lff_param(*args, env=_env())


def param_value(node: str, name: str) -> str:
    res = lff_param("get", node, name)
    assert res.returncode == 0, res.stdout + res.stderr
    return res.stdout.strip()


class Probe:
    """Every MasterState (raw bytes, with their arrival time; decoded on demand, so none is lost to a slow
    Python callback)."""

    def __init__(self) -> None:
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=DOMAIN_ID)
        self.node = rclpy.create_node("lff_console_probe", context=self.ctx)
        self.raw: list[tuple[float, bytes]] = []
        self._decoded: dict[int, tuple[float, object]] = {}
        self._n_decoded = 0
        self.node.create_subscription(lff_msgs.MasterState, "/lff/master/state",
                                      lambda b: self.raw.append((time.monotonic(), b)), RECORDER_SUB_QOS, raw=True)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self._stop = False
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    @property
    def last(self):
        from rclpy.serialization import deserialize_message

        return deserialize_message(self.raw[-1][1], lff_msgs.MasterState) if self.raw else None

    @property
    def by_seq(self) -> dict[int, tuple[float, object]]:
        from rclpy.serialization import deserialize_message

        n = len(self.raw)
        for t, b in self.raw[self._n_decoded:n]:
            m = deserialize_message(b, lff_msgs.MasterState)
            self._decoded[int(m.seq)] = (t, m)
        self._n_decoded = n
        return self._decoded

    def _spin(self) -> None:
        while not self._stop and self.ctx.ok():
            self.ex.spin_once(timeout_sec=0.05)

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
    def __init__(self, graph: subprocess.Popen, console: subprocess.Popen, port: int, probe: Probe, driver,
                 lines: list[str]) -> None:
        self.graph, self.console, self.port, self.probe, self.driver, self.lines = graph, console, port, probe, driver, lines

    def js(self, script: str, *args):
        return self.driver.execute_script(script, *args)

    def row(self, panel: str, node: str, name: str):
        from selenium.webdriver.common.by import By

        return self.driver.find_element(By.CSS_SELECTOR, f'#{panel} .prow[data-node="{node}"][data-name="{name}"]')

    def set_field(self, panel: str, node: str, name: str, text: str) -> str:
        """Type ``text`` into the parameter's field and press Enter; return the row's message once answered."""
        from selenium.webdriver.common.by import By
        from selenium.webdriver.common.keys import Keys

        row = self.row(panel, node, name)
        self.js("arguments[0].querySelector('.pmsg').textContent = ''", row)
        field = row.find_element(By.CSS_SELECTOR, ".pfield")
        field.send_keys(Keys.CONTROL, "a")  # typed over the selection: one change event, at Enter
        field.send_keys(text, Keys.ENTER)
        def answered():
            m = self.row(panel, node, name).find_element(By.CSS_SELECTOR, ".pmsg").text
            return m if m and m != "setting ..." else None

        return until(answered, 20.0)


@pytest.fixture(scope="module")
def rig(tmp_path_factory) -> Iterator[Rig]:
    tmp = tmp_path_factory.mktemp("console")
    port = _free_port()
    graph = subprocess.Popen(
        [sys.executable, "-m", "lff_bringup.bringup", "--duration", "400", "--no-metrics", "--quiet",
         "--summary", str(tmp / "summary.json"), "--set", "slave.wall.enabled=false"],
        env=_env(), cwd=tmp, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
    console = subprocess.Popen([sys.executable, "-m", "lff_bringup.console", "--port", str(port)], env=_env(),
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    lines: list[str] = []
    for stream in (graph.stderr, console.stdout):
        threading.Thread(target=lambda s=stream: lines.extend(x.rstrip() for x in s), daemon=True).start()
    probe = Probe()
    driver = None
    try:
        assert until(lambda: probe.last is not None and probe.last.state == "active", 90.0), \
            "graph did not become active:\n" + "\n".join(lines[-40:])
        opts = webdriver.ChromeOptions()
        for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                    f"--user-data-dir={tempfile.mkdtemp(prefix='lff-chromium-')}", "--window-size=1600,1500"):
            opts.add_argument(arg)
        opts.binary_location = CHROMIUM
        os.environ["SE_OFFLINE"] = "true"  # never let selenium download a driver
        driver = webdriver.Chrome(service=webdriver.ChromeService(CHROMEDRIVER), options=opts)
        driver.set_script_timeout(20)
        driver.get(f"http://127.0.0.1:{port}/")
        rig = Rig(graph, console, port, probe, driver, lines)
        assert until(lambda: rig.js("return window.lffConsole.latest('m') !== null"), 30.0), "\n".join(lines[-40:])
        assert until(lambda: rig.js("return document.querySelectorAll('#key-params .prow').length >= 8"), 30.0)
        yield rig
    finally:
        if driver is not None:
            driver.quit()
        probe.close()
        _stop(graph)
        _stop(console)


def _browser_errors(driver) -> list[str]:
    return [e["message"] for e in driver.get_log("browser") if e["level"] == "SEVERE" and "favicon" not in e["message"]]


def test_plots_update_and_draw_the_master_state_samples(rig: Rig) -> None:
    first = rig.js("return window.lffConsole.latest('m')")
    time.sleep(0.5)
    got = rig.js("return window.lffConsole.drawNow('forces', 'm', 'f_h')")
    newest_probe = max(rig.probe.by_seq)
    latest = got["latest"]
    assert latest["seq"] > first["seq"] + 50, (first, latest)  # the page keeps receiving
    seq = int(latest["seq"])
    # the page's newest sample is a few batches (33 ms each) behind the probe's at most (a loaded machine
    # delays the console and the browser, normal-priority processes, more than this probe)
    assert newest_probe - seq < 400, (newest_probe, seq)
    # the page's samples are the MasterState samples: same seq, same numbers (the probe, a Python reader in
    # this busy test process, may itself miss samples under load, a stall's worth in a row: compare up to 50
    # that both have, spread over the whole window the page received since ``first``)
    by_seq = rig.probe.by_seq
    both = [q for q in range(seq, int(first["seq"]), -1) if q in by_seq]
    common = both[:: max(1, len(both) // 50)][:50]
    assert len(common) >= 20, (first["seq"], seq, len(both), sorted(by_seq)[-5:])
    for q in common:
        sample = latest if q == seq else rig.js("return window.lffConsole.find('m', arguments[0])", q)
        _, msg = by_seq[q]
        for field, attr in (("f_h", "f_h"), ("alpha", "alpha"), ("x_m", "position"), ("u", "force_command"),
                            ("gamma", "gamma"), ("w_m", "e_obs_channel"), ("beta", "beta")):
            assert sample[field] == float(getattr(msg, attr)[0]), (q, field)
        assert sample["state"] == 2.0  # active
    # the last drawn column of F_h holds that very sample (min/max per pixel column)
    assert got["lo"] <= latest["f_h"] <= got["hi"], got
    # every sample in between reached the page: no gaps in the ring's seq
    window = rig.js("const r = []; for (let s = arguments[0]; s <= arguments[1]; s++) {"
                    " const x = window.lffConsole.find('m', s); r.push(x ? x.seq : null); } return r;",
                    int(first["seq"]), seq)
    assert window == list(range(int(first["seq"]), seq + 1)), [i for i, x in enumerate(window) if x is None][:20]
    assert _browser_errors(rig.driver) == []


def test_screenshot_of_the_running_page(rig: Rig, tmp_path: Path) -> None:
    time.sleep(2.0)
    path = Path(os.environ.get("LFF_CONSOLE_SCREENSHOT") or tmp_path / "console.png")
    assert rig.driver.save_screenshot(str(path))
    assert path.stat().st_size > 20_000
    perf = rig.js("return window.lffConsole.perf()")
    assert perf["frames"] > 30 and perf["dropped"] == 0
    # the prominent channel controls show the node's values (the channel has uninitialised parameters too)
    from selenium.webdriver.common.by import By

    for name in ("forward.delay_s", "backward.delay_s"):
        field = rig.row("key-params", "/channel", name).find_element(By.CSS_SELECTOR, ".pfield")
        assert float(field.get_attribute("value")) == 0.015, name


def test_alpha_max_slider_sets_the_node_parameter(rig: Rig) -> None:
    from selenium.webdriver.common.by import By

    row = rig.row("key-params", "/master_controller", "gain.alpha_max")
    slider = row.find_element(By.CSS_SELECTOR, ".pslider")
    assert slider.get_attribute("min") == "0" and slider.get_attribute("max") == "10"
    rig.js("arguments[0].value = '1.2'; arguments[0].dispatchEvent(new Event('input'));"
           "arguments[0].dispatchEvent(new Event('change'));", slider)
    msg = until(lambda: (m := row.find_element(By.CSS_SELECTOR, ".pmsg").text) != "setting ..." and m, 20.0)
    assert msg == "set to 1.2", msg
    assert "1.2" in param_value("/master_controller", "gain.alpha_max")
    # the node's diagnostics follow: alpha in free motion = alpha_max / (1 + exp(-k F_e0)) ~ alpha_max
    assert until(lambda: abs(float(rig.probe.last.alpha[0]) - 1.2) < 0.01, 10.0), rig.probe.last.alpha
    # a change made elsewhere appears on the page (/parameter_events)
    assert lff_param("set", "/master_controller", "gain.alpha_max", "1.4").returncode == 0
    field = row.find_element(By.CSS_SELECTOR, ".pfield")
    assert until(lambda: field.get_attribute("value") == "1.4", 10.0), field.get_attribute("value")
    assert until(lambda: slider.get_attribute("value") == "1.4", 5.0)


def test_bad_values_show_the_reason_and_leave_the_node_unchanged(rig: Rig) -> None:
    from selenium.webdriver.common.by import By

    before = param_value("/master_controller", "gain.alpha_max")
    msg = rig.set_field("key-params", "/master_controller", "gain.alpha_max", "25")
    assert msg and "out of range [0, 10]" in msg, msg
    field = rig.row("key-params", "/master_controller", "gain.alpha_max").find_element(By.CSS_SELECTOR, ".pfield")
    assert float(field.get_attribute("value")) == 1.4  # snapped back
    msg = rig.set_field("key-params", "/master_controller", "gain.alpha_max", "lots")
    assert msg and "'lots' is not a number" in msg, msg
    assert param_value("/master_controller", "gain.alpha_max") == before
    # inconsistent with another parameter: the node refuses and its reason is shown
    rig.js("document.querySelector('#params details[data-node=\"/master_controller\"]').open = true")
    msg = rig.set_field("params", "/master_controller", "ft.max_abs", "50")
    assert msg and "refused" in msg and "ft.saturation" in msg, msg
    field = rig.row("params", "/master_controller", "ft.max_abs").find_element(By.CSS_SELECTOR, ".pfield")
    assert float(field.get_attribute("value")) == 1000.0
    assert "1000.0" in param_value("/master_controller", "ft.max_abs")
    # read-only parameters are shown disabled
    ro = rig.row("params", "/master_controller", "n_dof").find_element(By.CSS_SELECTOR, "input")
    assert not ro.is_enabled()


def test_malformed_websocket_messages_get_an_error_and_change_nothing(rig: Rig) -> None:
    import asyncio

    import aiohttp

    dump_before = lff_param("dump", "/master_controller").stdout
    bad = [
        "{not json",
        '{"op": "set_param", "id": 1, "node": "/nobody", "name": "gain.k", "value": 1}',
        '{"op": "set_param", "id": 2, "node": "/master_controller", "name": "gain.nothing", "value": 1}',
        '{"op": "set_param", "id": 3, "node": "/master_controller", "name": "gain.k", "value": "1; rm -rf /"}',
        '{"op": "set_param", "id": 4, "node": "/master_controller", "name": "gain.k", "value": -2}',
        '{"op": "set_param", "id": 5, "node": "/master_controller", "name": "n_dof", "value": 6}',
        '{"op": "set_param", "id": 6, "node": "/master_controller", "name": "passivity.method", "value": "magic"}',
        '{"op": "estop", "id": 7, "force": true}',
    ]

    async def talk() -> list[dict]:
        out: list[dict] = []
        async with aiohttp.ClientSession() as s, s.ws_connect(f"http://127.0.0.1:{rig.port}/ws") as ws:
            for text in bad:
                await ws.send_str(text)
            deadline = time.monotonic() + 15.0
            while len(out) < len(bad) and time.monotonic() < deadline:
                msg = await ws.receive(timeout=5.0)
                if msg.type == aiohttp.WSMsgType.TEXT:
                    m = json.loads(msg.data)
                    if m["type"] in ("error", "result"):
                        out.append(m)
        return out

    answers = asyncio.run(talk())
    assert len(answers) == len(bad), answers
    assert all(a["type"] == "error" or a["ok"] is False for a in answers), answers
    text = " | ".join(a["message"] for a in answers)
    for expected in ("not JSON", "unknown node '/nobody'", "no parameter 'gain.nothing'", "not a number",
                     "out of range", "read-only", "not one of", "unknown field(s) force"):
        assert expected in text, (expected, text)
    assert lff_param("dump", "/master_controller").stdout == dump_before
    assert rig.probe.last.state == "active"


def test_estop_zeroes_the_command_and_reset_brings_it_back(rig: Rig) -> None:
    from selenium.webdriver.common.by import By

    fade = float(param_value("/master_controller", "safety.estop_fade_time_s").split()[-1])
    t_click = time.monotonic()
    rig.driver.find_element(By.ID, "btn-estop").click()
    assert until(lambda: rig.probe.last.state == "estop", 5.0), rig.probe.last.state
    # the page shows estop from MasterState (never from the click)
    assert until(lambda: rig.js("return document.getElementById('master-state').dataset.state") == "estop", 5.0)
    assert rig.js("return document.getElementById('estop-state').dataset.estop") == "1"
    time.sleep(0.5)
    msgs = sorted((m for _, m in rig.probe.by_seq.values() if _ >= t_click), key=lambda m: m.seq)
    first = next(m for m in msgs if m.state == "estop")
    t_first = first.header.stamp.sec + first.header.stamp.nanosec * 1e-9
    after = [m for m in msgs if m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 > t_first + fade + 0.002]
    assert after and all(m.force_command[0] == 0.0 for m in after), [m.force_command[0] for m in after[:20]]
    assert rig.js("return window.lffConsole.latest('m').u") == 0.0
    rig.driver.find_element(By.ID, "btn-reset").click()
    assert until(lambda: rig.probe.last.state == "active", 10.0), rig.probe.last.state
    assert until(lambda: rig.js("return document.getElementById('master-state').dataset.state") == "active", 5.0)
    assert rig.js("return document.getElementById('estop-state').dataset.estop") == "0"
    assert until(lambda: abs(rig.probe.last.force_command[0]) > 0.0, 5.0)


def test_killing_the_graph_shows_the_stale_overlay(rig: Rig) -> None:
    from selenium.webdriver.common.by import By

    overlay = rig.driver.find_element(By.ID, "overlay")
    assert not overlay.is_displayed()
    _stop(rig.graph, signal.SIGKILL)
    t0 = time.monotonic()
    assert until(lambda: overlay.is_displayed(), 5.0), "no overlay after the graph died"
    took = time.monotonic() - t0
    assert took < 1.5, took
    assert overlay.get_attribute("data-reason") == "graph"
    assert "no samples from the graph" in rig.driver.find_element(By.ID, "overlay-text").text


def test_bringup_console_flag_serves_the_console_beside_the_graph(tmp_path: Path) -> None:
    port = _free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "lff_bringup.bringup", "--duration", "6", "--no-metrics", "--quiet",
         "--summary", str(tmp_path / "summary.json"), "--console", str(port)],
        env=_env(), cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        def health():
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/health", timeout=2) as r:
                return json.loads(r.read())

        got = until(lambda: (h := health()) and h["mode"] == "live" and h, 60.0, step=0.2)
        assert got, "console did not come up"
        out, _ = proc.communicate(timeout=90)
        assert proc.returncode == 0, out
        assert "lff-console started" in out
        with pytest.raises(OSError):  # stopped with the graph
            health()
    finally:
        _stop(proc)
