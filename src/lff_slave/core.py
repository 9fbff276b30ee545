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

Pose-command slave (issue 14, docs/hardware.md): a robot behind its own Cartesian impedance controller
takes a position reference, not a force. The slave then runs the same step with K_d = 0 and C3 = 0, and
sends ``x_ref`` = x_s + F_c / K_p, the reference whose spring K_p (x_ref - x_s) is exactly the force the
PC allowed (x_app where neither the fade nor the force bound acts). With K_p set to the robot's
stiffness, the robot's spring renders what the slave-side TDPA booked, and its damping D_r V_s only
dissipates: the port stays inside the same energy bound as the force mode. :func:`impedance_plant_step_kernel`
simulates such a robot (sim mode, offline lockstep, the live tests' stand-in robot).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from lff_common.jit import kernel
from lff_common.tdpn import PortEnergyCounter, energy_account

__all__ = [
    "FOLLOW_TICKS",
    "SlaveParamError",
    "SlaveControllerParams",
    "SlaveController",
    "SlaveStep",
    "VirtualSlaveParams",
    "VirtualWallParams",
    "VirtualSlave",
    "plant_step_kernel",
    "impedance_plant_step_kernel",
    "IMPEDANCE_SUBSTEPS",
    "slave_step_kernel",
    "wall_force",
    "wall_force_kernel",
    "warm_up",
]

FloatArray = NDArray[np.float64]

# the applied reference follows an increment of x_cmd of up to this many ticks of |v_cmd| at once
FOLLOW_TICKS = 5.0
# the simulated robot's impedance controller runs this many times per slave tick (a robot's inner loop
# is faster than the teleoperation loop; 4 kHz against 1 kHz)
IMPEDANCE_SUBSTEPS = 4


class SlaveParamError(ValueError):
    """Slave parameters out of range."""


def _require(ok: bool, message: str) -> None:
    if not ok:
        raise SlaveParamError(message)


@kernel
def _fmax(a: float, b: float) -> float:
    """np.maximum of two scalars (a NaN propagates)."""
    if math.isnan(a) or a >= b:
        return a
    return b


@kernel
def _fmin(a: float, b: float) -> float:
    """np.minimum of two scalars (a NaN propagates)."""
    if math.isnan(a) or a <= b:
        return a
    return b


@dataclass(frozen=True)
class SlaveControllerParams:
    """kp_N_m: position gain K_p [N/m]; kd_Ns_m: velocity gain K_d [N s/m]; tdpa: slave-side channel
    PC on; e0_J: initial energy budget [J]; force_limit_N: bound of |F_c| [N]; max_channel_power_W:
    received master energy growing faster than this is rejected as bogus [W]; catchup_velocity_m_s:
    the applied reference x_app moves toward x_cmd by at most (|v_cmd| + this) dt per tick [m/s];
    pose_command: the robot takes the reference x_ref (pose-command slave): K_d and C3 are not used (the
    robot's impedance damping acts instead; see the module docstring)."""

    kp_N_m: float = 2500.0
    kd_Ns_m: float = 40.0
    tdpa: bool = True
    e0_J: float = 0.05
    force_limit_N: float = 200.0
    max_channel_power_W: float = 1e4
    catchup_velocity_m_s: float = 0.05
    c3: float = 0.0
    pose_command: bool = False

    @property
    def kd_applied(self) -> float:
        """K_d as the step uses it (0 for a pose-command slave)."""
        return 0.0 if self.pose_command else self.kd_Ns_m

    def __post_init__(self) -> None:
        for name in ("kp_N_m", "kd_Ns_m", "e0_J"):
            value = getattr(self, name)
            _require(bool(np.isfinite(value)) and value >= 0.0, f"{name} must be finite and >= 0, got {value}")
        _require(self.force_limit_N > 0.0, f"force_limit_N must be > 0, got {self.force_limit_N}")
        v = self.catchup_velocity_m_s
        _require(bool(np.isfinite(v)) and v > 0.0, f"catchup_velocity_m_s must be finite and > 0, got {v}")
        _require(bool(np.isfinite(self.c3)) and self.c3 >= 0.0, f"c3 must be finite and >= 0, got {self.c3}")
        if self.pose_command:
            _require(self.kp_N_m > 0.0, "a pose-command slave needs kp_N_m > 0 (the robot's impedance stiffness)")
            _require(self.c3 == 0.0, "a pose-command slave renders no force feedforward: c3 must be 0")


@dataclass(frozen=True)
class SlaveStep:
    f_c: FloatArray  # coupling force applied to the slave [N]
    w_s: FloatArray  # slave-side observer E_in^M(received) + E0 - E_out^S [J]
    limited: NDArray[np.bool_]  # the PC reduced the force this tick
    x_ref: FloatArray  # position reference equivalent to the applied force [m]
    x_app: FloatArray  # applied position reference kept for the next tick (rate-bounded, PC-shifted) [m]


@kernel
def slave_step_kernel(
    x_app: FloatArray, x_cmd_prev: FloatArray, has_prev: FloatArray,
    e_in: FloatArray, e_out: FloatArray, e_in_remote: FloatArray,
    x_cmd: FloatArray, v_cmd: FloatArray, x_s: FloatArray, v_s: FloatArray, f_h_cmd: FloatArray,
    kp: float, kd: float, tdpa: bool, e0: float, force_limit: float, catchup_velocity: float, c3: float,
    dt: float, fade: float,
    f_c: FloatArray, w_s: FloatArray, limited: FloatArray, x_ref: FloatArray,
) -> None:
    """One tick of the P-Fc slave with the slave side of the channel TDPA (see the module docstring).

    State, updated in place: ``x_app`` the applied reference [m], ``x_cmd_prev`` the previous tick's
    x_cmd [m], ``has_prev[0]`` 1.0 once a tick has run (0.0: this tick takes x_cmd as it is), the port's
    cumulative energies ``e_in``, ``e_out`` [J] (booked) and ``e_in_remote`` (E_in^M received, read).
    Inputs: ``x_cmd``, ``v_cmd`` delayed master position [m] and velocity [m/s], ``x_s``, ``v_s`` the
    slave's [m], [m/s], ``f_h_cmd`` the delayed operator force F_h(t - T_f) [N] (four-channel);
    K_p ``kp`` [N/m], K_d ``kd`` [N s/m], ``tdpa`` slave PC on, ``e0`` initial
    budget E0 [J], ``force_limit`` bound of |F_c| [N], ``catchup_velocity`` [m/s], ``c3`` the force
    feedforward gain C3 (F_c gains C3 F_h(t - T_f); 0 in P-Fc), ``dt`` [s], ``fade``
    (0..1, scales the force before the PC and the booking). Outputs (written): ``f_c`` F_c [N],
    ``w_s`` observer E_in^M + E0 - E_out^S after the booking [J], ``limited`` 1.0 where the PC reduced
    the force, ``x_ref`` reference equivalent to the applied force [m]. No output may alias an input.
    """
    first = has_prev[0] == 0.0
    c0 = catchup_velocity * dt
    a_scale = FOLLOW_TICKS * dt
    kp_ref = kp if kp > 0.0 else 1.0
    for i in range(x_cmd.shape[0]):
        # budget of the slave-side PC: max(E_in^M(received) - E_out^S + E0, 0)
        budget = _fmax(e_in_remote[i] - e_out[i] + e0, 0.0)
        xc = x_cmd[i]
        if first:
            x_des = xc
        else:
            # follow this tick's increment of x_cmd as far as v_cmd confirms it (up to FOLLOW_TICKS ticks of
            # |v_cmd|: several packets delivered in one tick, a slave loop slower than the master's), then
            # close the rest at the catch-up rate
            x_prev = x_app[i]
            inc = xc - x_cmd_prev[i]
            a = abs(v_cmd[i]) * a_scale
            u = _fmin(_fmax(inc, -a), a)
            gap = xc - x_prev - u
            c = c0
            if tdpa:
                # drift is paid off only inside the budget: full rate with E0 or more left, none when empty
                if e0 > 0.0:
                    c = c * (_fmin(budget, e0) / e0)
                else:
                    c = c * (1.0 if budget > 0.0 else 0.0)
            # x_cmd itself where the bound does not act (bit-identical to the unbounded reference)
            x_des = x_prev + u + _fmin(_fmax(gap, -c), c) if abs(gap) > c else xc
        x_cmd_prev[i] = xc
        # the part of F_c that is not the position term: K_d (v_cmd - V_s) (+ C3 F_h(t - T_f), four-channel)
        damping = kd * (v_cmd[i] - v_s[i])
        if c3 != 0.0:
            damping += c3 * f_h_cmd[i]
        f = kp * (x_des - x_s[i]) + damping
        f = _fmin(_fmax(f, -force_limit), force_limit)
        if fade < 1.0:
            f = f * _fmax(fade, 0.0)
        xa = x_des
        lim = 0.0
        if tdpa:
            vs = v_s[i]
            if f * vs * dt > budget:  # the output energy this tick exceeds the budget
                lim = 1.0
                f = budget / (vs * dt)  # limited implies v_s != 0
                if kp > 0.0:
                    # limited implies f_c != 0 before the PC, so fade > 0: the unfaded allowed force
                    f_unfaded = f / fade if fade < 1.0 else f
                    xa = x_s[i] + (f_unfaded - damping) / kp
        x_app[i] = xa
        f_c[i] = f
        limited[i] = lim
        x_ref[i] = x_s[i] + (f - damping) / kp_ref
        w_s[i] = -f * v_s[i]  # power into the channel at the slave port: -F_c V_s (booked below)
    has_prev[0] = 1.0
    energy_account(e_in, e_out, w_s, dt)
    for i in range(x_cmd.shape[0]):
        w_s[i] = e_in_remote[i] - e_out[i] + e0


@dataclass
class SlaveController:
    """P-Fc slave controller with the slave-side channel PC. The state arrays (``x_app``, the energy
    counter's) are live, updated in place by :func:`slave_step_kernel`; :meth:`step` returns copies."""

    n_dof: int
    energy: PortEnergyCounter = field(init=False)
    # applied position reference [m] (meaningful once ``has_prev[0]`` is 1: the first step takes x_cmd as it is)
    x_app: FloatArray = field(init=False)
    x_cmd_prev: FloatArray = field(init=False, repr=False)
    has_prev: FloatArray = field(init=False, repr=False)  # 1-element flag, 0.0 or 1.0

    def __post_init__(self) -> None:
        self.energy = PortEnergyCounter(self.n_dof)
        self.x_app = np.zeros(self.n_dof)
        self.x_cmd_prev = np.zeros(self.n_dof)
        self.has_prev = np.zeros(1)

    def reset(self) -> None:
        self.energy.reset()
        for a in (self.x_app, self.x_cmd_prev, self.has_prev):
            a[:] = 0.0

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
        f_h_cmd: FloatArray | None = None,
    ) -> SlaveStep:
        """One tick; ``fade`` (0..1, safety supervisor) scales the force before the PC and the energy
        booking, so the port books the force that actually acts.

        The applied reference x_app moves toward ``x_cmd`` by at most (|v_cmd| + catch-up velocity) dt
        (exactly ``x_cmd`` when that bound does not act); a tick the PC limits stores the reference
        equivalent to the allowed (unfaded) force, so the shift persists instead of the full error
        returning next tick. ``f_h_cmd``: the delayed operator force of the four-channel architecture
        (None: zeros; it only acts with ``params.c3`` > 0). The returned arrays are new (not the
        controller's state)."""
        n = self.n_dof
        f_h = np.zeros(n) if f_h_cmd is None else f_h_cmd
        args = [np.ascontiguousarray(a, dtype=np.float64) for a in (x_cmd, v_cmd, x_s, v_s, f_h)]
        for name, a in zip(("x_cmd", "v_cmd", "x_s", "v_s", "f_h_cmd"), args):
            if a.shape != (n,):
                raise ValueError(f"{name} must have shape ({n},), got {a.shape}")
        f_c, w_s, limited, x_ref = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
        e = self.energy
        slave_step_kernel(
            self.x_app, self.x_cmd_prev, self.has_prev, e.e_in, e.e_out, e.e_in_remote, *args,
            float(params.kp_N_m), float(params.kd_applied), bool(params.tdpa), float(params.e0_J),
            float(params.force_limit_N), float(params.catchup_velocity_m_s), float(params.c3), float(dt), float(fade),
            f_c, w_s, limited, x_ref,
        )
        return SlaveStep(f_c=f_c, w_s=w_s, limited=limited > 0.0, x_ref=x_ref, x_app=self.x_app.copy())


