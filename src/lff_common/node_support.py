"""Pieces shared by the 1 kHz control nodes (master controller, master device sim, slave): the common
node setup (:class:`ControlNode`), the parse -> validate -> feed subscription callbacks
(:func:`sample_callback`, :func:`energy_callback`), tick-period statistics, the in-memory trace ring
buffer, the e-stop interface and the ``main()`` spin loop.

Nothing here creates an executor or a context except :func:`run_node`, which is what each node module's
``main()`` calls when the node runs alone in its own process. The module imports no rclpy at import time
(:class:`ControlNode` is a mixin placed before ``rclpy.node.Node`` in the node classes' bases).

The callbacks are closures built once per subscription with everything they touch bound to locals
(validator methods, the supervisor's ``feed``, the clock functions): per sample they cost what the
hand-written methods cost (measured with timeit, docs/nodes.md), with no per-call allocation beyond the
accepted value's array.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .tick_clock import TickClock

__all__ = [
    "LATE_THRESHOLD_S", "TickStats", "Trace", "EstopInterface", "Throttle", "raw_publish", "set_publish_tap", "stop_while_ticking", "run_node",
    "ControlNode", "sample_callback", "energy_callback",
]

# A tick is "late" when its period exceeds 1.5 ms (at the nominal 1 kHz: half a period late).
LATE_THRESHOLD_S = 1.5e-3
_WINDOW = 1 << 17  # periods kept for the percentiles (~131 s at 1 kHz); counts cover the whole run


_PUBLISH_TAP: Any = None


def set_publish_tap(tap: Any) -> None:
    """Install (or with None remove) a tap for the publishers :func:`raw_publish` makes from now on:
    ``tap.wrap(publisher, publish)`` returns the function to call instead of ``publish`` (bringup's bag tap,
    :class:`lff_bringup.bag.tap.TapRing`, copies every published message into shared memory for the
    recorder process). The nodes know nothing of it; the composed bringup sets it before it builds them."""
    global _PUBLISH_TAP
    _PUBLISH_TAP = tap


def raw_publish(publisher: Any) -> Callable[[bytes], None]:
    """A function publishing serialized bytes on ``publisher``: the bound ``publish_raw`` of its rcl
    handle, without ``Publisher.publish``'s per-call type checks and handle context manager (~0.7 us of
    ~2.6 us per message; the composed graph publishes 20 messages per 1 ms tick). The nodes never destroy
    a publisher while a callback runs (the executor is shut down first); a call after the context was
    shut down raises RCLError like ``publish`` does. With a tap installed (:func:`set_publish_tap`) the
    function also hands the bytes to the tap, after publishing them."""
    fn = getattr(publisher.handle, "publish_raw", None)
    fn = fn if fn is not None else publisher.publish
    tap = _PUBLISH_TAP
    return fn if tap is None else tap.wrap(publisher, fn)


class Throttle:
    """True at most once per ``period_s`` (steady clock): the check of rclpy's ``throttle_duration_sec``
    for one call site, done before the message is formatted and before rclpy inspects the caller's frame
    (``inspect`` plus a ``stat`` of the source file on every call, throttled or not: tens of us, paid per
    rejected sample, i.e. most when a loaded machine delivers stale samples)."""

    def __init__(self, period_s: float = 1.0) -> None:
        self.period_s = period_s
        self._last = -math.inf

    def __call__(self) -> bool:
        now = time.monotonic()
        if now - self._last < self.period_s:
            return False
        self._last = now
        return True


class ControlNode:
    """Mixin of the 1 kHz nodes (``class MasterControllerNode(ControlNode, Node)``): the parameter snapshot
    (``ParamSnapshot`` of ``specs`` built by ``build``, changes reported to ``self._on_params_changed``),
    ``n_dof``/``rate_hz``/``dt``, the node clock (read as ``time.time`` without sim time), tick stats,
    the rejected-sample log throttle, the optional trace (:attr:`TRACE_FIELDS`) and the validators
    ``self._val`` (filled by the node). The subclass defines ``_on_params_changed`` and ``TRACE_FIELDS``."""

    TRACE_FIELDS: tuple[str, ...] = ()

    def __init__(self, node_name: str, specs: Any, build: Callable[..., Any], *, context: Any = None,
                 parameter_overrides: list[Any] | None = None, cli_args: list[str] | None = None,
                 **kwargs: Any) -> None:
        super().__init__(  # rclpy.node.Node
            node_name, context=context, parameter_overrides=parameter_overrides, cli_args=cli_args, **kwargs
        )
        from .ros_params import ParamSnapshot

        self._params = ParamSnapshot(self, specs, build, self._on_params_changed)  # type: ignore[arg-type]
        v = self._params.current.values
        self.n_dof = int(v["n_dof"])
        self.rate_hz = float(v["rate_hz"])
        self.dt = 1.0 / self.rate_hz
        self._val: dict[str, Any] = {}
        self._ros_clock = self.get_clock()  # type: ignore[attr-defined]
        # stamps and ages on the node clock; without sim time that is the system clock, read cheaply
        self._system_time = not bool(self.get_parameter("use_sim_time").value)  # type: ignore[attr-defined]
        # elapsed periods per tick: a call after skipped timer periods integrates the time that passed
        self._stats = TickStats(clock=TickClock(self.dt))
        self._reject_throttle = Throttle(1.0)
        self._trace: Trace | None = None

    def _on_params_changed(self, old: Any, new: Any, changed: list[str]) -> None:  # pragma: no cover
        raise NotImplementedError

    def _now_ns(self) -> int:
        return time.time_ns() if self._system_time else self._ros_clock.now().nanoseconds

    def _now_s(self) -> float:
        return self._now_ns() * 1e-9

    def now_s_function(self) -> Callable[[], float]:
        """The node clock in seconds as one cheap call (``time.time`` without sim time)."""
        if self._system_time:
            return time.time
        clock = self._ros_clock
        return lambda: clock.now().nanoseconds * 1e-9

    def _reject_log(self, key: str) -> None:
        if self._reject_throttle():  # at most one line a second (all inputs share it, as rclpy's throttle did)
            val = self._val[key]
            self.get_logger().warning(f"rejected {val.last_reason} (total {val.rejected})")  # type: ignore[attr-defined]

    def _log_transition(self, tr: Any) -> None:
        # one call site per severity (rclpy refuses a severity change at the same call site)
        if tr.state == "active":
            self.get_logger().info(f"state {tr.previous} -> {tr.state}: {tr.reason}")  # type: ignore[attr-defined]
        else:
            self.get_logger().warning(f"state {tr.previous} -> {tr.state}: {tr.reason}")  # type: ignore[attr-defined]

    def _log_params_changed(self, new: Any, changed: list[str], extra: str = "") -> None:
        self.get_logger().info("parameters changed, applied at the next tick: "  # type: ignore[attr-defined]
                               + ", ".join(f"{k}={new.values[k]!r}" for k in changed) + extra)

    def _steady_timer(self, callback: Callable[[], None]) -> Any:
        from rclpy.clock import Clock, ClockType

        return self.create_timer(self.dt, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))  # type: ignore[attr-defined]

    @property
    def rejected_samples(self) -> int:
        return sum(v.rejected for v in self._val.values())

    def enable_trace(self, max_samples: int) -> None:
        """Record the per-tick series of :attr:`TRACE_FIELDS` (axis 0; ``t`` on the node clock [s]) into a
        ring buffer of ``max_samples`` rows (the newest are kept)."""
        self._trace = Trace(self.TRACE_FIELDS, max_samples)

    def trace(self) -> dict[str, np.ndarray]:
        return {} if self._trace is None else self._trace.as_dict()

    def _rejection_stats(self) -> dict[str, Any]:
        return {
            "rejected_samples": self.rejected_samples,
            "rejected_by_input": {k: dict(v.reasons) for k, v in self._val.items() if v.rejected},
            "last_rejection": {k: v.last_reason for k, v in self._val.items() if v.last_reason},
        }


def sample_callback(node: Any, key: str, attr: str, parse: Callable[..., Any], *, stamped: bool = True,
                    feed: bool = True) -> Callable[[bytes], None]:
    """The raw-CDR subscription callback of one validated input of ``node`` (a :class:`ControlNode`):
    parse (``parse(data, n_dof)``: ``(stamp, frame, values)`` if ``stamped``, else ``values``), a
    malformed message rejected as ``malformed``, then ``node._val[key].check``; an accepted sample is
    stored as a new array in ``node.<attr>`` and feeds the watchdog ``key`` of ``node.supervisor``
    (steady clock); a rejected one is logged (throttled) and the last good value is held."""
    from .msg_convert import MalformedMessage

    val = node._val[key]
    check, reject = val.check, val.reject
    log = node._reject_log
    n = node.n_dof
    array = np.array
    monotonic = time.monotonic
    feed_fn = node.supervisor.feed if feed else None
    if stamped:
        now_s = node.now_s_function()

        def on_stamped(data: bytes) -> None:
            try:
                stamp, frame, f = parse(data, n)
            except MalformedMessage as exc:
                reject("malformed", str(exc))
                log(key)
                return
            if check(f, stamp_s=stamp, frame_id=frame, now_s=now_s()):
                setattr(node, attr, array(f))
                if feed_fn is not None:
                    feed_fn(key, monotonic())
            else:
                log(key)

        return on_stamped

    def on_unstamped(data: bytes) -> None:
        try:
            v = parse(data, n)
        except MalformedMessage as exc:
            reject("malformed", str(exc))
            log(key)
            return
        if check(v):
            setattr(node, attr, array(v))
            if feed_fn is not None:
                feed_fn(key, monotonic())
        else:
            log(key)

    return on_unstamped


def energy_callback(node: Any, key: str, seq_window: Any, plausible: Callable[..., Any],
                    accept: Callable[..., None], *, position_key: str | None = None) -> Callable[[bytes], None]:
    """The raw-CDR callback of a ``PortEnergy`` stream (the other side's port energy, newest by ``seq``):

    parse -> ``seq`` not newer than the last accepted (``seq_window.older``): dropped, counted in
    ``node._out_of_order`` (reordered or duplicated, not a fault) -> ``node._val[key].check`` (values,
    frame, stamp) -> negative cumulative energy: ``negative`` -> ``plausible(e_in, now_steady)`` (the
    power bound; returns None when plausible, else the bound in W): ``implausible`` -> with
    ``position_key``, ``PortEnergy.position`` checked by ``node._val[position_key]`` (the slave's x_cmd)
    -> ``seq`` jump beyond the plausible window (:class:`~lff_common.safety.SeqWindow`): ``seq``
    (last, so a packet bad in its values is counted under them) -> ``accept(e_in, x)`` stores, seq taken,
    watchdog fed. Every rejection after the stamp checks takes back the acceptance (``undo_accept``), so
    a rejected packet never moves the stamp reference nor the seq."""
    from .msg_convert import MalformedMessage, parse_port_energy

    val = node._val[key]
    check, reject, undo = val.check, val.reject, val.undo_accept
    pos_check = node._val[position_key].check if position_key is not None else None
    log = node._reject_log
    older, in_window, take = seq_window.older, seq_window.plausible, seq_window.accept
    feed = node.supervisor.feed
    monotonic = time.monotonic
    now_s = node.now_s_function()

    def on_energy(data: bytes) -> None:
        try:
            stamp, frame, seq, e_in, _e_out, x = parse_port_energy(data)
        except MalformedMessage as exc:
            reject("malformed", str(exc))
            log(key)
            return
        if older(seq):  # newest sample wins by seq (reordered/duplicated: dropped, not a fault)
            node._out_of_order += 1
            return
        if not check(e_in, stamp_s=stamp, frame_id=frame, now_s=now_s()):
            log(key)
            return
        if min(e_in, default=0.0) < 0.0:
            reject("negative", "negative cumulative energy", undo_accept=True)
            log(key)
            return
        t = monotonic()
        p_max = plausible(e_in, t)
        if p_max is not None:
            reject("implausible", f"energy grew faster than {p_max:g} W", undo_accept=True)
            log(key)
            return
        if pos_check is not None and not pos_check(x):
            undo()
            log(position_key)
            return
        if not in_window(seq, t):
            reject("seq", f"seq jumped by {seq - seq_window.last_seq} in {(t - seq_window.last_s) * 1e3:.1f} ms "
                          f"(at most {seq_window.max_jump(t):.0f} plausible)", undo_accept=True)
            log(key)
            return
        accept(e_in, x)
        take(seq, t)
        feed(key, t)

    return on_energy


class TickStats:
    """Tick periods (``time.perf_counter``) and compute times of one timer callback. With a
    :class:`~lff_common.tick_clock.TickClock`, ``begin()`` also sets :attr:`elapsed`: the nominal
    periods this tick stands for (1, or k after k - 1 periods the timer skipped)."""

    def __init__(self, window: int = _WINDOW, clock: TickClock | None = None) -> None:
        self.clock = clock
        self.elapsed = 1
        self._periods = np.zeros(window)
        self._compute = np.zeros(window)
        self._window = window
        self.ticks = 0
        self.late = 0
        self.max_period_s = 0.0
        self._last: float | None = None
        self._t_start: float | None = None

    def begin(self) -> float:
        now = time.perf_counter()
        if self._last is not None:
            period = now - self._last
            self._periods[(self.ticks - 1) % self._window] = period
            if period > LATE_THRESHOLD_S:
                self.late += 1
            if period > self.max_period_s:
                self.max_period_s = period
        else:
            self._t_start = now
        self._last = now
        self.ticks += 1
        if self.clock is not None:
            self.elapsed = self.clock.elapsed(now)
        return now

    def end(self, t_begin: float) -> None:
        self._compute[(self.ticks - 1) % self._window] = time.perf_counter() - t_begin

    def as_dict(self) -> dict[str, Any]:
        n_per = min(max(self.ticks - 1, 0), self._window)
        n_cmp = min(self.ticks, self._window)
        per = self._periods[:n_per] * 1e3
        cmp_ = self._compute[:n_cmp] * 1e3
        elapsed = (self._last - self._t_start) if (self._last is not None and self._t_start is not None) else 0.0

        def pct(a: np.ndarray, q: float) -> float:
            return float(np.percentile(a, q)) if a.size else math.nan

        return {
            "ticks": self.ticks,
            "rate_hz": (self.ticks - 1) / elapsed if elapsed > 0 else math.nan,
            "period_ms_p50": pct(per, 50),
            "period_ms_p99": pct(per, 99),
            "period_ms_max": self.max_period_s * 1e3 if n_per else math.nan,
            "late_fraction": self.late / (self.ticks - 1) if self.ticks > 1 else 0.0,
            "compute_ms_p50": pct(cmp_, 50),
            "compute_ms_p99": pct(cmp_, 99),
            **({} if self.clock is None else {
                "missed_ticks": self.clock.missed,    # periods the timer skipped, integrated by the next tick
                "stalls": self.clock.stalls,          # gaps beyond clock.max_elapsed periods
                "dropped_ticks": self.clock.dropped,  # their periods beyond the cap, not integrated
            }),
        }


class Trace:
    """Fixed-size ring buffer of per-tick scalars (one row per tick, one column per field)."""

    def __init__(self, fields: Sequence[str], max_samples: int) -> None:
        if max_samples < 1:
            raise ValueError(f"max_samples must be >= 1, got {max_samples}")
        self.fields = tuple(fields)
        self._data = np.zeros((int(max_samples), len(self.fields)))
        self._n = 0

    def record(self, *values: float) -> None:
        self._data[self._n % self._data.shape[0]] = values
        self._n += 1

    def as_dict(self) -> dict[str, np.ndarray]:
        cap = self._data.shape[0]
        if self._n <= cap:
            rows = self._data[: self._n]
        else:
            k = self._n % cap
            rows = np.concatenate([self._data[k:], self._data[:k]])
        return {name: rows[:, j].copy() for j, name in enumerate(self.fields)}


class EstopInterface:
    """``~/estop`` and ``~/reset`` (``std_srvs/Trigger``) and the latched ``/lff/estop`` (``std_msgs/Bool``,
    true = stop) on ``node``, driving a :class:`~lff_common.safety.SafetySupervisor`.

    The e-stop latches until ``~/reset``; a reset is refused while the topic's last value is still true
    (publish false first), so a latched stop on the topic cannot be overridden by a service call alone.
    """

    def __init__(self, node: Any, supervisor: Any, topic: str = "/lff/estop") -> None:
        from std_msgs.msg import Bool
        from std_srvs.srv import Trigger

        from .qos import LATCHED_QOS

        self._node = node
        self._sup = supervisor
        self.topic_value = False
        self.topic = topic
        node.create_service(Trigger, "~/estop", self._on_estop)
        node.create_service(Trigger, "~/reset", self._on_reset)
        self._sub = node.create_subscription(Bool, topic, self._on_topic, LATCHED_QOS)

    def trigger(self, reason: str) -> bool:
        first = self._sup.estop(reason)
        if first:
            self._node.get_logger().error(f"E-STOP: {reason}; command fades to 0 and stays there until ~/reset")
        return first

    def reset(self) -> tuple[bool, str]:
        if self.topic_value:
            return False, f"reset refused: {self._node.resolve_topic_name(self.topic)} is still true (publish false first)"
        was = self._sup.estopped
        ok, message = self._sup.reset()
        if ok and was:
            self._node.get_logger().warning(f"e-stop reset: {message}")
        return ok, message

    def _on_estop(self, request: Any, response: Any) -> Any:
        self.trigger("service ~/estop")
        response.success = True
        response.message = "estop latched"
        return response

    def _on_reset(self, request: Any, response: Any) -> Any:
        response.success, response.message = self.reset()
        return response

    def _on_topic(self, msg: Any) -> None:
        self.topic_value = bool(msg.data)
        if self.topic_value:
            self.trigger(f"topic {self._node.resolve_topic_name(self.topic)}")


def stop_while_ticking(nodes: Sequence[Any], spin_once: Callable[[float], None], reason: str) -> dict[str, Any]:
    """The first step of every stop (a safety event like a fault): each node that commands a device
    (``request_stop``: the master controller) fades its command to an exact zero while ``spin_once`` keeps
    the executor ticking; returns once each has published that zero, at most its ``stop_fade_bound_s``
    + 0.25 s. Only then may the caller tear anything down. Returns each node's :meth:`stop_report`."""
    faders = [n for n in nodes if hasattr(n, "request_stop")]
    if not faders:
        return {}
    for n in faders:
        n.request_stop(reason)
    deadline = time.monotonic() + max(n.stop_fade_bound_s for n in faders) + 0.25
    while not all(n.command_zeroed for n in faders) and time.monotonic() < deadline:
        try:
            spin_once(0.002)
        except Exception:  # noqa: BLE001  (a failing callback must not keep the command from fading)
            if not all(n.context.ok() for n in faders):
                break
    return {n.get_name(): n.stop_report() for n in faders}


def run_node(factory: Callable[[], Any], args: list[str] | None = None) -> None:
    """``main()`` of a node module: rclpy.init, the node, an EventsExecutor spun with ``spin_once`` (its
    ``spin()`` ignores SIGINT, PLATFORM.md), Ctrl-C / SIGTERM / external shutdown handled as in Jazzy's
    demo_nodes_py, node destroyed and rclpy shut down in ``finally``. ``--ros-args`` (remaps, params
    files, ``--log-level``, ``--enclave``) are rclpy's.

    SIGINT/SIGTERM set a stop flag that the spin loop checks (at most 0.1 s later) instead of rclpy's own
    handler shutting the context down from its signal thread while a 1 kHz callback runs: that race made
    publishers fail mid-tick ("publisher's context is invalid") and once left a node hanging on exit.
    """
    import signal
    import threading

    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions

    stop = threading.Event()
    previous: dict[int, Any] = {}
    if threading.current_thread() is threading.main_thread():
        for signum in (signal.SIGINT, signal.SIGTERM):
            previous[signum] = signal.signal(signum, lambda *_: stop.set())
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    executor = None
    try:
        node = factory()
        executor = EventsExecutor()
        executor.add_node(node)
        while rclpy.ok() and not stop.is_set():
            executor.spin_once(timeout_sec=0.1)
        if rclpy.ok():
            stop_while_ticking([node], lambda t: executor.spin_once(timeout_sec=t), "signal")
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        # a callback that raced an external context shutdown: a clean stop, not a crash
        if rclpy.ok():
            raise
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        for signum, handler in previous.items():
            signal.signal(signum, handler)

