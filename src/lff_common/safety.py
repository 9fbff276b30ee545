"""ROS-free safety layer of the master controller and the slave nodes (issue 6).

Three parts, all driven by explicit time arguments so they can be tested with a simulated clock:

- :class:`InputValidator`: one per subscribed stream. A sample is rejected (counted, reason kept, the last
  good value held by the caller) when a value is NaN/Inf, beyond a magnitude limit, of the wrong size,
  stamped in the wrong ``frame_id``, stamped earlier than the previous accepted sample, or older than
  ``max_age_s`` (also when it claims to come from more than ``max_age_s`` in the future: clock skew).
- :class:`Watchdog`: time of the last *accepted* sample on the steady clock (``time.monotonic``); a stream
  of rejected samples is as silent as no stream.
- :class:`SafetySupervisor`: the state machine ``waiting -> ready -> active -> fault / estop`` and the
  continuous outputs the core's ``MasterInputs`` takes:

  ========== ===================================================================================
  fade        scales the whole actuator command. Local inputs (F/T, device twist) silent beyond
              ``input_timeout_s`` -> ramps to 0 within ``fade_time_s`` (<= 50 ms); e-stop -> ramps
              to 0 within ``estop_fade_time_s`` (10 ms) and stays there until :meth:`reset`; data
              back -> ramps to 1 over ``reengage_time_s``.
  slave_fade  scales the received slave forces. Remote data silent beyond ``remote_timeout_s`` ->
              ramps to 0 within ``fade_time_s``; back -> ramps to 1 over ``reengage_time_s``.
  alpha_scale = slave_fade: no local force feedback while the slave link is down (safe fallback).
  extra_damping = fallback_damping (1 - slave_fade) [N s/m]: a purely dissipative damping in fallback.
  ========== ===================================================================================

States: ``waiting`` (a required local input never arrived), ``ready`` (local inputs good, remote data not
yet seen: the device renders the safe fallback), ``active`` (everything fresh), ``fault`` (an input went
silent after having been seen; recovers by itself with the re-engagement ramp), ``estop`` (latched until
:meth:`SafetySupervisor.reset`). Every state change is returned once as a :class:`Transition` so the node
logs it once, not per tick.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "SafetyConfigError",
    "SafetyParams",
    "InputValidator",
    "Watchdog",
    "Ramp",
    "Transition",
    "SafetyOutput",
    "SafetySupervisor",
    "SeqWindow",
    "SEQ_RATE_FACTOR",
    "SEQ_SLACK_S",
    "STATES",
    "WAITING",
    "READY",
    "ACTIVE",
    "FAULT",
    "ESTOP",
    "STOPPING",
]

FloatArray = NDArray[np.float64]

WAITING, READY, ACTIVE, FAULT, ESTOP, STOPPING = "waiting", "ready", "active", "fault", "estop", "stopping"
STATES: tuple[str, ...] = (WAITING, READY, ACTIVE, FAULT, ESTOP, STOPPING)

# Upper bound of any fade-out the issue allows (a faded command must reach zero within 50 ms).
MAX_FADE_TIME_S = 0.05


# Plausible advance of a sender's packet counter (``PortEnergy.seq``, one per sender tick): at most
# SEQ_RATE_FACTOR x this node's rate over the time since the last accepted packet plus SEQ_SLACK_S
# (see SeqWindow).
SEQ_RATE_FACTOR = 2.0
SEQ_SLACK_S = 0.05


class SafetyConfigError(ValueError):
    """Safety parameters out of range or inconsistent."""


@dataclass(frozen=True)
class SafetyParams:
    """Watchdog and fade parameters (times in seconds, steady clock).

    input_timeout_s: local input (F/T, twist, robot data) silence that starts the fade-out.
    remote_timeout_s: remote data (delayed slave / master data) silence that starts the fallback.
    fade_time_s: duration of a full fade-out 1 -> 0 (<= 50 ms).
    estop_fade_time_s: duration of the e-stop fade-out (<= fade_time_s).
    reengage_time_s: duration of a full ramp 0 -> 1 when data is back or after a reset.
    fallback_damping_Ns_m: damping added while the remote link is down [N s/m].
    """

    input_timeout_s: float = 0.02
    remote_timeout_s: float = 0.1
    fade_time_s: float = 0.05
    estop_fade_time_s: float = 0.01
    reengage_time_s: float = 0.5
    fallback_damping_Ns_m: float = 20.0

    def __post_init__(self) -> None:
        for name in ("input_timeout_s", "remote_timeout_s", "fade_time_s", "estop_fade_time_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise SafetyConfigError(f"{name} must be finite and > 0, got {value}")
        for name in ("reengage_time_s", "fallback_damping_Ns_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise SafetyConfigError(f"{name} must be finite and >= 0, got {value}")
        if self.fade_time_s > MAX_FADE_TIME_S:
            raise SafetyConfigError(f"fade_time_s must be <= {MAX_FADE_TIME_S} s, got {self.fade_time_s}")
        if self.estop_fade_time_s > self.fade_time_s:
            raise SafetyConfigError(
                f"estop_fade_time_s ({self.estop_fade_time_s} s) must not exceed fade_time_s ({self.fade_time_s} s):"
                " an e-stop fades at least as fast as a watchdog"
            )


@dataclass
class InputValidator:
    """Validation of one input stream. The caller holds the last good value when :meth:`check` is False.

    limit: bound of |value| per component (inf: no bound); max_age_s: bound of |now - stamp| (0: off);
    frame_id: expected ``header.frame_id`` ("" accepts any); size: expected number of components.
    """

    name: str
    size: int
    limit: float = math.inf
    max_age_s: float = 0.0
    frame_id: str = ""
    accepted: int = 0
    rejected: int = 0
    reasons: Counter = field(default_factory=Counter)
    last_reason: str = ""
    last_stamp_s: float = -math.inf
    _prev_stamp_s: float = field(default=-math.inf, repr=False)

    def configure(self, *, limit: float | None = None, max_age_s: float | None = None, frame_id: str | None = None) -> None:
        if limit is not None:
            self.limit = float(limit)
        if max_age_s is not None:
            self.max_age_s = float(max_age_s)
        if frame_id is not None:
            self.frame_id = frame_id

    def undo_accept(self) -> None:
        """Take back the acceptance of the sample :meth:`check` just passed (the caller rejected it): its
        count and its stamp. A rejected sample must not become the reference of the backwards check, or
        one bad packet stamped ahead would get the live stream rejected as 'backwards' until it caught up."""
        if self.accepted > 0:
            self.accepted -= 1
        self.last_stamp_s = self._prev_stamp_s

    def reject(self, kind: str, reason: str, *, undo_accept: bool = False) -> bool:
        """Count a rejection found by the caller (a check this class does not know); ``undo_accept``
        takes back the acceptance of a sample :meth:`check` had passed (see :meth:`undo_accept`)."""
        if undo_accept:
            self.undo_accept()
        return self._reject(kind, reason)

    def _reject(self, kind: str, reason: str) -> bool:
        self.rejected += 1
        self.reasons[kind] += 1
        self.last_reason = f"{self.name}: {reason}"
        return False

    def check(
        self,
        values: Sequence[float],
        *,
        stamp_s: float | None = None,
        frame_id: str | None = None,
        now_s: float | None = None,
    ) -> bool:
        """True if the sample is acceptable. ``stamp_s``/``frame_id`` are None for unstamped messages
        (``Twist``); ``now_s`` is the receiver's clock in the stamp's time base (ROS time). ``values``: a
        short sequence of floats (pure Python on purpose: cheaper than numpy for 1..6 values)."""
        if len(values) != self.size:
            return self._reject("size", f"expected {self.size} components, got {len(values)}")
        if not all(map(math.isfinite, values)):
            return self._reject("non_finite", "non-finite value (NaN/Inf)")
        peak = max(map(abs, values)) if self.size else 0.0
        if peak > self.limit:
            return self._reject("limit", f"|value| {peak:.6g} beyond the limit {self.limit:.6g}")
        if frame_id is not None and self.frame_id and frame_id != self.frame_id:
            return self._reject("frame", f"frame_id {frame_id!r}, expected {self.frame_id!r}")
        prev_stamp = self.last_stamp_s
        if stamp_s is not None:
            if not math.isfinite(stamp_s):
                return self._reject("stamp", "non-finite stamp")
            if stamp_s < self.last_stamp_s:
                back_ms = (self.last_stamp_s - stamp_s) * 1e3
                return self._reject("backwards", f"stamp went backwards by {back_ms:.3f} ms")
            if self.max_age_s > 0.0 and now_s is not None:
                age = now_s - stamp_s
                if age > self.max_age_s:
                    return self._reject("old", f"stamp {age * 1e3:.1f} ms old (max_age {self.max_age_s * 1e3:.1f} ms)")
                if -age > self.max_age_s:
                    return self._reject("future", f"stamp {-age * 1e3:.1f} ms in the future (clock skew?)")
            self.last_stamp_s = stamp_s
        self._prev_stamp_s = prev_stamp
        self.accepted += 1
        return True


class SeqWindow:
    """The newest-by-``seq`` rule of one energy stream, with a plausibility bound on how far ``seq`` may
    jump ahead.

    The sender counts its ticks in ``seq``; the receiver keeps the newest packet and drops older ones
    (reordered or duplicated: :meth:`older`, not a fault). Without a bound, one well-formed packet with a
    bogus huge ``seq`` would become the newest for good and every later real packet would be dropped as
    out of order (the link would look silent: fallback until restart). :meth:`plausible` accepts a jump
    of at most ``factor x rate_hz x (elapsed + slack_s)`` ticks, ``elapsed`` the receiver's steady time
    since the last accepted packet: a sender at up to ``factor`` times this node's rate, a silence of any
    length (the jump grows with it), ``slack_s`` of timing noise (bursts after a delay spike arrive in
    order, one tick apart). A rejected packet leaves the state alone, so a bogus ``seq`` that is still
    inside the bound can hold back real packets for at most about ``factor x slack_s`` (0.1 s), once.

    Call :meth:`older` first (cheap), then validate the values, then :meth:`plausible`, then
    :meth:`accept`. Not handled: a sender that restarts its counter (its packets stay 'older' until the
    receiver restarts; bringup stops the graph when a node dies).
    """

    __slots__ = ("last_seq", "last_s", "_per_s", "_slack")

    def __init__(self, rate_hz: float, factor: float = SEQ_RATE_FACTOR, slack_s: float = SEQ_SLACK_S) -> None:
        self.last_seq = -1
        self.last_s = 0.0
        self._per_s = factor * float(rate_hz)
        self._slack = slack_s

    def older(self, seq: int) -> bool:
        """Not newer than the last accepted packet (drop it, count it as out of order)."""
        return seq <= self.last_seq

    def plausible(self, seq: int, now_s: float) -> bool:
        """``seq`` (newer than the last accepted one) is within the bound; always True for the first."""
        return self.last_seq < 0 or seq - self.last_seq <= (now_s - self.last_s + self._slack) * self._per_s

    def max_jump(self, now_s: float) -> float:
        return (now_s - self.last_s + self._slack) * self._per_s

    def accept(self, seq: int, now_s: float) -> None:
        self.last_seq = seq
        self.last_s = now_s


@dataclass
class Watchdog:
    """Steady-clock time of the last accepted sample of one stream."""

    name: str
    last_s: float | None = None

    def feed(self, now_s: float) -> None:
        self.last_s = now_s

    @property
    def seen(self) -> bool:
        return self.last_s is not None

    def silent_for(self, now_s: float) -> float:
        return math.inf if self.last_s is None else max(0.0, now_s - self.last_s)

    def expired(self, now_s: float, timeout_s: float) -> bool:
        return self.silent_for(now_s) > timeout_s


@dataclass
class Ramp:
    """A value in [0, 1] moving linearly toward a target: a full 1 -> 0 swing takes ``down_s``, a full
    0 -> 1 swing ``up_s`` (0: immediate). Time steps are the real elapsed time, so a late tick does not
    stretch a fade."""

    value: float = 0.0

    def step(self, target: float, dt: float, *, down_s: float, up_s: float) -> float:
        target = min(max(target, 0.0), 1.0)
        if target < self.value:
            self.value = target if down_s <= 0.0 else max(target, self.value - dt / down_s)
        elif target > self.value:
            self.value = target if up_s <= 0.0 else min(target, self.value + dt / up_s)
        return self.value


@dataclass(frozen=True)
class Transition:
    previous: str
    state: str
    reason: str


@dataclass(frozen=True)
class SafetyOutput:
    state: str
    reason: str
    fade: float
    slave_fade: float
    alpha_scale: float
    extra_damping_Ns_m: float
    transition: Transition | None = None


@dataclass
class SafetySupervisor:
    """State machine and fades from the watchdogs of ``local`` and ``remote`` inputs and the e-stop.

    local: names of the local inputs (all required before anything but ``waiting``); remote: names of the
    remote inputs (the delayed data of the other side). Call :meth:`feed` for every accepted sample and
    :meth:`update` once per control tick with the steady time.
    """

    local: tuple[str, ...]
    remote: tuple[str, ...]
    params: SafetyParams = field(default_factory=SafetyParams)
    remote_label: str = "remote data"
    state: str = WAITING
    reason: str = ""
    estopped: bool = False
    estop_reason: str = ""
    stopping: bool = False
    stop_reason: str = ""
    transitions: int = 0
    _watchdogs: dict[str, Watchdog] = field(init=False)
    _fade: Ramp = field(init=False)
    _slave_fade: Ramp = field(init=False)
    _last_update_s: float | None = None
    _last_out: SafetyOutput | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        self._watchdogs = {name: Watchdog(name) for name in (*self.local, *self.remote)}
        self._fade = Ramp(0.0)
        self._slave_fade = Ramp(0.0)
        self.reason = self._waiting_reason(self.local) if self.local else ""

    # ------------------------------------------------------------------ inputs
    def feed(self, name: str, now_s: float) -> None:
        self._watchdogs[name].feed(now_s)

    def watchdog(self, name: str) -> Watchdog:
        return self._watchdogs[name]

    def estop(self, reason: str) -> bool:
        """Latch the e-stop; returns True if it was not latched before."""
        first = not self.estopped
        if first:
            self.estopped = True
            self.estop_reason = reason
        return first

    def stop(self, reason: str) -> bool:
        """The node is being stopped (SIGINT, SIGTERM, the end of a run): a safety event like a fault, the
        command fades to 0 over ``fade_time_s`` while the loop still ticks, and stays 0 (``stopping``, not
        released by ``reset``). Returns True the first time."""
        first = not self.stopping
        if first:
            self.stopping = True
            self.stop_reason = reason
        return first

    def reset(self) -> tuple[bool, str]:
        """Release the e-stop latch; the command ramps back over ``reengage_time_s``."""
        if not self.estopped:
            return True, f"not in estop (state {self.state})"
        self.estopped = False
        self.estop_reason = ""
        return True, "estop released; re-engaging"

    # ------------------------------------------------------------------ per tick
    @staticmethod
    def _waiting_reason(names: Sequence[str]) -> str:
        return "waiting for " + " and ".join(names)

    def _silent(self, names: Sequence[str], now_s: float, timeout_s: float) -> list[str]:
        # Watchdog.expired inlined (once per input per 1 ms tick): never fed, or silent beyond the
        # timeout (timeout > 0, so a clock step backwards, max(0, now - last), never counts as silent)
        wd = self._watchdogs
        return [n for n in names if (last := wd[n].last_s) is None or now_s - last > timeout_s]

    def update(self, now_s: float, params: SafetyParams | None = None) -> SafetyOutput:
        if params is not None:
            self.params = params
        p = self.params
        dt = 0.0 if self._last_update_s is None else max(0.0, now_s - self._last_update_s)
        self._last_update_s = now_s

        wd = self._watchdogs
        never_local = [n for n in self.local if wd[n].last_s is None]
        silent_local = self._silent(self.local, now_s, p.input_timeout_s)
        never_remote = [n for n in self.remote if wd[n].last_s is None]
        silent_remote = self._silent(self.remote, now_s, p.remote_timeout_s)
        remote_ok = not silent_remote

        fade_target, fade_down = 1.0, p.fade_time_s
        if self.estopped:
            state, reason = ESTOP, f"estop: {self.estop_reason}"
            fade_target, fade_down = 0.0, p.estop_fade_time_s
        elif self.stopping:
            state, reason = STOPPING, f"stopping: {self.stop_reason}"
            fade_target = 0.0
        elif never_local:
            state, reason = WAITING, self._waiting_reason(never_local)
            fade_target = 0.0
        elif silent_local:
            worst = max(silent_local, key=lambda n: self._watchdogs[n].silent_for(now_s))
            state = FAULT
            reason = (
                f"{', '.join(silent_local)} silent for {self._watchdogs[worst].silent_for(now_s) * 1e3:.0f} ms "
                f"(timeout {p.input_timeout_s * 1e3:.0f} ms): command faded out"
            )
            fade_target = 0.0
        elif never_remote:
            state, reason = READY, f"{self._waiting_reason(never_remote)}: safe fallback (no LFF, damping)"
        elif not remote_ok:
            worst = max(silent_remote, key=lambda n: self._watchdogs[n].silent_for(now_s))
            state = FAULT
            reason = (
                f"{self.remote_label} silent for {self._watchdogs[worst].silent_for(now_s) * 1e3:.0f} ms "
                f"(timeout {p.remote_timeout_s * 1e3:.0f} ms): fallback (no LFF, damping)"
            )
        else:
            state, reason = ACTIVE, ""

        fade = self._fade.step(fade_target, dt, down_s=fade_down, up_s=p.reengage_time_s)
        slave_target = 1.0 if (remote_ok and not never_remote and not self.estopped) else 0.0
        slave_fade = self._slave_fade.step(slave_target, dt, down_s=p.fade_time_s, up_s=p.reengage_time_s)

        transition = None
        # the reason text of a fault carries a growing silence time: only the state and the kind of fault
        # make a transition, so it is logged once
        if state != self.state or (state == FAULT and _kind(reason) != _kind(self.reason)):
            transition = Transition(self.state, state, reason or "all inputs fresh")
            self.transitions += 1
        self.state, self.reason = state, reason
        extra_damping = p.fallback_damping_Ns_m * (1.0 - slave_fade)
        last = self._last_out
        if (transition is None and last is not None and last.transition is None and last.fade == fade
                and last.slave_fade == slave_fade and last.extra_damping_Ns_m == extra_damping
                and last.state == state and last.reason == reason):
            return last  # the steady state: the same (frozen) output as the previous tick
        self._last_out = out = SafetyOutput(
            state=state,
            reason=reason,
            fade=fade,
            slave_fade=slave_fade,
            alpha_scale=slave_fade,
            extra_damping_Ns_m=extra_damping,
            transition=transition,
        )
        return out


def _kind(reason: str) -> str:
    return reason.split(" silent for ")[0]