@dataclass(frozen=True)
class VirtualSlaveParams:
    """mass_kg, damping_Ns_m: the virtual slave; impedance_damping_Ns_m: D_r of its simulated impedance
    controller (pose-command slave; the stiffness is the controller's K_p)."""

    mass_kg: float = 2.0
    damping_Ns_m: float = 0.0
    impedance_damping_Ns_m: float = 40.0

    def __post_init__(self) -> None:
        _require(self.mass_kg > 0.0, f"slave mass must be > 0, got {self.mass_kg}")
        _require(self.damping_Ns_m >= 0.0, f"slave damping must be >= 0, got {self.damping_Ns_m}")
        _require(self.impedance_damping_Ns_m >= 0.0,
                 f"impedance damping must be >= 0, got {self.impedance_damping_Ns_m}")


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


@kernel
def wall_force_kernel(x_s: FloatArray, v_s: FloatArray, position: float, stiffness: float, damping: float,
                      enabled: bool, f_e: FloatArray) -> None:
    """Force the slave applies to the wall into ``f_e`` [N]: on axis 0, F_e = max(k pen + b V_s, 0) while
    pen = x_s - ``position`` [m] > 0 (``stiffness`` k [N/m], ``damping`` b [N s/m]), else 0; 0 on the
    other axes and when not ``enabled``."""
    for i in range(f_e.shape[0]):
        f_e[i] = 0.0
    if enabled:
        pen = x_s[0] - position
        if pen > 0.0:
            f_e[0] = _fmax(stiffness * pen + damping * v_s[0], 0.0)


