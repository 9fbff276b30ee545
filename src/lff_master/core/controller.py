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
The node calls :meth:`MasterController.step` once per tick with a parameter snapshot; the step is one
call of :func:`master_step_kernel` (compiled, ``lff_common.jit``), which the offline lockstep's compiled
loop calls directly on the same controller's state. A real-time tick that comes after one or more missed
timer periods passes ``elapsed_ticks`` > 1: every integral of the step (x_m, the energies, the filter, the
rate limits) then spans the time that really passed, so x_m, sent to the slave as x_cmd, does not drift
from the device's true position when the loop misses ticks (lockstep always passes 1).

Measured device position (issue 14): when the device driver publishes its position, each tick with a new
sample sets x_m to it (minus a constant offset taken at the first sample so that x_m continues from where
the integration had it, normally 0 at start) instead of integrating V_m: ticks that come late or not at
all then leave no drift. Ticks without a new sample integrate V_m from the last measured value (the
fallback, and what a driver without a position gets); after a silence the next sample brings x_m back to
the device's true position at once (the slave's applied reference turns that step into a ramp).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from lff_common.jit import kernel
from lff_common.tdpn import PortEnergyCounter, energy_receive

from .bilateral import master_channel_kernel
from .ft_conditioning import FTConditioner, FTConditioningParams, ft_condition_kernel, within_bound
from .gain_schedule import GainScheduleParams, alpha_kernel
from .passivity import GainPortState, PassivityParams, gain_port_kernel

__all__ = [
    "MasterParamError", "MasterParams", "MasterInputs", "MasterStep", "MasterController", "master_step_kernel",
    "N_MASTER_STATE", "N_MASTER_OUT", "ARCHITECTURES", "warm_up",
]

FloatArray = NDArray[np.float64]

# Inputs beyond this magnitude (forces [N], velocities [m/s]) are garbage, not measurements; the bound also
# keeps V^2 and the energy sums finite. Extra (fallback) damping is clipped to _MAX_EXTRA_DAMPING_NS_M.
_ABSURD = 1e6
_MAX_EXTRA_DAMPING_NS_M = 1e6


def _input(x: object, n: int) -> tuple[FloatArray, bool]:
    """``x`` as a contiguous float vector and whether it has shape (n,) (else zeros, False). Its values are
    checked by the kernel (finite, within +-_ABSURD)."""
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        return np.zeros(n), False
    if a.shape != (n,):
        return np.zeros(n), False
    return np.ascontiguousarray(a), True


def _factor(x: object, upper: float = 1.0) -> float:
    """A scale factor clipped to [0, upper]; NaN or a non-number gives 0 (the safe side: faded out)."""
    try:
        value = float(x)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return 0.0
    return 0.0 if math.isnan(value) else min(max(value, 0.0), upper)


# Packed parameter vector of master_step_kernel (MasterParams.packed)
(P_KIND, P_ALPHA_MAX, P_K, P_FE0, P_FEMAX, P_ON_NORM, P_METHOD, P_MODEL_M, P_MODEL_B, P_V_FLOOR, P_GAMMA_MAX,
 P_RELEASE, P_LOWPASS, P_DEADBAND, P_SATURATION, P_MAX_ABS, P_C2, P_CH_TDPA, P_BETA_MAX, P_ALPHA_RATE,
 P_FORCE_LIMIT, P_FORCE_RATE, P_MAX_CH_POWER, P_ARCHITECTURE, P_K_M, P_B_M, N_PARAMS) = range(27)
# Bilateral architectures (MasterParams.architecture), as the kernel sees them (an int)
ARCHITECTURES: tuple[str, ...] = ("p_fc", "four_channel")
# Rows of the controller's state matrix (n_dof columns); the sub-objects' arrays are views of these rows
(S_FT_BIAS, S_FT_FILTERED, S_FT_OUTPUT, S_GAMMA, S_DEBT, S_E_OBS, S_E_IN, S_E_OUT, S_E_IN_REMOTE, S_X_M,
 S_ALPHA, S_U_PREV, S_F_C_HELD, S_F_E_HELD, S_X_S_HELD, S_V_S_HELD, S_X_OFFSET, N_MASTER_STATE) = range(18)
