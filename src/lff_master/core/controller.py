"""The master-side controller: F/T conditioning, gain schedule, gain-port passivity controller and the
master side of the delayed bilateral controller, as one pure step function per control tick.

Per tick (paper eq. 1-11):
  1. F_h <- conditioned handle force (``ft_conditioning``).
  2. alpha <- alpha(F~_e) of the received environment force (eq. 3 / Fig. 8), rate-limited so that a
     live parameter step (alpha_max, schedule) is a ramp the passivity controller sees as alpha_dot;
     alpha_dot <- (alpha_k - alpha_{k-1}) / dt.
  3. F~_m <- C2 F_c(t - T_b) with the master-side channel TDPA (``bilateral``).
  4. gamma <- gain-port passivity controller (eq. 5, 9 or 10-11; ``passivity``).
  5. u <- alpha F_h - F~_m - gamma V_m: the actuator command (eq. 6, the human supplies F_h), then the
     output stage: fade factor (watchdogs), force saturation and force-rate limit.
The node calls :meth:`MasterController.step` once per tick with a parameter snapshot; the offline
lockstep simulation calls the very same method. A real-time tick that comes after one or more missed
timer periods passes ``elapsed_ticks`` > 1: every integral of the step (x_m, the energies, the filter, the
rate limits) then spans the time that really passed, so x_m, sent to the slave as x_cmd, does not drift
from the device's true position when the loop misses ticks (lockstep always passes 1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from lff_channel.tdpn import PortEnergyCounter

from .bilateral import master_channel_step
from .ft_conditioning import FTConditioner, FTConditioningParams
from .gain_schedule import GainScheduleParams, evaluate_alpha
from .passivity import GainPortState, PassivityParams, gain_port_step

__all__ = ["MasterParamError", "MasterParams", "MasterInputs", "MasterStep", "MasterController"]

FloatArray = NDArray[np.float64]

# Inputs beyond this magnitude (forces [N], velocities [m/s]) are garbage, not measurements; the bound also
# keeps V^2 and the energy sums finite. Extra (fallback) damping is clipped to _MAX_EXTRA_DAMPING_NS_M.
_ABSURD = 1e6
_MAX_EXTRA_DAMPING_NS_M = 1e6


def _vector(x: object, n: int) -> FloatArray | None:
    """``x`` as a float vector of shape (n,), every entry finite and within +-_ABSURD; else None."""
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    # NaN fails the comparison, so this one test rejects NaN, Inf and absurd values (on Python floats:
    # for 1..6 entries cheaper than a numpy reduction)
    if a.shape != (n,) or not all(abs(v) <= _ABSURD for v in a.tolist()):
        return None
    return a


def _factor(x: object, upper: float = 1.0) -> float:
    """A scale factor clipped to [0, upper]; NaN or a non-number gives 0 (the safe side: faded out)."""
    try:
        value = float(x)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return 0.0
    return 0.0 if math.isnan(value) else min(max(value, 0.0), upper)


class MasterParamError(ValueError):
    """Master controller parameters out of range or inconsistent."""


@dataclass(frozen=True)
class MasterParams:
    """Everything the master controller reads in one tick (a snapshot; replaced atomically).

    c2: environmental force feedback gain C2 [1] (eq. 2), >= 0.
    channel_tdpa: master-side channel passivity controller on.
    beta_max_Ns_m: cap of the channel PC damping [N s/m].
    alpha_rate_max_per_s: bound of |d alpha/dt| applied to the gain [1/s]; a parameter step becomes a
        ramp the model-based PC sees. Must exceed what the schedule itself produces at contact.
    force_limit_N: bound of |u| per axis [N]; force_rate_limit_N_s: bound of |du/dt| [N/s].
    max_channel_power_W: received slave energy that grows faster than this is rejected as bogus [W].
    """

    schedule: GainScheduleParams = field(default_factory=GainScheduleParams)
    passivity: PassivityParams = field(default_factory=PassivityParams)
    ft: FTConditioningParams = field(default_factory=FTConditioningParams)
    c2: float = 1.0
    channel_tdpa: bool = True
    beta_max_Ns_m: float = 1e8
    alpha_rate_max_per_s: float = 500.0
    force_limit_N: float = 60.0
    force_rate_limit_N_s: float = 20000.0
    max_channel_power_W: float = 1e4

    def __post_init__(self) -> None:
        checks = (
            ("c2", self.c2, 0.0, False),
            ("beta_max_Ns_m", self.beta_max_Ns_m, 0.0, False),
            ("alpha_rate_max_per_s", self.alpha_rate_max_per_s, 0.0, True),
            ("force_limit_N", self.force_limit_N, 0.0, True),
            ("force_rate_limit_N_s", self.force_rate_limit_N_s, 0.0, True),
        )
        for name, value, lower, strict in checks:
            if not math.isfinite(value) or value < lower or (strict and value == lower):
                raise MasterParamError(f"{name} must be finite and {'>' if strict else '>='} {lower}, got {value}")

    def with_method(self, schedule: str | None = None, passivity: str | None = None) -> "MasterParams":
        out = self
        if schedule is not None:
            out = replace(out, schedule=replace(out.schedule, kind=schedule))  # type: ignore[arg-type]
        if passivity is not None:
            out = replace(out, passivity=replace(out.passivity, method=passivity))  # type: ignore[arg-type]
        return out


@dataclass(frozen=True)
class MasterInputs:
    """One tick's inputs: the newest handle F/T sample (None: no new sample, hold), the device velocity,
    the newest slave data received (coupling force F_c, environment force F_e, slave E_in), and the
    outputs of the safety supervisor: ``fade`` scales the whole command (1: normal, 0: faded out),
    ``slave_fade`` scales the received slave forces (fades F_e and F_c out when slave data is stale),
    ``alpha_scale`` scales the gain target (0 in the safe fallback: no local force feedback; the rate
    limit turns it into a ramp) and ``extra_damping_Ns_m`` adds a passive damping (fallback)."""

    f_h_raw: FloatArray | None
    v_m: FloatArray
    f_c_received: FloatArray
    f_e_received: FloatArray
    e_in_slave_received: FloatArray
    fade: float = 1.0
    slave_fade: float = 1.0
    alpha_scale: float = 1.0
    extra_damping_Ns_m: float = 0.0


@dataclass(frozen=True)
class MasterStep:
    force_command: FloatArray
    f_h: FloatArray
    f_h_accepted: bool
    alpha: FloatArray
    alpha_dot: FloatArray
    dalpha_dfe: FloatArray
    gamma: FloatArray
    p_obs: FloatArray
    e_obs_gain: FloatArray
    gain_debt: FloatArray
    beta: FloatArray
    w_m: FloatArray
    f_m: FloatArray
    x_m: FloatArray
    v_m: FloatArray
    e_in: FloatArray
    e_out: FloatArray
    pc_active: NDArray[np.bool_]


@dataclass
class MasterController:
    """Stateful master controller for ``n_dof`` axes at period ``dt`` [s]."""

    n_dof: int
    dt: float = 0.001
    ft: FTConditioner = field(init=False)
    gain_port: GainPortState = field(init=False)
    channel: PortEnergyCounter = field(init=False)
    x_m: FloatArray = field(init=False)
    alpha: FloatArray = field(init=False)
    u_prev: FloatArray = field(init=False)
    f_c_held: FloatArray = field(init=False)
    f_e_held: FloatArray = field(init=False)
    ticks: int = 0
    elapsed: int = 0  # nominal periods integrated so far (== ticks when no tick was missed)
    _method: tuple[str, str] | None = None

    def __post_init__(self) -> None:
        if self.n_dof < 1:
            raise MasterParamError("n_dof must be >= 1")
        if not (math.isfinite(self.dt) and self.dt > 0.0):
            raise MasterParamError(f"dt must be > 0, got {self.dt}")
        self.ft = FTConditioner(self.n_dof)
        self.gain_port = GainPortState(self.n_dof)
        self.channel = PortEnergyCounter(self.n_dof)
        self.x_m = np.zeros(self.n_dof)
        self.alpha = np.zeros(self.n_dof)
        self.u_prev = np.zeros(self.n_dof)
        # last well-formed slave forces received (a malformed sample is not used; the last good one is held)
        self.f_c_held = np.zeros(self.n_dof)
        self.f_e_held = np.zeros(self.n_dof)

    @property
    def time_s(self) -> float:
        """Controller time [s]: the nominal periods integrated so far times dt (the channel power bound's
        clock; equals ``ticks * dt`` when no tick was missed)."""
        return self.elapsed * self.dt

    def step(self, params: MasterParams, inputs: MasterInputs, elapsed_ticks: int = 1) -> MasterStep:
        """One control tick. ``elapsed_ticks``: nominal periods since the previous step (>= 1; 2 when the
        timer skipped one period); the step integrates over ``elapsed_ticks * dt`` with its inputs held
        (zero-order hold, as the device saw the previous command)."""
        # Factors of exactly 1 (fades, alpha_scale: the normal case) and a zero extra damping are skipped:
        # x * 1.0 and x + 0.0 (x never -0.0 here) are x bit for bit, and each numpy call on these tiny
        # arrays costs ~0.5 us.
        if elapsed_ticks == 1:
            dt = self.dt
        else:
            if not (isinstance(elapsed_ticks, int) and elapsed_ticks >= 1):
                raise MasterParamError(f"elapsed_ticks must be an int >= 1, got {elapsed_ticks!r}")
            dt = self.dt * elapsed_ticks
        method = (params.schedule.kind, params.passivity.method)
        if self._method is not None and method[1] != self._method[1]:
            # a new passivity method starts with fresh observers (no debt or energy carried across)
            self.gain_port.reset()
        self._method = method

        if inputs.f_h_raw is None:
            f_h, accepted = self.ft.output, False
        else:
            f_h, accepted = self.ft.update(inputs.f_h_raw, params.ft, dt)
        v_m = _vector(inputs.v_m, self.n_dof)
        if v_m is None:
            v_m = np.zeros(self.n_dof)  # the node rejects these first; never integrate garbage

        slave_fade = _factor(inputs.slave_fade)
        f_e_rx = _vector(inputs.f_e_received, self.n_dof)
        if f_e_rx is not None:
            self.f_e_held = f_e_rx.copy()  # no alias of the caller's buffer
        f_e = self.f_e_held * slave_fade if slave_fade != 1.0 else self.f_e_held
        alpha_target, dalpha_dfe = evaluate_alpha(params.schedule, f_e)
        alpha_scale = _factor(inputs.alpha_scale)
        if alpha_scale != 1.0:
            alpha_target = alpha_target * alpha_scale
        if self.ticks == 0:
            alpha = alpha_target
            alpha_dot = np.zeros(self.n_dof)
        else:
            step_max = params.alpha_rate_max_per_s * dt
            alpha = self.alpha + np.minimum(np.maximum(alpha_target - self.alpha, -step_max), step_max)
            alpha_dot = (alpha - self.alpha) / dt
        self.alpha = alpha

        # a physical bound on how fast the slave's input energy can grow rejects bogus energy packets
        self.channel.receive(inputs.e_in_slave_received, now_s=self.time_s, max_power_W=params.max_channel_power_W)
        f_c_rx = _vector(inputs.f_c_received, self.n_dof)
        if f_c_rx is not None:
            self.f_c_held = f_c_rx.copy()
        f_c = self.f_c_held * slave_fade if slave_fade != 1.0 else self.f_c_held
        f_m, beta = master_channel_step(
            self.channel,
            f_c_received=f_c,
            v_m=v_m,
            c2=params.c2,
            tdpa=params.channel_tdpa,
            beta_max_Ns_m=params.beta_max_Ns_m,
            dt=dt,
        )
        gp = gain_port_step(
            params.passivity, self.gain_port, f_h=f_h, v_m=v_m, f_m=f_m, alpha=alpha, alpha_dot=alpha_dot, dt=dt
        )
        damping = _factor(inputs.extra_damping_Ns_m, _MAX_EXTRA_DAMPING_NS_M)
        u = alpha * f_h - f_m - (gp.gamma + damping if damping != 0.0 else gp.gamma) * v_m
        fade = _factor(inputs.fade)
        if fade != 1.0:
            u = u * fade
        du_max = params.force_rate_limit_N_s * dt
        u = np.minimum(np.maximum(u, self.u_prev - du_max), self.u_prev + du_max)
        u = np.minimum(np.maximum(u, -params.force_limit_N), params.force_limit_N)
        self.u_prev = u
        self.x_m = self.x_m + v_m * dt
        self.ticks += 1
        self.elapsed += elapsed_ticks
        return MasterStep(
            force_command=u,
            f_h=f_h,
            f_h_accepted=accepted,
            alpha=alpha,
            alpha_dot=alpha_dot,
            dalpha_dfe=dalpha_dfe,
            gamma=gp.gamma,
            p_obs=gp.p_obs,
            e_obs_gain=gp.e_obs_J,
            gain_debt=gp.debt_J,
            beta=beta,
            w_m=self.channel.observer(),
            f_m=f_m,
            x_m=self.x_m,
            v_m=v_m,
            e_in=self.channel.e_in,
            e_out=self.channel.e_out,
            pc_active=gp.active,
        )
