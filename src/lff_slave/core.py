"""ROS-free slave side: P-Fc slave controller with the slave side of the channel TDPA, and the virtual
slave (a mass) and virtual environment (a wall) of the bundled simulation (paper Sec. 2.2: a 2 kg
virtual mass against a 1200 N/m virtual wall).

Slave controller: F_c = K_p (x_cmd - x_s) + K_d (v_cmd - v_s), with x_cmd, v_cmd the delayed master
position and velocity. Channel TDPA, slave side: the energy the slave port puts out (F_c V_s > 0) may
never exceed the master's input energy received, E_in^M(t - T_f), plus a small initial budget E0 (a
strict PC would deadlock from rest: no slave motion, no master input energy). The PC limits the force
to what the budget allows this tick, which is the same as moving the position reference toward the
slave (an admittance-type PC): the slave drifts toward x_cmd only as far as the budget allows, so
position drift is compensated inside the budget.

The PC's reference shift is kept (issue 6): the controller holds an applied reference x_app that
follows x_cmd by at most (|v_cmd| + ``catchup_velocity_m_s``) dt per tick, and a tick the PC limits moves
x_app back to the reference equivalent to the force it allowed. Without that memory (the earlier
implementation) the full K_p (x_cmd - x_s) came back every tick: with an error the budget cannot pay
(a burst of delayed master packets at the end of a delay spike puts x_cmd tens of mm ahead) F_c
switched between 0 (slave moving out: limited) and the full force (slave pushed back by the wall: not
limited) at the control rate. With it, the force stays continuous, the drift x_cmd - x_app is paid off
at the catch-up velocity only as the budget allows, and a jump of x_cmd (burst, link back after a gap)
becomes a ramp. In normal streaming x_cmd advances by v_cmd dt per packet, so the bound does not act
and the applied reference is x_cmd itself.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from lff_channel.tdpn import PortEnergyCounter

__all__ = [
    "SlaveParamError",
    "SlaveControllerParams",
    "SlaveController",
    "SlaveStep",
    "VirtualSlaveParams",
    "VirtualWallParams",
    "VirtualSlave",
    "wall_force",
]

FloatArray = NDArray[np.float64]

# the applied reference follows an increment of x_cmd of up to this many ticks of |v_cmd| at once
FOLLOW_TICKS = 5.0


class SlaveParamError(ValueError):
    """Slave parameters out of range."""


def _require(ok: bool, message: str) -> None:
    if not ok:
        raise SlaveParamError(message)


@dataclass(frozen=True)
class SlaveControllerParams:
    """kp_N_m: position gain K_p [N/m]; kd_Ns_m: velocity gain K_d [N s/m]; tdpa: slave-side channel
    PC on; e0_J: initial energy budget [J]; force_limit_N: bound of |F_c| [N]; max_channel_power_W:
    received master energy growing faster than this is rejected as bogus [W]; catchup_velocity_m_s:
    the applied reference x_app moves toward x_cmd by at most (|v_cmd| + this) dt per tick [m/s]."""

    kp_N_m: float = 2500.0
    kd_Ns_m: float = 40.0
    tdpa: bool = True
    e0_J: float = 0.05
    force_limit_N: float = 200.0
    max_channel_power_W: float = 1e4
    catchup_velocity_m_s: float = 0.05

    def __post_init__(self) -> None:
        for name in ("kp_N_m", "kd_Ns_m", "e0_J"):
            value = getattr(self, name)
            _require(bool(np.isfinite(value)) and value >= 0.0, f"{name} must be finite and >= 0, got {value}")
        _require(self.force_limit_N > 0.0, f"force_limit_N must be > 0, got {self.force_limit_N}")
        v = self.catchup_velocity_m_s
        _require(bool(np.isfinite(v)) and v > 0.0, f"catchup_velocity_m_s must be finite and > 0, got {v}")


@dataclass(frozen=True)
class SlaveStep:
    f_c: FloatArray  # coupling force applied to the slave [N]
    w_s: FloatArray  # slave-side observer E_in^M(received) + E0 - E_out^S [J]
    limited: NDArray[np.bool_]  # the PC reduced the force this tick
    x_ref: FloatArray  # position reference equivalent to the applied force [m]
    x_app: FloatArray  # applied position reference kept for the next tick (rate-bounded, PC-shifted) [m]


@dataclass
class SlaveController:
    n_dof: int
    energy: PortEnergyCounter = field(init=False)
    # applied position reference; None until the first step (which takes x_cmd as it is)
    x_app: FloatArray | None = field(init=False, default=None)
    _x_cmd_prev: FloatArray | None = field(init=False, default=None, repr=False)

    def __post_init__(self) -> None:
        self.energy = PortEnergyCounter(self.n_dof)

    def reset(self) -> None:
        self.energy.reset()
        self.x_app = None
        self._x_cmd_prev = None

    def receive_master_energy(self, params: SlaveControllerParams, e_in_master: FloatArray, now_s: float) -> None:
        """Take the master's E_in^M from a received packet (bogus growth beyond the power bound is ignored)."""
        self.energy.receive(e_in_master, now_s=now_s, max_power_W=params.max_channel_power_W)

    def step(
        self,
        params: SlaveControllerParams,
        *,
        x_cmd: FloatArray,
        v_cmd: FloatArray,
        x_s: FloatArray,
        v_s: FloatArray,
        dt: float,
        fade: float = 1.0,
    ) -> SlaveStep:
        """One tick; ``fade`` (0..1, safety supervisor) scales the force before the PC and the energy
        booking, so the port books the force that actually acts.

        The applied reference x_app moves toward ``x_cmd`` by at most (|v_cmd| + catch-up velocity) dt
        (exactly ``x_cmd`` when that bound does not act); a tick the PC limits stores the reference
        equivalent to the allowed (unfaded) force, so the shift persists instead of the full error
        returning next tick."""
        x_prev = self.x_app
        budget = np.maximum(self.energy.observer() + params.e0_J, 0.0) if params.tdpa else None
        if x_prev is None:
            x_des = x_cmd
        else:
            # follow this tick's increment of x_cmd as far as v_cmd confirms it (up to FOLLOW_TICKS ticks of
            # |v_cmd|: several packets delivered in one tick, a slave loop slower than the master's), then
            # close the rest at the catch-up rate
            inc = x_cmd - self._x_cmd_prev
            a = np.abs(v_cmd) * (FOLLOW_TICKS * dt)
            u = np.minimum(np.maximum(inc, -a), a)
            gap = x_cmd - x_prev - u
            c = params.catchup_velocity_m_s * dt
            if budget is not None:
                # drift is paid off only inside the budget: full rate with E0 or more left, none when empty
                c = c * (np.minimum(budget, params.e0_J) / params.e0_J if params.e0_J > 0.0 else (budget > 0.0))
            bound = np.abs(gap) > c
            # x_cmd itself where the bound does not act (bit-identical to the unbounded reference)
            x_des = np.where(bound, x_prev + u + np.clip(gap, -c, c), x_cmd) if True in bound.tolist() else x_cmd
        self._x_cmd_prev = np.array(x_cmd, dtype=np.float64)
        damping = params.kd_Ns_m * (v_cmd - v_s)
        f_c = params.kp_N_m * (x_des - x_s) + damping
        f_c = np.minimum(np.maximum(f_c, -params.force_limit_N), params.force_limit_N)
        if fade < 1.0:
            f_c = f_c * max(fade, 0.0)
        x_app = x_des
        if budget is not None:
            out_J = f_c * v_s * dt
            limited = out_J > budget
            if True in limited.tolist():  # (the where's are the same f_c when nothing is limited)
                safe_v = np.where(limited, v_s, 1.0)  # limited implies v_s != 0
                f_c = np.where(limited, budget / (safe_v * dt), f_c)
                if params.kp_N_m > 0.0:
                    # limited implies f_c != 0 before the PC, so fade > 0: the unfaded allowed force
                    f_unfaded = f_c / fade if fade < 1.0 else f_c
                    x_app = np.where(limited, x_s + (f_unfaded - damping) / params.kp_N_m, x_des)
        else:
            limited = np.zeros(self.n_dof, dtype=bool)
        self.x_app = np.array(x_app, dtype=np.float64)
        # power into the channel at the slave port: -F_c V_s
        self.energy.account(-f_c * v_s, dt)
        kp = params.kp_N_m if params.kp_N_m > 0.0 else 1.0
        x_ref = x_s + (f_c - damping) / kp
        return SlaveStep(f_c=f_c, w_s=self.energy.observer() + params.e0_J, limited=limited, x_ref=x_ref,
                         x_app=self.x_app)