# Scalar state: [0] the F/T low-pass is primed, [1] receiver time of the last accepted slave energy [s],
# [2] the measured position's offset is taken
F_FT_PRIMED, F_T_ACCEPTED, F_X_ALIGNED, N_MASTER_FLAGS = range(4)
# Rows of the kernel's output matrix (MasterStep fields)
(O_FORCE_COMMAND, O_F_H, O_ALPHA, O_ALPHA_DOT, O_DALPHA_DFE, O_GAMMA, O_P_OBS, O_E_OBS_GAIN, O_GAIN_DEBT,
 O_BETA, O_W_M, O_F_M, O_X_M, O_V_M, O_E_IN, O_E_OUT, O_PC_ACTIVE, N_MASTER_OUT) = range(18)
# bits of master_step_kernel's result
R_F_H_ACCEPTED, R_ENERGY_REJECTED, R_X_MEASURED = 1, 2, 4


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
    architecture: ``p_fc`` (position-computed force: F~_m = C2 F_c(t - T_b), DESIGN.md's validated
        reference) or ``four_channel`` (paper Fig. 2: F~_m = C2 F_e(t - T_b) + K_m (x_m - x_s(t - T_b))
        + B_m (V_m - V_s(t - T_b)): the measured environment force through the C2 channel of eq. 2 plus a
        position coupling to the delayed slave; the slave adds C3 F_h(t - T_f), ``slave controller.c3``).
        The channel TDPA bounds the energy the master port puts out by the slave's E_in either way.
    k_m_N_m / b_m_Ns_m: the four-channel master's position coupling K_m [N/m] and B_m [N s/m], >= 0.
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
    architecture: str = "p_fc"
    k_m_N_m: float = 300.0
    b_m_Ns_m: float = 40.0

    def __post_init__(self) -> None:
        if self.architecture not in ARCHITECTURES:
            raise MasterParamError(f"architecture must be one of {ARCHITECTURES}, got {self.architecture!r}")
        checks = (
            ("c2", self.c2, 0.0, False),
            ("beta_max_Ns_m", self.beta_max_Ns_m, 0.0, False),
            ("alpha_rate_max_per_s", self.alpha_rate_max_per_s, 0.0, True),
            ("force_limit_N", self.force_limit_N, 0.0, True),
            ("force_rate_limit_N_s", self.force_rate_limit_N_s, 0.0, True),
            ("k_m_N_m", self.k_m_N_m, 0.0, False),
            ("b_m_Ns_m", self.b_m_Ns_m, 0.0, False),
        )
        for name, value, lower, strict in checks:
            if not math.isfinite(value) or value < lower or (strict and value == lower):
                raise MasterParamError(f"{name} must be finite and {'>' if strict else '>='} {lower}, got {value}")

    @cached_property
    def packed(self) -> FloatArray:
        """The snapshot as :func:`master_step_kernel` reads it (``P_*`` indices); computed once per snapshot."""
        sc, pc, ft = self.schedule, self.passivity, self.ft
        p = np.zeros(N_PARAMS)
        p[P_KIND], p[P_ALPHA_MAX], p[P_K], p[P_FE0], p[P_FEMAX] = sc.code, sc.alpha_max, sc.k_per_N, sc.f_e0_N, sc.f_e_max_N
        p[P_ON_NORM] = float(sc.on_norm)
        p[P_METHOD], p[P_MODEL_M], p[P_MODEL_B] = pc.code, pc.model_mass_kg, pc.model_damping_Ns_m
        p[P_V_FLOOR], p[P_GAMMA_MAX], p[P_RELEASE] = pc.v_floor_m_s, pc.gamma_max_Ns_m, pc.gamma_release_s
        p[P_LOWPASS], p[P_DEADBAND], p[P_SATURATION], p[P_MAX_ABS] = ft.lowpass_hz, ft.deadband_N, ft.saturation_N, ft.max_abs_N
        p[P_C2], p[P_CH_TDPA], p[P_BETA_MAX] = self.c2, float(self.channel_tdpa), self.beta_max_Ns_m
        p[P_ALPHA_RATE], p[P_FORCE_LIMIT], p[P_FORCE_RATE] = self.alpha_rate_max_per_s, self.force_limit_N, self.force_rate_limit_N_s
        p[P_MAX_CH_POWER] = self.max_channel_power_W
        p[P_ARCHITECTURE], p[P_K_M], p[P_B_M] = ARCHITECTURES.index(self.architecture), self.k_m_N_m, self.b_m_Ns_m
        return p  # (writable: a read-only array would be another numba specialization)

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
    limit turns it into a ramp) and ``extra_damping_Ns_m`` adds a passive damping (fallback).
    ``x_s_received`` / ``v_s_received``: the delayed slave position [m] and velocity [m/s] of the
    four-channel architecture (None: nothing new, the last good ones are held; p_fc ignores them).
    ``x_m_measured``: a new measured device position sample [m] (None: none this tick, x_m integrates V_m;
    see the module docstring)."""

    f_h_raw: FloatArray | None
    v_m: FloatArray
    f_c_received: FloatArray
    f_e_received: FloatArray
    e_in_slave_received: FloatArray
    fade: float = 1.0
    slave_fade: float = 1.0
    alpha_scale: float = 1.0
    extra_damping_Ns_m: float = 0.0
    x_s_received: FloatArray | None = None
    v_s_received: FloatArray | None = None
    x_m_measured: FloatArray | None = None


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
    x_measured: bool = False  # x_m is this tick's measured position (else integrated from V_m)


@kernel
def master_step_kernel(
    p: FloatArray, st: FloatArray, flags: FloatArray,
    f_h_raw: FloatArray, has_f_h: bool, v_in: FloatArray, f_c_rx: FloatArray, has_f_c: bool,
    f_e_rx: FloatArray, has_f_e: bool, e_rx: FloatArray, has_e: bool,
    x_s_rx: FloatArray, has_x_s: bool, v_s_rx: FloatArray, has_v_s: bool, x_meas: FloatArray, has_x_meas: bool,
    fade: float, slave_fade: float, alpha_scale: float, extra_damping_Ns_m: float,
    first: bool, now_s: float, dt: float, out: FloatArray,
) -> int:
    """One master control tick (steps 1-5 of the module docstring), over the state matrix ``st``
    (``S_*`` rows x n_dof, updated in place) and ``flags`` (``F_*``), with the packed parameters ``p``
    (``P_*``). Writes the ``O_*`` rows of ``out``; returns ``R_*`` bits.

    Inputs: ``f_h_raw`` the newest handle sample (``has_f_h`` False: none, hold the output), ``v_in`` V_m
    [m/s] (zeros when not finite/absurd), the received F_c, F_e [N], x_s [m], V_s [m/s] (``has_*`` False or
    not finite: hold the last good one) and the slave's E_in [J] (``has_e``: a sample to check and take),
    ``x_meas`` a new measured device position [m] (``has_x_meas`` False, not finite or absurd: integrate
    V_m instead; the first one taken fixes the offset ``S_X_OFFSET`` so x_m continues), the supervisor's
    factors (already clipped to their ranges), ``first`` (no previous alpha), ``now_s`` the controller's
    clock for the energy power bound [s], ``dt`` the time this tick spans [s].
    """
    n = st.shape[1]
    result = 0
    # 1. F_h (eq. 1's handle force), conditioned; a rejected sample keeps the last output
    if has_f_h and ft_condition_kernel(f_h_raw, st[S_FT_BIAS], st[S_FT_FILTERED], st[S_FT_OUTPUT],
                                       flags[F_FT_PRIMED:F_FT_PRIMED + 1], p[P_LOWPASS], p[P_DEADBAND],
                                       p[P_SATURATION], p[P_MAX_ABS], dt):
        result |= R_F_H_ACCEPTED
    f_h = st[S_FT_OUTPUT]
    v = out[O_V_M]
    ok = within_bound(v_in, _ABSURD)
    for i in range(n):
        v[i] = v_in[i] if ok else 0.0  # never integrate garbage
    # 2. alpha(F~_e) (eq. 3), rate-limited; alpha_dot for eq. 9
    if has_f_e and within_bound(f_e_rx, _ABSURD):
        st[S_F_E_HELD, :] = f_e_rx
    f_e = st[S_F_E_HELD] * slave_fade if slave_fade != 1.0 else st[S_F_E_HELD]
    alpha, alpha_dot = out[O_ALPHA], out[O_ALPHA_DOT]
    alpha_kernel(int(p[P_KIND]), p[P_ALPHA_MAX], p[P_K], p[P_FE0], p[P_FEMAX], p[P_ON_NORM] != 0.0, f_e, alpha,
                 out[O_DALPHA_DFE])
    prev = st[S_ALPHA]
    step_max = p[P_ALPHA_RATE] * dt
    for i in range(n):
        target = alpha[i] * alpha_scale if alpha_scale != 1.0 else alpha[i]
        if first:
            alpha[i], alpha_dot[i] = target, 0.0
        else:
            a = prev[i] + min(max(target - prev[i], -step_max), step_max)
            alpha[i], alpha_dot[i] = a, (a - prev[i]) / dt
        prev[i] = alpha[i]
    # 3. F~_m = C2 F_c(t - T_b) with the master-side channel TDPA; a physical bound on how fast the slave's
    # input energy can grow rejects bogus energy packets
    if has_e and not energy_receive(st[S_E_IN_REMOTE], flags[F_T_ACCEPTED:F_T_ACCEPTED + 1], e_rx, now_s,
                                    p[P_MAX_CH_POWER]):
        result |= R_ENERGY_REJECTED
    if has_f_c and within_bound(f_c_rx, _ABSURD):
        st[S_F_C_HELD, :] = f_c_rx
    if has_x_s and within_bound(x_s_rx, _ABSURD):
        st[S_X_S_HELD, :] = x_s_rx
    if has_v_s and within_bound(v_s_rx, _ABSURD):
        st[S_V_S_HELD, :] = v_s_rx
    if p[P_ARCHITECTURE] != 0.0:
        # four-channel (paper Fig. 2): C2 F_e(t - T_b) plus the position coupling to the delayed slave; stale
        # slave data fades the whole rendered force out (a held x_s must not pull the device)
        rendered = np.empty(n)
        for i in range(n):
            rendered[i] = (p[P_C2] * st[S_F_E_HELD, i] + p[P_K_M] * (st[S_X_M, i] - st[S_X_S_HELD, i])
                           + p[P_B_M] * (v[i] - st[S_V_S_HELD, i]))
        if slave_fade != 1.0:
            for i in range(n):
                rendered[i] *= slave_fade
        gain = 1.0
    else:
        # P-Fc: C2 F_c(t - T_b)
        rendered = st[S_F_C_HELD] * slave_fade if slave_fade != 1.0 else st[S_F_C_HELD]
        gain = p[P_C2]
    f_m = out[O_F_M]
    master_channel_kernel(st[S_E_IN], st[S_E_OUT], st[S_E_IN_REMOTE], rendered, v, gain, p[P_CH_TDPA] != 0.0,
                          p[P_BETA_MAX], dt, f_m, out[O_BETA])
    # 4. gamma: the gain-port passivity controller (eq. 5, 9 or 10-11)
    gain_port_kernel(int(p[P_METHOD]), p[P_MODEL_M], p[P_MODEL_B], p[P_V_FLOOR], p[P_GAMMA_MAX], p[P_RELEASE],
                     st[S_GAMMA], st[S_DEBT], st[S_E_OBS], f_h, v, f_m, alpha, alpha_dot, dt, out[O_P_OBS])
    # 5. u = alpha F_h - F~_m - gamma V_m (eq. 6), then fade, force-rate limit and saturation
    du_max = p[P_FORCE_RATE] * dt
    limit = p[P_FORCE_LIMIT]
    u_prev = st[S_U_PREV]
    measured = has_x_meas and within_bound(x_meas, _ABSURD)
    if measured:
        result |= R_X_MEASURED
        if flags[F_X_ALIGNED] == 0.0:  # the first sample: x_m continues from the integrated value
            for i in range(n):
                st[S_X_OFFSET, i] = x_meas[i] - (st[S_X_M, i] + v[i] * dt)
            flags[F_X_ALIGNED] = 1.0
    for i in range(n):
        g = st[S_GAMMA, i]
        u = alpha[i] * f_h[i] - f_m[i] - (g + extra_damping_Ns_m if extra_damping_Ns_m != 0.0 else g) * v[i]
        if fade != 1.0:
            u = u * fade
        u = min(max(u, u_prev[i] - du_max), u_prev[i] + du_max)
        u = min(max(u, -limit), limit)
        u_prev[i] = u
        if measured:
            st[S_X_M, i] = x_meas[i] - st[S_X_OFFSET, i]
        else:
            st[S_X_M, i] += v[i] * dt
        out[O_FORCE_COMMAND, i] = u
        out[O_F_H, i] = f_h[i]
        out[O_GAMMA, i] = g
        out[O_E_OBS_GAIN, i] = st[S_E_OBS, i]
        out[O_GAIN_DEBT, i] = st[S_DEBT, i]
        out[O_W_M, i] = st[S_E_IN_REMOTE, i] - st[S_E_OUT, i]
        out[O_X_M, i] = st[S_X_M, i]
        out[O_E_IN, i] = st[S_E_IN, i]
        out[O_E_OUT, i] = st[S_E_OUT, i]
        out[O_PC_ACTIVE, i] = 1.0 if g > 0.0 else 0.0
    return result


@dataclass
class MasterController:
    """Stateful master controller for ``n_dof`` axes at period ``dt`` [s].

    The state lives in one matrix (``S_*`` rows) that :func:`master_step_kernel` updates in place; the
    attributes (``x_m``, ``alpha``, ``ft.bias``, ``channel.e_in``, ...) are views of its rows (copy one to
    keep a value). Step results are fresh arrays."""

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
    state: FloatArray = field(init=False, repr=False)
    flags: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.n_dof < 1:
            raise MasterParamError("n_dof must be >= 1")
        if not (math.isfinite(self.dt) and self.dt > 0.0):
            raise MasterParamError(f"dt must be > 0, got {self.dt}")
        n = self.n_dof
        st = self.state = np.zeros((N_MASTER_STATE, n))
        self.flags = np.zeros(N_MASTER_FLAGS)
        self.ft = FTConditioner(n)
        self.ft.bias, self.ft._filtered, self.ft.output = st[S_FT_BIAS], st[S_FT_FILTERED], st[S_FT_OUTPUT]
        self.ft._primed = self.flags[F_FT_PRIMED:F_FT_PRIMED + 1]
        self.gain_port = GainPortState(n)
        self.gain_port.gamma, self.gain_port.debt_J, self.gain_port.e_obs_J = st[S_GAMMA], st[S_DEBT], st[S_E_OBS]
        self.channel = PortEnergyCounter(n)
        self.channel.e_in, self.channel.e_out, self.channel.e_in_remote = st[S_E_IN], st[S_E_OUT], st[S_E_IN_REMOTE]
        self.channel.t_accepted_s = self.flags[F_T_ACCEPTED:F_T_ACCEPTED + 1]
        self.x_m, self.alpha, self.u_prev = st[S_X_M], st[S_ALPHA], st[S_U_PREV]
        # last well-formed slave forces received (a malformed sample is not used; the last good one is held)
        self.f_c_held, self.f_e_held = st[S_F_C_HELD], st[S_F_E_HELD]

    @property
    def time_s(self) -> float:
        """Controller time [s]: the nominal periods integrated so far times dt (the channel power bound's
        clock; equals ``ticks * dt`` when no tick was missed)."""
        return self.elapsed * self.dt

    def step(self, params: MasterParams, inputs: MasterInputs, elapsed_ticks: int = 1) -> MasterStep:
        """One control tick (:func:`master_step_kernel`). ``elapsed_ticks``: nominal periods since the
        previous step (>= 1; 2 when the timer skipped one period); the step integrates over
        ``elapsed_ticks * dt`` with its inputs held (zero-order hold, as the device saw the previous command)."""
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
        n = self.n_dof
        has_f_h = inputs.f_h_raw is not None
        f_h_raw, shape_ok = _input(inputs.f_h_raw, n) if has_f_h else (np.zeros(n), False)
        if has_f_h and not shape_ok:
            self.ft.rejected += 1
            has_f_h = False
        v_in, _ = _input(inputs.v_m, n)
        f_c_rx, has_f_c = _input(inputs.f_c_received, n)
        f_e_rx, has_f_e = _input(inputs.f_e_received, n)
        e_rx, has_e = _input(inputs.e_in_slave_received, n)
        x_s_rx, has_x_s = _input(inputs.x_s_received, n) if inputs.x_s_received is not None else (v_in, False)
        v_s_rx, has_v_s = _input(inputs.v_s_received, n) if inputs.v_s_received is not None else (v_in, False)
        x_meas, has_x_meas = _input(inputs.x_m_measured, n) if inputs.x_m_measured is not None else (v_in, False)
        out = np.empty((N_MASTER_OUT, n))
        result = master_step_kernel(
            params.packed, self.state, self.flags, f_h_raw, has_f_h, v_in, f_c_rx, has_f_c, f_e_rx, has_f_e,
            e_rx, has_e, x_s_rx, has_x_s, v_s_rx, has_v_s, x_meas, has_x_meas, _factor(inputs.fade), _factor(inputs.slave_fade), _factor(inputs.alpha_scale),
            _factor(inputs.extra_damping_Ns_m, _MAX_EXTRA_DAMPING_NS_M), self.ticks == 0, self.time_s, float(dt), out,
        )
        accepted = bool(result & R_F_H_ACCEPTED)
        if has_f_h and not accepted:
            self.ft.rejected += 1
        if result & R_ENERGY_REJECTED or not has_e:
            self.channel.rejected += 1
        self.ticks += 1
        self.elapsed += elapsed_ticks
        return MasterStep(
            force_command=out[O_FORCE_COMMAND],
            f_h=out[O_F_H],
            f_h_accepted=accepted,
            alpha=out[O_ALPHA],
            alpha_dot=out[O_ALPHA_DOT],
            dalpha_dfe=out[O_DALPHA_DFE],
            gamma=out[O_GAMMA],
            p_obs=out[O_P_OBS],
            e_obs_gain=out[O_E_OBS_GAIN],
            gain_debt=out[O_GAIN_DEBT],
            beta=out[O_BETA],
            w_m=out[O_W_M],
            f_m=out[O_F_M],
            x_m=out[O_X_M],
            v_m=out[O_V_M],
            e_in=out[O_E_IN],
            e_out=out[O_E_OUT],
            pc_active=out[O_PC_ACTIVE] > 0.0,
            x_measured=bool(result & R_X_MEASURED),
        )


def warm_up(n_dof: int) -> None:
    """Compile :func:`master_step_kernel` and the energy check for the node's call types, or load them from
    the on-disk cache, on a throwaway controller: a node calls this before its timer starts, so its first
    control tick does not pay for it."""
    ctl = MasterController(n_dof)
    zero = np.zeros(n_dof)
    ctl.step(MasterParams(), MasterInputs(zero.copy(), zero.copy(), zero.copy(), zero.copy(), zero.copy()))
    ctl.step(MasterParams(), MasterInputs(None, zero.copy(), zero.copy(), zero.copy(), zero.copy(), fade=0.5))
    ctl.step(MasterParams(), MasterInputs(None, zero.copy(), zero.copy(), zero.copy(), zero.copy(),
                                          x_m_measured=zero.copy()))
    ctl.channel.plausible(zero.copy(), 0.001, 1e4)
