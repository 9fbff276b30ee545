"""``lff-bringup --mode hardware --check``: the bring-up check against the live drivers, before the loop
closes (issue 14, docs/hardware.md).

Steps, in order; each prints ``PASS`` or ``FAIL`` with what it measured, and the first failure ends the
check (exit 3) saying which step and why, so nothing later (a test force, the loop) runs on a setup that
failed an earlier step:

1. ``inputs``: every driver input of the started sides (in its declared type, ``types.*``) has a publisher
   of that type and arrives at >= 90 % of the expected rate (``--input-rate``, default the consuming
   node's ``rate_hz``) over ``--check-window`` seconds; undecodable samples fail it.
2. ``frames/stamps``: every sample of a type with a header is in the configured frame, its stamps never
   go backwards, and their median age (arrival on this machine's clock minus stamp) is within the node's
   ``safety.max_age_s`` (p99 and max reported); types without a header are reported as checked by arrival
   time only.
3. ``ft bias``: asks the operator to let go of the handle, waits ``--settle`` s, and measures the mean
   handle force (and, slave side, the robot's F_e out of contact): |mean| <= ``--bias-max`` N per axis.
4. ``sign``: asks for a push of the handle along +x and waits up to ``--push-timeout`` s for a force of
   more than ``--push-force`` N along x; passes when F_h x and V_m x agree in sign while it lasts (and
   the measured position, if declared, moves along +x).
5. ``command path`` (only with ``--consent-test-force``; without it the step fails: the loop must not
   close on an untested command path): once the device is at rest (|V_m x| < 5 mm/s for 0.5 s, within
   ``--push-timeout``), a test force of ``--test-force`` N (<= 5 N, <= limits.force) along +x, ramped in and
   out with a raised cosine over 0.3 s each and held 0.6 s, published by the check on the command topic in
   its declared type, then an exact zero; passes when the device moves along +x.
6. ``e-stop / watchdog``: per started side, one after the other, the real ``master_controller`` (or
   ``slave``) node, built here with its F/T input (the robot's wrench) relayed by the check: the latched
   ``/lff/estop`` must make the command the driver receives safe (an exact zero force; a pose command
   within 0.1 mm of the robot's last measured position) within ``safety.estop_fade_time_s`` (+ one tick +
   ``--check-latency``), and the relay going silent within ``safety.input_timeout_s + safety.fade_time_s``
   (+ the same); the e-stop is reset and the node stopped (its command faded) before the check ends.

Steps 4 and 5 act on the master side (the operator's device) only.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from . import graph as G
from .hwcheck import HardwareInput, hardware_inputs, hardware_outputs
from .plan import EXIT_OK, EXIT_STARTUP, Plan, log

__all__ = ["CheckResult", "CheckFailed", "BringupCheck", "run_check", "MAX_TEST_FORCE_N", "STEPS"]

MAX_TEST_FORCE_N = 5.0
STEPS = ("inputs", "frames/stamps", "ft bias", "sign", "command path", "e-stop / watchdog")
RATE_FRACTION = 0.9
RELAY_TOPIC = "/lff/check/ft_wrench"
RELAY_TOPIC_SLAVE = "/lff/check/robot_wrench"
# a pose command is 'safe' (zero spring force) within this of the robot's last measured position
POSE_HOLD_TOL_M = 1e-4
# the command path waits until the device is at rest: |V_m x| below this for REST_S
REST_VELOCITY = 0.005
REST_S = 0.5


@dataclass
class CheckResult:
    step: str
    passed: bool
    measured: str
    why: str = ""
    numbers: dict[str, Any] = field(default_factory=dict)

    def line(self) -> str:
        return (f"[check] {self.step:18s} {'PASS' if self.passed else 'FAIL'}  {self.measured}"
                + (f"  -- {self.why}" if self.why else ""))


class CheckFailed(RuntimeError):
    """A check step failed (the result says which and why)."""

    def __init__(self, result: CheckResult) -> None:
        super().__init__(f"{result.step}: {result.why or result.measured}")
        self.result = result


@dataclass
class _Stream:
    """Raw samples of one driver input (arrival time on this machine's clock, bytes)."""

    hw: HardwareInput
    topic: str
    samples: list[tuple[float, bytes]] = field(default_factory=list)
    recording: bool = True

    def __call__(self, data: bytes) -> None:
        if self.recording:
            self.samples.append((time.time(), data))

    def since(self, t0: float) -> list[tuple[float, bytes]]:
        return [s for s in self.samples if s[0] >= t0]


class BringupCheck:
    """The check's steps on one node (``node``, spun by ``spin(seconds)``) in ``plan``'s context."""

    def __init__(self, plan: Plan, node: Any, spin: Callable[[float], None], context: Any, executor: Any,
                 out: Any = sys.stdout) -> None:
        from lff_common.msg_convert import driver_input_parser, message_class
        from lff_common.qos import CONTROL_SUB_QOS

        self.plan, self.node, self.spin, self.context, self.out = plan, node, spin, context, out
        self._executor = executor
        self.a = plan.args
        self._step = STEPS[0]
        self.results: list[CheckResult] = []
        sides = {n.side for n in plan.nodes}
        self.inputs = [hw for hw in hardware_inputs(plan.values) if hw.side in sides]
        self.streams: dict[str, _Stream] = {}
        self._parsers: dict[str, Any] = {}
        for hw in self.inputs:
            topic = node.resolve_topic_name(hw.topic)
            st = _Stream(hw, topic)
            self.streams[hw.topic] = st
            self._parsers[hw.topic] = driver_input_parser(hw.key)
            node.create_subscription(message_class(hw.key), topic, st, CONTROL_SUB_QOS, raw=True)
        self.master = "master" in sides

    # ------------------------------------------------------------------ helpers
    def _decode(self, hw_topic: str, samples: list[tuple[float, bytes]], n: int) -> list[tuple[float, Any, Any, tuple]]:
        """(arrival, stamp, frame, values) of the decodable samples; raises CheckFailed on bad bytes."""
        from lff_common.driver_msgs import MalformedMessage

        parse = self._parsers[hw_topic]
        out = []
        bad = 0
        for t, data in samples:
            try:
                stamp, frame, values = parse(data, n)
            except MalformedMessage:
                bad += 1
                continue
            out.append((t, stamp, frame, values))
        if bad:
            self._record(CheckResult(self._step, False, f"{self.streams[hw_topic].topic}: {bad} of {len(samples)} "
                                     "samples undecodable", f"the driver's messages are not {self.streams[hw_topic].hw.key}"))
        return out

    def _n(self, hw: HardwareInput) -> int:
        return int(self.plan.values[hw.rate_node]["n_dof"])

    def _spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.spin(min(0.05, max(0.0, deadline - time.monotonic())))

    def _record(self, result: CheckResult) -> CheckResult:
        self.results.append(result)
        print(result.line(), file=self.out, flush=True)
        if not result.passed:
            raise CheckFailed(result)
        return result

    def _stream(self, topic: str) -> _Stream | None:
        return self.streams.get(topic)

    # ------------------------------------------------------------------ steps
    def step_inputs(self) -> None:
        window = float(self.a.check_window)
        deadline = time.monotonic() + self.a.input_timeout
        missing = list(self.inputs)
        while missing and time.monotonic() < deadline:
            missing = [hw for hw in missing if self.node.count_publishers(self.streams[hw.topic].topic) == 0]
            self.spin(0.05)
        if missing:
            hw = missing[0]
            self._record(CheckResult("inputs", False, f"{self.streams[hw.topic].topic}: no publisher",
                                     f"{hw.what} ({hw.key}) missing: no driver publishes it within "
                                     f"{self.a.input_timeout:g} s"))
        for hw in self.inputs:
            topic = self.streams[hw.topic].topic
            types = {t for name, ts in self.node.get_topic_names_and_types() if name == topic for t in ts}
            if types and hw.type_name not in types:
                self._record(CheckResult("inputs", False, f"{topic}: type {', '.join(sorted(types))}",
                                         f"{hw.what}: expected {hw.type_name} (types parameter of {hw.rate_node})"))
        self._spin_for(0.2)  # (samples of the first matching period are not counted)
        t0 = time.time()
        self._spin_for(window)
        t1 = time.time()
        parts, numbers = [], {}
        worst: tuple[float, HardwareInput, float, float] | None = None
        for hw in self.inputs:
            st = self.streams[hw.topic]
            got = [s for s in st.samples if t0 <= s[0] <= t1]
            self._decode(hw.topic, got, self._n(hw))
            expected = float(self.a.input_rate or self.plan.values[hw.rate_node]["rate_hz"])
            rate = len(got) / (t1 - t0)
            numbers[st.topic] = {"rate_hz": rate, "expected_hz": expected, "type": hw.key}
            parts.append(f"{st.topic} {hw.key} {rate:.0f} Hz")
            frac = rate / expected
            if worst is None or frac < worst[0]:
                worst = (frac, hw, rate, expected)
        assert worst is not None
        frac, hw, rate, expected = worst
        ok = frac >= RATE_FRACTION
        self._record(CheckResult("inputs", ok, "; ".join(parts) + f" (>= {RATE_FRACTION * expected:.0f} Hz)",
                                 "" if ok else f"{hw.what} arrives at {rate:.0f} Hz, {100 * frac:.0f} % of {expected:.0f} Hz "
                                 f"(silent or slow driver)", numbers))

    def step_frames(self) -> None:
        parts, numbers = [], {}
        for hw in self.inputs:
            st = self.streams[hw.topic]
            got = self._decode(hw.topic, st.samples[-int(2 * self.a.check_window * 1000):], self._n(hw))
            if hw.frame_param is None:
                parts.append(f"{st.topic}: no header ({hw.key}): arrival time")
                numbers[st.topic] = {"header": False}
                continue
            node, param = hw.frame_param
            expected = str(self.plan.values[node][param])
            frames = {f for _, _, f, _ in got}
            ages = np.array([t - stamp for t, stamp, _, _ in got]) if got else np.zeros(0)
            back = int(sum(1 for a, b in zip(got, got[1:]) if b[1] < a[1]))
            max_age = float(self.plan.values[node]["safety.max_age_s"])
            numbers[st.topic] = {"frames": sorted(frames), "expected_frame": expected,
                                 "age_ms_p50": float(np.median(ages) * 1e3) if ages.size else None,
                                 "age_ms_p99": float(np.percentile(np.abs(ages), 99) * 1e3) if ages.size else None,
                                 "age_ms_max": float(np.max(np.abs(ages)) * 1e3) if ages.size else None,
                                 "backwards": back}
            if expected and frames != {expected}:
                wrong = sorted(frames - {expected})
                self._record(CheckResult("frames/stamps", False, f"{st.topic}: frame {', '.join(map(repr, wrong))}",
                                         f"{hw.what} is stamped in frame {wrong[0]!r}, expected {expected!r} "
                                         f"({node}.{param})", numbers))
            # (the median: a stall of this process or the driver's delays a whole run of samples, a 200 ms
            # one ~10 % of the window, which moves the p99 but not the median; the node's own age check rejects
            # and counts those. Clocks out of sync or a stale driver move them all)
            if ages.size and max_age > 0.0 and abs(float(np.median(ages))) > max_age:
                self._record(CheckResult("frames/stamps", False, f"{st.topic}: stamp age p50 "
                                         f"{float(np.median(ages)) * 1e3:.1f} ms",
                                         f"{hw.what}: stamps beyond {node}.safety.max_age_s = {max_age * 1e3:.0f} ms "
                                         "(clocks not synchronised, or a stale driver)", numbers))
            if back:
                self._record(CheckResult("frames/stamps", False, f"{st.topic}: {back} stamps backwards",
                                         f"{hw.what}: stamps go backwards", numbers))
            parts.append(f"{st.topic}: frame {expected!r}, age p50 {numbers[st.topic]['age_ms_p50']:.2f} ms "
                         f"p99 {numbers[st.topic]['age_ms_p99']:.2f} ms max {numbers[st.topic]['age_ms_max']:.2f} ms")
        self._record(CheckResult("frames/stamps", True, "; ".join(parts), "", numbers))

    def _force_stream(self, side: str) -> _Stream | None:
        return self._stream(G.T_FT if side == "master" else G.T_SLAVE_WRENCH)

    def step_bias(self) -> None:
        log("check: LET GO of the handle (hands off) and keep the slave robot out of contact; measuring the "
            f"F/T bias in {self.a.settle:g} s")
        self._spin_for(float(self.a.settle))
        t0 = time.time()
        self._spin_for(float(self.a.check_window))
        parts, numbers = [], {}
        for side in ("master", "slave"):
            st = self._force_stream(side)
            if st is None:
                continue
            got = self._decode(st.hw.topic, st.since(t0), self._n(st.hw))
            if not got:
                self._record(CheckResult("ft bias", False, f"{st.topic}: no samples", f"{st.hw.what} went silent"))
            f = np.array([v for *_, v in got])
            mean, std = f.mean(axis=0), f.std(axis=0)
            numbers[st.topic] = {"mean_N": mean.tolist(), "std_N": std.tolist()}
            parts.append(f"{st.topic} mean {np.array2string(mean, precision=3)} N, std {np.array2string(std, precision=3)} N")
            worst = float(np.max(np.abs(mean)))
            if worst > self.a.bias_max:
                self._record(CheckResult("ft bias", False, parts[-1],
                                         f"{st.hw.what}: bias {worst:.2f} N with hands off exceeds {self.a.bias_max:g} N "
                                         "(tare the sensor, or something touches it)", numbers))
        self._record(CheckResult("ft bias", True, "; ".join(parts), "", numbers))

    def step_sign(self) -> None:
        ft, tw = self._stream(G.T_FT), self._stream(G.T_TWIST)
        if ft is None or tw is None:
            self._record(CheckResult("sign", True, "master side not started: not checked"))
            return
        pos = self._stream(G.T_POSITION)
        log(f"check: PUSH the handle along +x (more than {self.a.push_force:g} N), within {self.a.push_timeout:g} s")
        t0 = time.time()
        deadline = time.monotonic() + float(self.a.push_timeout)
        n = self._n(ft.hw)
        seen = None
        strong: list[float] = []
        start = len(ft.samples)  # (only the samples not looked at yet are decoded)
        while time.monotonic() < deadline and seen is None:
            self._spin_for(0.1)
            end = len(ft.samples)
            got = self._decode(ft.hw.topic, [x for x in ft.samples[start:end] if x[0] >= t0], n)
            start = end
            strong += [t for t, _, _, v in got if abs(v[0]) > self.a.push_force]
            if len(strong) >= 20:
                seen = strong[0]
        if seen is None:
            got = self._decode(ft.hw.topic, ft.since(t0), n)
            peak = max((abs(v[0]) for *_, v in got), default=0.0)
            self._record(CheckResult("sign", False, f"peak |F_h x| {peak:.2f} N",
                                     f"no push seen within {self.a.push_timeout:g} s (|F_h x| never above "
                                     f"{self.a.push_force:g} N)"))
        self._spin_for(0.5)  # the push goes on
        t_end = time.time()
        f = [(t, v[0]) for t, _, _, v in self._decode(ft.hw.topic, ft.since(seen - 0.05), n) if t <= t_end]
        v = [(t, val[0]) for t, _, _, val in self._decode(tw.hw.topic, tw.since(seen - 0.05), n) if t <= t_end]
        ft_arr, v_arr = np.array(f), np.array(v)
        during = np.abs(ft_arr[:, 1]) > self.a.push_force
        f_mean = float(ft_arr[during, 1].mean())
        v_at = np.interp(ft_arr[during, 0], v_arr[:, 0], v_arr[:, 1])
        v_mean = float(v_at.mean())
        numbers = {"f_h_x_N": f_mean, "v_m_x_m_s": v_mean}
        measured = f"F_h x {f_mean:+.2f} N, V_m x {v_mean:+.4f} m/s"
        if pos is not None:
            p = [(t, val[0]) for t, _, _, val in self._decode(pos.hw.topic, pos.since(seen - 0.05), n) if t <= t_end]
            dx = p[-1][1] - p[0][1] if len(p) > 1 else 0.0
            numbers["dx_m"] = dx
            measured += f", position {dx * 1e3:+.1f} mm"
        if abs(v_mean) < 1e-3:
            self._record(CheckResult("sign", False, measured, "the device did not move under the push (twist zero)", numbers))
        if f_mean < 0.0 < v_mean:
            self._record(CheckResult("sign", False, measured, "inverted sign: the handle force reads -x while the device "
                                     "moves +x (F/T axis or twist sign wired inverted)", numbers))
        if v_mean < 0.0:
            self._record(CheckResult("sign", False, measured, "the device moved -x under a push along +x "
                                     "(twist sign inverted, or pushed the wrong way)", numbers))
        if "dx_m" in numbers and numbers["dx_m"] * v_mean <= 0.0:
            self._record(CheckResult("sign", False, measured, "the measured position does not move with the twist "
                                     "(position sign or axis inverted)", numbers))
        self._record(CheckResult("sign", True, measured, "", numbers))

    def step_command_path(self) -> None:
        if not self.master:
            self._record(CheckResult("command path", True, "master side not started: not checked"))
            return
        if not self.a.consent_test_force:
            self._record(CheckResult("command path", False, "not run",
                                     "needs the operator's consent for a test force: --consent-test-force"))
        from lff_common.driver_msgs import command_encoder
        from lff_common.msg_convert import message_class
        from lff_common.qos import CONTROL_PUB_QOS

        out = next(o for o in hardware_outputs(self.plan.values) if o.side == "master")
        mv = self.plan.values["master_controller"]
        n = int(mv["n_dof"])
        amp = min(float(self.a.test_force), MAX_TEST_FORCE_N, float(mv["limits.force"]))
        enc = command_encoder(out.key, str(mv["command_frame_id"]), n)
        pub = self.node.create_publisher(message_class(out.key), out.topic, CONTROL_PUB_QOS)
        tw, pos = self._stream(G.T_TWIST), self._stream(G.T_POSITION)
        assert tw is not None
        log(f"check: hands off: the device will be pushed with {amp:g} N along +x for 1.2 s once it is at rest")
        if self._wait_rest(tw, n) is None:
            self._record(CheckResult("command path", False, "the device never came to rest",
                                     f"|V_m x| stayed above {REST_VELOCITY * 1e3:g} mm/s for {self.a.push_timeout:g} s "
                                     "(hands off the handle?)"))
        ramp, hold = 0.3, 0.6
        period = 1.0 / float(mv["rate_hz"])
        t0 = time.time()
        peak = 0.0
        start = time.monotonic()
        try:
            while True:
                s = time.monotonic() - start
                if s >= 2 * ramp + hold:
                    break
                if s < ramp:
                    u = amp * 0.5 * (1.0 - math.cos(math.pi * s / ramp))
                elif s < ramp + hold:
                    u = amp
                else:
                    u = amp * 0.5 * (1.0 + math.cos(math.pi * (s - ramp - hold) / ramp))
                u = min(max(u, 0.0), amp)  # bounded by construction; never above the amplitude
                peak = max(peak, u)
                vals = np.zeros(n)
                vals[0] = u
                sec, nsec = divmod(time.time_ns(), 1_000_000_000)
                pub.publish(enc.pack(sec, nsec, vals))
                self.spin(period)
        finally:
            zero = np.zeros(n)
            for _ in range(20):  # an exact zero, repeated (best effort: a lost sample must not leave the test force)
                sec, nsec = divmod(time.time_ns(), 1_000_000_000)
                pub.publish(enc.pack(sec, nsec, zero))
                self.spin(period)
            self.node.destroy_publisher(pub)
        t1 = time.time()
        v = np.array([val[0] for t, _, _, val in self._decode(tw.hw.topic, tw.since(t0), n) if t <= t1])
        dx = float(v.mean()) * (t1 - t0) if v.size else 0.0  # the displacement over the test force
        numbers = {"test_force_N": peak, "v_mean_m_s": float(v.mean()) if v.size else 0.0, "dx_twist_m": dx}
        measured = f"test force {peak:.2f} N (<= {amp:g} N) -> device {dx * 1e3:+.2f} mm"
        if pos is not None:
            p = [val[0] for t, _, _, val in self._decode(pos.hw.topic, pos.since(t0), n) if t <= t1]
            if len(p) > 1:  # the largest excursion from where the test force started
                lo, hi = min(p) - p[0], max(p) - p[0]
                numbers["dx_position_m"] = hi if abs(hi) >= abs(lo) else lo
                measured += f" (position {numbers['dx_position_m'] * 1e3:+.2f} mm)"
        if abs(dx) < 2e-4:
            self._record(CheckResult("command path", False, measured, "the device did not move under the test force: "
                                     f"nothing applies {out.topic} ({out.key}), or the device is held", numbers))
        if dx < 0.0:
            self._record(CheckResult("command path", False, measured, "the device moved -x under a +x test force "
                                     "(command sign inverted)", numbers))
        self._record(CheckResult("command path", True, measured, "", numbers))

    def step_estop_watchdog(self) -> None:
        sides = [side for side in ("master", "slave") if side in {n.side for n in self.plan.nodes}]
        if not sides:
            self._record(CheckResult("e-stop / watchdog", True, "no controller side started: not checked"))
            return
        parts, numbers = [], {}
        for side in sides:  # one node at a time (the e-stop topic is shared)
            measured, nums = self._estop_watchdog(side)
            parts.append(measured)
            numbers[side] = nums
        self._record(CheckResult("e-stop / watchdog", True, "; ".join(parts), "", numbers))

    def _estop_watchdog(self, side: str) -> tuple[str, dict[str, Any]]:
        """Build the side's controller node with its F/T input relayed by the check, then measure the
        e-stop and the watchdog (relay silent) from the trigger to the command the driver receives being
        'safe': an exact zero force, or for a pose command the robot's last measured position."""
        from std_msgs.msg import Bool

        from lff_common.driver_msgs import input_decoder
        from lff_common.msg_convert import message_class
        from lff_common.qos import CONTROL_PUB_QOS, CONTROL_SUB_QOS, LATCHED_QOS

        node_name = "master_controller" if side == "master" else "slave"
        v = self.plan.values[node_name]
        n = int(v["n_dof"])
        out = next(o for o in hardware_outputs(self.plan.values) if o.side == side)
        pose = out.key == "PoseStamped"
        decode = input_decoder(out.key)
        cmds: list[tuple[float, float]] = []

        def on_cmd(data: bytes) -> None:
            cmds.append((time.time(), float(decode(data, n)[2][0])))

        sub = self.node.create_subscription(message_class(out.key), self.node.resolve_topic_name(out.topic), on_cmd,
                                            CONTROL_SUB_QOS, raw=True)
        ft = self.streams[G.T_FT if side == "master" else G.T_SLAVE_WRENCH]
        relay_topic = RELAY_TOPIC if side == "master" else RELAY_TOPIC_SLAVE
        relay = self.node.create_publisher(message_class(ft.hw.key), relay_topic, CONTROL_PUB_QOS)
        relaying = {"on": True, "last": 0.0, "closed": False}

        def forward(data: bytes) -> None:
            # (a destroyed subscription's callback can still run once: rclpy defers the destruction of a
            # handle the executor holds; the relay publisher is gone by then)
            if relaying["closed"]:
                return
            ft.samples.append((time.time(), data))
            if relaying["on"]:
                relay.publish(data)
                relaying["last"] = time.time()

        relay_sub = self.node.create_subscription(message_class(ft.hw.key), ft.topic, forward, CONTROL_SUB_QOS, raw=True)
        ft.recording = False
        estop_pub = self.node.create_publisher(Bool, "/lff/estop", LATCHED_QOS)
        pos = self._stream(G.T_SLAVE_POSITION)

        def safe(u: float) -> bool:
            if not pose:
                return u == 0.0
            assert pos is not None and pos.samples  # (command pose requires the robot's PoseStamped)
            x = self._decode(pos.hw.topic, pos.samples[-1:], n)[0][3][0]
            return abs(u - x) < POSE_HOLD_TOL_M

        what = ("device force" if side == "master" else "robot pose" if pose else "robot force")
        latency = float(self.a.check_latency)
        dt = 1.0 / float(v["rate_hz"])
        ctl = None
        nums: dict[str, Any] = {}
        try:
            ctl = self._build(node_name, ft.hw.topic, relay_topic)
            deadline = time.monotonic() + 10.0
            while ctl.state not in ("ready", "active") and time.monotonic() < deadline:
                self.spin(0.02)
            if ctl.state not in ("ready", "active"):
                self._record(CheckResult("e-stop / watchdog", False, f"{node_name} {ctl.state}",
                                         f"the {node_name} never got its inputs: {ctl.stats()['fault_reason']}"))
            self._spin_for(0.3)
            u_before = cmds[-1][1] if cmds else math.nan
            t_e = time.time()
            estop_pub.publish(Bool(data=True))
            at = self._wait_safe(cmds, t_e, 1.0, lambda: ctl.state == "estop", safe)
            bound_e = float(v["safety.estop_fade_time_s"]) + dt + latency
            nums["estop_ms"] = None if at is None else (at - t_e) * 1e3
            nums["estop_bound_ms"] = bound_e * 1e3
            if at is None or at - t_e > bound_e:
                self._record(CheckResult("e-stop / watchdog", False, f"{what} command after the e-stop: "
                                         + ("never safe" if at is None else f"safe after {(at - t_e) * 1e3:.1f} ms"),
                                         f"the e-stop did not bring the {node_name}'s command to "
                                         f"{'the measured pose' if pose else 'zero'} within {bound_e * 1e3:.0f} ms", nums))
            estop_pub.publish(Bool(data=False))
            self._spin_for(0.1)
            _ok, why = ctl.estop.reset()
            deadline = time.monotonic() + 3.0
            while ctl.state == "estop" and time.monotonic() < deadline:
                self.spin(0.02)
            if ctl.state == "estop":
                self._record(CheckResult("e-stop / watchdog", False, f"{node_name}: e-stop latched",
                                         f"reset refused: {why}", nums))
            self._spin_for(0.3)
            u_before_w = cmds[-1][1] if cmds else math.nan
            relaying["on"] = False
            t_w = relaying["last"]
            at = self._wait_safe(cmds, t_w, 1.0, lambda: ctl.state == "fault", safe)
            bound_w = float(v["safety.input_timeout_s"]) + float(v["safety.fade_time_s"]) + dt + latency
            nums["watchdog_ms"] = None if at is None else (at - t_w) * 1e3
            nums["watchdog_bound_ms"] = bound_w * 1e3
            relaying["on"] = True
            unit = "m" if pose else "N"
            measured = (f"{what}: e-stop {u_before:+.3f} {unit} -> {'hold' if pose else '0'} in {nums['estop_ms']:.1f} ms "
                        f"(bound {bound_e * 1e3:.0f} ms), watchdog {u_before_w:+.3f} {unit} -> {'hold' if pose else '0'} in "
                        + ("never" if at is None else f"{nums['watchdog_ms']:.1f} ms") + f" (bound {bound_w * 1e3:.0f} ms)")
            if at is None or at - t_w > bound_w:
                self._record(CheckResult("e-stop / watchdog", False, measured,
                                         f"a silent {ft.hw.what} did not make the {node_name}'s command safe within "
                                         f"{bound_w * 1e3:.0f} ms", nums))
            return measured, nums
        finally:
            relaying["on"] = True  # the controller keeps its input while it fades out ...
            if ctl is not None:
                from lff_common.node_support import stop_while_ticking

                stop_while_ticking([ctl], self.spin, "end of the bring-up check")
                self._executor.remove_node(ctl)
                ctl.destroy_node()
            relaying["closed"] = True  # ... and nothing is relayed once it is gone
            self.node.destroy_subscription(relay_sub)
            self.node.destroy_subscription(sub)
            self.node.destroy_publisher(relay)
            self.node.destroy_publisher(estop_pub)
            ft.recording = True

    def _wait_rest(self, tw: _Stream, n: int) -> float | None:
        """Wait (at most ``--push-timeout``) until |V_m x| < REST_VELOCITY for REST_S; the time, or None."""
        deadline = time.monotonic() + float(self.a.push_timeout)
        while time.monotonic() < deadline:
            self._spin_for(0.1)
            now = time.time()
            recent = [abs(val[0]) for t, _, _, val in self._decode(tw.hw.topic, tw.since(now - REST_S), n)]
            if len(recent) > 10 and max(recent) < REST_VELOCITY:
                return now
        return None

    def _wait_safe(self, cmds: list[tuple[float, float]], t0: float, timeout_s: float, state_ok: Callable[[], bool],
                   safe: Callable[[float], bool]) -> float | None:
        """The time the command became safe for good after ``t0``: the arrival of the first safe command,
        sent once the node was seen in its safe state (``state_ok()``, polled every 5 ms: a command that was
        already zero counts from the state change, not from before it), after which every one is safe.
        None: not within ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        t_state = None
        while time.monotonic() < deadline:
            self.spin(0.005)
            if t_state is None and state_ok():
                t_state = time.time()
            if t_state is not None:
                later = [(t, u) for t, u in cmds if t >= t_state]
                for i, (t, u) in enumerate(later):
                    if safe(u) and all(safe(w) for _, w in later[i:]):
                        return t
        return None

    def _build(self, node_name: str, relayed: str, relay_topic: str) -> Any:
        """The real controller node of ``node_name`` in the check's context, its ``relayed`` input remapped
        onto the check's relay."""
        spec = G.NODES[node_name]
        cls = G.load_class(spec)
        params = G.ros_parameters(spec.key, self.plan.values[spec.key])
        node = cls(node_name=node_name, context=self.context, parameter_overrides=params,
                   cli_args=["--ros-args", "-r", f"{relayed}:={relay_topic}"])
        self._executor.add_node(node)
        return node

    # ------------------------------------------------------------------ all
    def run(self) -> list[CheckResult]:
        steps = (self.step_inputs, self.step_frames, self.step_bias, self.step_sign, self.step_command_path,
                 self.step_estop_watchdog)
        for name, step in zip(STEPS, steps):
            self._step = name
            step()
        return self.results


def run_check(plan: Plan, stop: Any, out: Any = sys.stdout) -> int:
    """The bring-up check in its own Context; returns EXIT_OK when every step passed, else EXIT_STARTUP
    (the failing step printed with why). Writes ``check.json`` next to the summary."""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions

    ctx = Context()
    args = ["lff-bringup", "--ros-args", *plan.ros_args] if plan.ros_args else None
    kwargs: dict[str, Any] = {"context": ctx, "args": args}
    if plan.domain_id is not None:
        kwargs["domain_id"] = int(plan.domain_id)
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO, **kwargs)
    executor = G.make_executor("events", ctx)
    import os

    node = Node(f"lff_bringup_check_{os.getpid()}", context=ctx, start_parameter_services=False)
    executor.add_node(node)

    def spin(timeout: float) -> None:
        if stop.is_set():
            raise KeyboardInterrupt
        from rclpy.task import Future

        executor.spin_until_future_complete(Future(), timeout_sec=max(timeout, 0.0))

    check = BringupCheck(plan, node, spin, ctx, executor, out)
    code = EXIT_OK
    print(f"[check] bring-up check of {', '.join(sorted({n.side for n in plan.nodes}))} "
          f"({len(check.inputs)} driver inputs)", file=out, flush=True)
    try:
        check.run()
        print("[check] all checks passed", file=out, flush=True)
    except CheckFailed as exc:
        print(f"[check] FAILED at step '{exc.result.step}': {exc.result.why or exc.result.measured}; "
              "refusing to go on", file=out, flush=True)
        code = EXIT_STARTUP
    except KeyboardInterrupt:
        print("[check] interrupted; refusing to go on", file=out, flush=True)
        code = EXIT_STARTUP
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    path = plan.summary_path.with_name("check.json")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({"passed": code == EXIT_OK, "steps": [asdict(r) for r in check.results]},
                                   indent=2, default=str) + "\n")
        log(f"check results written to {path}")
    except OSError as exc:
        log(f"cannot write {path}: {exc}")
    return code