@dataclass(frozen=True)
class VirtualSlaveParams:
    mass_kg: float = 2.0
    damping_Ns_m: float = 0.0

    def __post_init__(self) -> None:
        _require(self.mass_kg > 0.0, f"slave mass must be > 0, got {self.mass_kg}")
        _require(self.damping_Ns_m >= 0.0, f"slave damping must be >= 0, got {self.damping_Ns_m}")


@dataclass(frozen=True)
class VirtualWallParams:
    """A unilateral spring-damper wall along +x at ``position_m`` (only pushes, never pulls)."""

    position_m: float = 0.2
    stiffness_N_m: float = 1200.0
    damping_Ns_m: float = 0.0
    enabled: bool = True

    def __post_init__(self) -> None:
        _require(self.stiffness_N_m >= 0.0, f"wall stiffness must be >= 0, got {self.stiffness_N_m}")
        _require(self.damping_Ns_m >= 0.0, f"wall damping must be >= 0, got {self.damping_Ns_m}")


def wall_force(params: VirtualWallParams, x_s: FloatArray, v_s: FloatArray) -> FloatArray:
    """Force the slave applies to the wall, F_e >= 0 on axis 0 (+ when pushing into the wall)."""
    f_e = np.zeros(x_s.shape, x_s.dtype)
    if params.enabled:
        pen = x_s[..., 0] - params.position_m
        f = params.stiffness_N_m * pen + params.damping_Ns_m * v_s[..., 0]
        f_e[..., 0] = np.where(pen > 0.0, np.maximum(f, 0.0), 0.0)
    return f_e


@dataclass
class VirtualSlave:
    """Virtual slave mass: M_s dV_s/dt = F_c - F_e - b_s V_s (semi-implicit Euler)."""

    n_dof: int
    x: FloatArray = field(init=False)
    v: FloatArray = field(init=False)

    def __post_init__(self) -> None:
        self.x = np.zeros(self.n_dof)
        self.v = np.zeros(self.n_dof)

    def step(self, params: VirtualSlaveParams, f_c: FloatArray, f_e: FloatArray, dt: float) -> None:
        a = (f_c - f_e - params.damping_Ns_m * self.v) / params.mass_kg
        self.v = self.v + a * dt
        self.x = self.x + self.v * dt