def wall_force(params: VirtualWallParams, x_s: FloatArray, v_s: FloatArray) -> FloatArray:
    """Force the slave applies to the wall, F_e >= 0 on axis 0 (+ when pushing into the wall), a new
    array shaped like ``x_s`` (one vector of n axes)."""
    x = np.ascontiguousarray(x_s, dtype=np.float64)
    v = np.ascontiguousarray(v_s, dtype=np.float64)
    if x.ndim != 1 or v.shape != x.shape:
        raise ValueError(f"x_s and v_s must be vectors of the same shape, got {x.shape} and {v.shape}")
    f_e = np.empty(x.shape)
    wall_force_kernel(x, v, float(params.position_m), float(params.stiffness_N_m), float(params.damping_Ns_m),
                      bool(params.enabled), f_e)
    return f_e


@kernel
def plant_step_kernel(x: FloatArray, v: FloatArray, f_c: FloatArray, f_e: FloatArray, mass: float, damping: float,
                      dt: float) -> None:
    """One tick of the virtual slave mass, M_s dV_s/dt = F_c - F_e - b_s V_s, semi-implicit Euler (x uses
    the new v). ``x`` [m] and ``v`` [m/s] updated in place; ``f_c``, ``f_e`` [N]; ``mass`` M_s [kg],
    ``damping`` b_s [N s/m], ``dt`` [s]."""
    for i in range(x.shape[0]):
        a = (f_c[i] - f_e[i] - damping * v[i]) / mass
        v[i] = v[i] + a * dt
        x[i] = x[i] + v[i] * dt


@kernel
def impedance_plant_step_kernel(x: FloatArray, v: FloatArray, x_ref: FloatArray, mass: float, damping: float,
                                k_r: float, d_r: float, wall_position: float, wall_stiffness: float,
                                wall_damping: float, wall_enabled: bool, dt: float, substeps: int,
                                energy: FloatArray) -> None:
    """One slave tick of a robot behind its own Cartesian impedance controller (the pose-command slave's
    plant): ``substeps`` inner steps of dt / substeps, each F_imp = k_r (x_ref - x) - d_r V (stiffness
    ``k_r`` [N/m], damping ``d_r`` [N s/m], the reference ``x_ref`` [m] held over the tick), the wall's
    force (:func:`wall_force_kernel`'s law, re-evaluated per inner step) and the mass ``mass`` [kg] with
    viscous ``damping`` [N s/m], semi-implicit Euler. ``x``, ``v`` updated in place. ``energy[0]``,
    ``energy[1]`` accumulate the energy the impedance spring k_r (x_ref - x) put into the robot (> 0) and
    took out (as a positive number) [J]: the slave port's actual energy flow, against which the PC's
    booking is checked offline."""
    h = dt / substeps
    for i in range(x.shape[0]):
        xi, vi = x[i], v[i]
        for _ in range(substeps):
            spring = k_r * (x_ref[i] - xi)
            f_e = 0.0
            if wall_enabled and i == 0:
                pen = xi - wall_position
                if pen > 0.0:
                    f_e = _fmax(wall_stiffness * pen + wall_damping * vi, 0.0)
            a = (spring - d_r * vi - f_e - damping * vi) / mass
            v_new = vi + a * h
            x_new = xi + v_new * h
            w = spring * (x_new - xi)  # the spring's work on the robot over the inner step
            if w > 0.0:
                energy[0] += w
            else:
                energy[1] -= w
            xi, vi = x_new, v_new
        x[i], v[i] = xi, vi


@dataclass
class VirtualSlave:
    """Virtual slave mass: M_s dV_s/dt = F_c - F_e - b_s V_s (semi-implicit Euler). ``x`` and ``v`` are
    live, updated in place by :meth:`step` (copy one to keep a value across a step)."""

    n_dof: int
    x: FloatArray = field(init=False)
    v: FloatArray = field(init=False)

    def __post_init__(self) -> None:
        self.x = np.zeros(self.n_dof)
        self.v = np.zeros(self.n_dof)

    def step(self, params: VirtualSlaveParams, f_c: FloatArray, f_e: FloatArray, dt: float) -> None:
        n = self.n_dof
        fc = np.ascontiguousarray(f_c, dtype=np.float64)
        fe = np.ascontiguousarray(f_e, dtype=np.float64)
        if fc.shape != (n,) or fe.shape != (n,):
            raise ValueError(f"f_c and f_e must have shape ({n},), got {fc.shape} and {fe.shape}")
        plant_step_kernel(self.x, self.v, fc, fe, float(params.mass_kg), float(params.damping_Ns_m), float(dt))

    def step_impedance(self, params: VirtualSlaveParams, wall: VirtualWallParams, x_ref: FloatArray, k_r: float,
                       d_r: float, dt: float, energy: FloatArray | None = None) -> None:
        """One tick under a simulated Cartesian impedance controller tracking ``x_ref``
        (:func:`impedance_plant_step_kernel`, :data:`IMPEDANCE_SUBSTEPS` inner steps); ``energy`` (2,) accumulates
        the spring's energy into / out of the robot."""
        n = self.n_dof
        ref = np.ascontiguousarray(x_ref, dtype=np.float64)
        if ref.shape != (n,):
            raise ValueError(f"x_ref must have shape ({n},), got {ref.shape}")
        acc = np.zeros(2) if energy is None else energy
        impedance_plant_step_kernel(self.x, self.v, ref, float(params.mass_kg), float(params.damping_Ns_m), float(k_r),
                                    float(d_r), float(wall.position_m), float(wall.stiffness_N_m),
                                    float(wall.damping_Ns_m), bool(wall.enabled), float(dt), IMPEDANCE_SUBSTEPS, acc)


def warm_up(n_dof: int) -> None:
    """Compile the slave's kernels for the node's call types, or load them from the on-disk cache, on
    throwaway objects: the slave node calls this before its timer starts."""
    ctl, plant, zero = SlaveController(n_dof), VirtualSlave(n_dof), np.zeros(n_dof)
    params = SlaveControllerParams()
    ctl.receive_master_energy(params, zero.copy(), 0.001)
    for _ in range(2):
        step = ctl.step(params, x_cmd=zero.copy(), v_cmd=zero.copy(), x_s=plant.x, v_s=plant.v, dt=0.001, fade=1.0)
        plant.step(VirtualSlaveParams(), step.f_c, wall_force(VirtualWallParams(), plant.x, plant.v), 0.001)
        plant.step_impedance(VirtualSlaveParams(), VirtualWallParams(), step.x_ref, 2500.0, 40.0, 0.001)
