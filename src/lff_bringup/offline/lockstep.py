"""Deterministic offline simulation of the whole teleoperation loop, in lockstep at the control rate.

It composes exactly the core the ROS nodes use (``MasterController``, ``SlaveController``, ``DeviceSim``,
``VirtualSlave``, ``DelayLine`` and their kernels), tick by tick, in the order the graph runs them:

  device sensor sample -> master controller (with the newest slave data delivered by T_b) ->
  forward delay line -> slave controller (with the newest master data delivered by T_f) ->
  backward delay line; then the device and the virtual slave/wall are integrated over the tick.

Only ROS, threads and wall-clock jitter are absent, so a node-graph run of the same configuration
should reproduce these results up to real-time jitter.

A pose-command slave (``slave.command: pose``) sends its reference x_ref to a virtual slave behind a
simulated impedance controller (``impedance_plant_step_kernel``: stiffness K_p, damping
``plant.impedance_damping``) instead of applying F_c; the series ``e_out_s``, ``e_in_m_received`` and
``e_out_s_actual`` give, per run, the slave port's booked output energy, the master's input energy it
received, and the energy the coupling really put into the slave (F_c, or the impedance spring, times the
slave's motion): the slave-side passivity the offline tests check.

Two engines run the same loop. ``compiled`` (the default) builds the core objects and hands their state
arrays to one compiled loop (:func:`_lockstep_ticks`) that calls the objects' own kernels
(``master_step_kernel``, ``slave_step_kernel``, ``device_step_kernel``, ``delivery_time_kernel``, ...)
directly: no Python per tick, hundreds of times faster than real time. ``objects`` calls the objects'
methods tick by tick from Python, as the nodes do; it gives bit-identical results (a test holds the two
to that) and is kept as that reference.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lff_channel.delay_line import READY_TOLERANCE_S, DelayLine, delivery_time_kernel, queue_arrays, queue_pop_ready, queue_push
from lff_common.jit import kernel
from lff_channel.params import delay_model_from_values
from lff_common.tdpn import energy_receive
from lff_master.core.controller import (
    N_MASTER_OUT, O_ALPHA, O_ALPHA_DOT, O_BETA, O_E_IN, O_E_OBS_GAIN, O_F_H, O_F_M, O_FORCE_COMMAND, O_GAMMA,
    O_P_OBS, O_V_M, O_W_M, O_X_M, MasterController, MasterInputs, master_step_kernel,
)
from lff_master.core.device_sim import DeviceSim, Trajectory, device_sense_kernel, device_step_kernel, trajectory_desired_kernel
from lff_master.params import device_models_from_values, master_params_from_values, trajectory_from_values
from lff_slave.core import (
    IMPEDANCE_SUBSTEPS, SlaveController, VirtualSlave, impedance_plant_step_kernel, plant_step_kernel, slave_step_kernel,
    wall_force, wall_force_kernel,
)
from lff_slave.params import slave_models_from_values

from .metrics import MetricParams, max_drawdown, perceived_port_dissipation, power_port_dissipation, summarize

__all__ = ["ENGINES", "SERIES", "SimResult", "run_lockstep", "warm_up"]

FloatArray = NDArray[np.float64]

# time series recorded per tick (axis 0 of every vector quantity)
SERIES = (
    "t", "x_d", "x_m", "x_s", "v_m", "v_s", "f_h", "f_h_true", "f_e", "f_e_received", "f_c", "f_m",
    "force_command", "alpha", "alpha_dot", "gamma", "p_obs", "e_obs_gain", "beta", "w_m", "w_s",
    "slave_limited", "delay_forward", "delay_backward", "e_out_s", "e_in_m_received", "e_out_s_actual",
)
(L_T, L_X_D, L_X_M, L_X_S, L_V_M, L_V_S, L_F_H, L_F_H_TRUE, L_F_E, L_F_E_RECEIVED, L_F_C, L_F_M, L_FORCE_COMMAND,
 L_ALPHA, L_ALPHA_DOT, L_GAMMA, L_P_OBS, L_E_OBS_GAIN, L_BETA, L_W_M, L_W_S, L_SLAVE_LIMITED, L_DELAY_FORWARD,
 L_DELAY_BACKWARD, L_E_OUT_S, L_E_IN_M_RECEIVED, L_E_OUT_S_ACTUAL) = range(len(SERIES))
ENGINES = ("compiled", "objects")


@dataclass
class SimResult:
    values: dict[str, dict[str, Any]]
    series: dict[str, FloatArray]
    metrics: dict[str, Any] = field(default_factory=dict)

    @property
    def method(self) -> str:
        return str(self.values["master_controller"]["passivity.method"])


def run_lockstep(
    values: Mapping[str, Mapping[str, Any]],
    *,
    duration_s: float | None = None,
    metric_params: MetricParams = MetricParams(),
    progress: Callable[[float], None] | None = None,
    engine: str = "compiled",
) -> SimResult:
    """Run one configuration ({node: resolved parameter values}) and compute its metrics.

    ``engine``: ``compiled`` (one compiled loop over the core's kernels) or ``objects`` (the core objects'
    methods called from Python each tick, as the nodes do); both give the same results bit for bit."""
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
    mv, dv, cv, sv = (dict(values[n]) for n in ("master_controller", "master_device_sim", "channel", "slave"))
    n = int(mv["n_dof"])
    if int(dv["n_dof"]) != n or int(sv["n_dof"]) != n:
        raise ValueError(f"n_dof must agree across nodes: master {n}, device sim {dv['n_dof']}, slave {sv['n_dof']}")
    dt = 1.0 / float(mv["rate_hz"])
    mparams = master_params_from_values(mv)
    device_p, operator_p, sensor_p = device_models_from_values(dv)
    traj = trajectory_from_values(dv)
    sparams, plant_p, wall_p = slave_models_from_values(sv)
    seed = int(cv["seed"])
    fwd: DelayLine[tuple] = DelayLine(delay_model_from_values(cv, "forward"), seed=seed)
    bwd: DelayLine[tuple] = DelayLine(delay_model_from_values(cv, "backward"), seed=seed + 1)

    master = MasterController(n, dt)
    device = DeviceSim(n, device_p, operator_p, sensor_p)
    slave = SlaveController(n)
    plant = VirtualSlave(n)

    T = traj.duration_s if duration_s is None else duration_s
    steps = int(math.floor(T / dt + 1e-9))
    sim = _Loop(dt, mparams, master, device, traj, sparams, slave, plant_p, wall_p, plant, fwd, bwd)
    log = (_run_compiled if engine == "compiled" else _run_objects)(sim, steps, progress)
    log["phase_contact"] = phase_mask(traj, log["t"]).astype(np.float64)
    result = SimResult(values={k: dict(v) for k, v in values.items()}, series=log)
    result.metrics = compute_run_metrics(result, metric_params)
    return result


@dataclass
class _Loop:
    """One run's parameter snapshots and core objects, as both engines take them."""

    dt: float
    mparams: Any
    master: MasterController
    device: DeviceSim
    traj: Trajectory
    sparams: Any
    slave: SlaveController
    plant_p: Any
    wall_p: Any
    plant: VirtualSlave
    fwd: DelayLine[tuple]
    bwd: DelayLine[tuple]


def _run_objects(sim: _Loop, steps: int, progress: Callable[[float], None] | None) -> dict[str, FloatArray]:
    """The loop of the core objects' methods, tick by tick (what the nodes do, without ROS)."""
    dt, mparams, master, device, traj = sim.dt, sim.mparams, sim.master, sim.device, sim.traj
    sparams, slave, plant_p, wall_p, plant, fwd, bwd = (sim.sparams, sim.slave, sim.plant_p, sim.wall_p, sim.plant,
                                                        sim.fwd, sim.bwd)
    n = master.n_dof
    log = {k: np.zeros(steps) for k in SERIES}
    zero = np.zeros(n)
    # newest data received on each side (held between deliveries)
    back_seq, f_c_rx, f_e_rx, e_s_rx, x_s_rx, v_s_rx, back_delay = -1, zero, zero, zero, zero, zero, 0.0
    fwd_seq, x_cmd, v_cmd, f_h_cmd, fwd_delay = -1, zero, zero, zero, 0.0
    progress_every = max(1, steps // 20)
    actual = np.zeros(2)  # energy the coupling put into / took out of the slave (axis 0)

    for k in range(steps):
        t = k * dt
        x_d, dx_d = traj.desired(t)
        f_h_meas, v_meas = device.sense()
        for pkt in bwd.pop_ready(t):
            seq, f_c, f_e, e_in, x_s, v_s = pkt.payload
            if seq > back_seq:  # drop reordered older samples
                back_seq, f_c_rx, f_e_rx, e_s_rx, x_s_rx, v_s_rx, back_delay = seq, f_c, f_e, e_in, x_s, v_s, pkt.delay
        ms = master.step(mparams, MasterInputs(f_h_meas, v_meas, f_c_rx, f_e_rx, e_s_rx, x_s_received=x_s_rx,
                                               v_s_received=v_s_rx))
        fwd.push(t, (k, ms.x_m, ms.v_m, ms.e_in, ms.f_h))
        for pkt in fwd.pop_ready(t):
            seq, xm, vm, e_in, f_h = pkt.payload
            if seq > fwd_seq:
                fwd_seq, x_cmd, v_cmd, f_h_cmd, fwd_delay = seq, xm, vm, f_h, pkt.delay
                slave.receive_master_energy(sparams, e_in, t)
        f_e_meas = wall_force(wall_p, plant.x, plant.v)
        ss = slave.step(sparams, x_cmd=x_cmd, v_cmd=v_cmd, x_s=plant.x, v_s=plant.v, dt=dt, f_h_cmd=f_h_cmd)
        # (the slave's energy and the plant's x, v are live state: copies travel)
        bwd.push(t, (k, ss.f_c, f_e_meas, slave.energy.e_in.copy(), plant.x.copy(), plant.v.copy()))

        row = log
        row["t"][k] = t
        row["x_d"][k] = x_d
        row["x_m"][k] = device.x[0]
        row["x_s"][k] = plant.x[0]
        row["v_m"][k] = v_meas[0]
        row["v_s"][k] = plant.v[0]
        row["f_h"][k] = ms.f_h[0]
        row["f_h_true"][k] = device.f_h_true[0]
        row["f_e"][k] = f_e_meas[0]
        row["f_e_received"][k] = f_e_rx[0]
        row["f_c"][k] = ss.f_c[0]
        row["f_m"][k] = ms.f_m[0]
        row["force_command"][k] = ms.force_command[0]
        row["alpha"][k] = ms.alpha[0]
        row["alpha_dot"][k] = ms.alpha_dot[0]
        row["gamma"][k] = ms.gamma[0]
        row["p_obs"][k] = ms.p_obs[0]
        row["e_obs_gain"][k] = ms.e_obs_gain[0]
        row["beta"][k] = ms.beta[0]
        row["w_m"][k] = ms.w_m[0]
        row["w_s"][k] = ss.w_s[0]
        row["slave_limited"][k] = float(ss.limited[0])
        row["delay_forward"][k] = fwd_delay
        row["delay_backward"][k] = back_delay
        row["e_out_s"][k] = slave.energy.e_out[0]
        row["e_in_m_received"][k] = slave.energy.e_in_remote[0]

        device.step(x_d, dx_d, ms.force_command, dt)
        if sparams.pose_command:
            plant.step_impedance(plant_p, wall_p, ss.x_ref, sparams.kp_N_m, plant_p.impedance_damping_Ns_m, dt, actual)
        else:
            x0 = float(plant.x[0])
            plant.step(plant_p, ss.f_c, f_e_meas, dt)
            w = float(ss.f_c[0]) * (float(plant.x[0]) - x0)
            actual[0 if w > 0.0 else 1] += abs(w)
        row["e_out_s_actual"][k] = actual[0]
        if progress is not None and k % progress_every == 0:
            progress(k / steps)
    return log


def _run_compiled(sim: _Loop, steps: int, progress: Callable[[float], None] | None) -> dict[str, FloatArray]:
    """The same loop in one compiled function over the objects' state (run in chunks for ``progress``)."""
    dt, mparams, master, device, traj = sim.dt, sim.mparams, sim.master, sim.device, sim.traj
    sparams, slave, plant_p, wall_p, plant, fwd, bwd = (sim.sparams, sim.slave, sim.plant_p, sim.wall_p, sim.plant,
                                                        sim.fwd, sim.bwd)
    n = master.n_dof
    log = np.zeros((len(SERIES), steps))
    dev, op, sensor = device.device, device.operator, device.sensor
    device_p = np.array([dev.mass_kg, dev.damping_Ns_m, dev.coulomb_N, dev.coulomb_v_smooth_m_s,
                         op.hand_mass_kg, op.kp_N_m, op.kd_Ns_m, sensor.bias_N, sensor.noise_std_N], dtype=np.float64)
    slave_p = np.array([sparams.kp_N_m, sparams.kd_applied, float(sparams.tdpa), sparams.e0_J, sparams.force_limit_N,
                        sparams.catchup_velocity_m_s, sparams.max_channel_power_W, plant_p.mass_kg,
                        plant_p.damping_Ns_m, wall_p.position_m, wall_p.stiffness_N_m, wall_p.damping_Ns_m,
                        float(wall_p.enabled), sparams.c3, float(sparams.pose_command),
                        plant_p.impedance_damping_Ns_m], dtype=np.float64)
    lines = []
    for line, rows in ((fwd, 4), (bwd, 5)):
        m = line.model
        heap_t, heap_seq, size = queue_arrays(steps)
        lines.append((np.array([m.delay_s, m.jitter_s, float(m.reorder), m.loss, m.spike_period_s, m.spike_duration_s,
                                m.spike_delay_s], dtype=np.float64),
                      m.profile_times, m.profile_extras, line._rng, line._last_deliver, heap_t, heap_seq, size,
                      np.zeros((steps, rows, n)), np.zeros(steps)))
    # newest data received on each side, held between deliveries: rows f_c, f_e, e_in^S, x_s, v_s (master
    # side) and x_cmd, v_cmd, f_h (slave side); hold: newest seq and delay per direction
    rx = np.zeros((8, n))
    hold = np.array([-1.0, 0.0, -1.0, 0.0])
    actual = np.zeros(2)
    m_out = np.empty((N_MASTER_OUT, n))
    chunk = steps if progress is None else max(1, steps // 20)
    for k0 in range(0, steps, chunk):
        _lockstep_ticks(
            k0, min(steps, k0 + chunk), dt, mparams.packed, master.state, master.flags, m_out,
            traj.segment_table, float(traj.start_rest_s), float(traj.offset_m), device_p, device._rng, device.x,
            device.v, device.f_h_true, slave_p, slave.x_app, slave.x_cmd_prev, slave.has_prev, slave.energy.e_in,
            slave.energy.e_out, slave.energy.e_in_remote, slave.energy.t_accepted_s, plant.x, plant.v,
            *lines[0], *lines[1], rx, hold, actual, log,
        )
        if progress is not None:
            progress(k0 / steps)
    master.ticks += steps
    master.elapsed += steps
    return {name: log[i] for i, name in enumerate(SERIES)}


@kernel
def _send(line_p: FloatArray, profile_t: FloatArray, profile_d: FloatArray, rng: np.random.Generator,
          last_deliver: FloatArray, heap_t: FloatArray, heap_seq: Any, size: Any, payload: FloatArray,
          t_deliver: FloatArray, k: int, t: float, a: FloatArray, b: FloatArray, c: FloatArray, d: FloatArray,
          e: FloatArray) -> None:
    """Send packet ``k`` (rows a, b, c, d and, with 5 payload rows, e) at ``t`` through one direction
    (dropped packets are not queued)."""
    td = delivery_time_kernel(rng, t, line_p[0], line_p[1], line_p[2] != 0.0, line_p[3], profile_t, profile_d,
                              line_p[4], line_p[5], line_p[6], last_deliver)
    if not math.isnan(td):
        payload[k, 0, :] = a
        payload[k, 1, :] = b
        payload[k, 2, :] = c
        payload[k, 3, :] = d
        if payload.shape[1] > 4:
            payload[k, 4, :] = e
        t_deliver[k] = td
        queue_push(heap_t, heap_seq, size, td, k)


@kernel
def _lockstep_ticks(
    k0: int, k1: int, dt: float, mp: FloatArray, m_state: FloatArray, m_flags: FloatArray, m_out: FloatArray,
    segments: FloatArray, start_rest_s: float, offset_m: float, dp: FloatArray, dev_rng: np.random.Generator,
    dev_x: FloatArray, dev_v: FloatArray, dev_f_h: FloatArray,
    sp: FloatArray, x_app: FloatArray, x_cmd_prev: FloatArray, has_prev: FloatArray, s_e_in: FloatArray,
    s_e_out: FloatArray, s_e_in_remote: FloatArray, s_t_accepted: FloatArray, p_x: FloatArray, p_v: FloatArray,
    f_p: FloatArray, f_prof_t: FloatArray, f_prof_d: FloatArray, f_rng: np.random.Generator, f_last: FloatArray,
    f_heap_t: FloatArray, f_heap_seq: Any, f_size: Any, f_payload: FloatArray, f_t_deliver: FloatArray,
    b_p: FloatArray, b_prof_t: FloatArray, b_prof_d: FloatArray, b_rng: np.random.Generator, b_last: FloatArray,
    b_heap_t: FloatArray, b_heap_seq: Any, b_size: Any, b_payload: FloatArray, b_t_deliver: FloatArray,
    rx: FloatArray, hold: FloatArray, actual: FloatArray, log: FloatArray,
) -> None:
    """Ticks ``k0 .. k1 - 1`` of the lockstep loop (module docstring), state in place."""
    n = dev_x.shape[0]
    f_meas, v_meas = np.empty(n), np.empty(n)
    f_e_meas, f_c, w_s, limited, x_ref = np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    for k in range(k0, k1):
        t = k * dt
        x_d, dx_d = trajectory_desired_kernel(segments, start_rest_s, offset_m, t)
        device_sense_kernel(dev_f_h, dp[7], dp[8], dev_rng, f_meas)
        v_meas[:] = dev_v
        # slave -> master: the newest (f_c, f_e, e_in^S) delivered by now
        while True:
            seq = queue_pop_ready(b_heap_t, b_heap_seq, b_size, t + READY_TOLERANCE_S)
            if seq < 0:
                break
            if seq > hold[0]:  # drop reordered older samples
                hold[0], hold[1] = seq, b_t_deliver[seq] - seq * dt
                for j in range(5):
                    rx[j, :] = b_payload[seq, j]
        master_step_kernel(mp, m_state, m_flags, f_meas, True, v_meas, rx[0], True, rx[1], True, rx[2], True,
                           rx[3], True, rx[4], True, v_meas, False, 1.0, 1.0, 1.0, 0.0, k == 0, t, dt, m_out)
        _send(f_p, f_prof_t, f_prof_d, f_rng, f_last, f_heap_t, f_heap_seq, f_size, f_payload, f_t_deliver, k, t,
              m_out[O_X_M], m_out[O_V_M], m_out[O_E_IN], m_out[O_F_H], m_out[O_F_H])
        # master -> slave: the newest (x_m, v_m) delivered by now; every newer packet's E_in^M is taken
        while True:
            seq = queue_pop_ready(f_heap_t, f_heap_seq, f_size, t + READY_TOLERANCE_S)
            if seq < 0:
                break
            if seq > hold[2]:
                hold[2], hold[3] = seq, f_t_deliver[seq] - seq * dt
                rx[5, :] = f_payload[seq, 0]
                rx[6, :] = f_payload[seq, 1]
                rx[7, :] = f_payload[seq, 3]
                energy_receive(s_e_in_remote, s_t_accepted, f_payload[seq, 2], t, sp[6])
        wall_force_kernel(p_x, p_v, sp[9], sp[10], sp[11], sp[12] != 0.0, f_e_meas)
        slave_step_kernel(x_app, x_cmd_prev, has_prev, s_e_in, s_e_out, s_e_in_remote, rx[5], rx[6], p_x, p_v,
                          rx[7], sp[0], sp[1], sp[2] != 0.0, sp[3], sp[4], sp[5], sp[13], dt, 1.0, f_c, w_s, limited,
                          x_ref)
        _send(b_p, b_prof_t, b_prof_d, b_rng, b_last, b_heap_t, b_heap_seq, b_size, b_payload, b_t_deliver, k, t,
              f_c, f_e_meas, s_e_in, p_x, p_v)
        log[L_T, k] = t
        log[L_X_D, k] = x_d
        log[L_X_M, k] = dev_x[0]
        log[L_X_S, k] = p_x[0]
        log[L_V_M, k] = v_meas[0]
        log[L_V_S, k] = p_v[0]
        log[L_F_H, k] = m_out[O_F_H, 0]
        log[L_F_H_TRUE, k] = dev_f_h[0]
        log[L_F_E, k] = f_e_meas[0]
        log[L_F_E_RECEIVED, k] = rx[1, 0]
        log[L_F_C, k] = f_c[0]
        log[L_F_M, k] = m_out[O_F_M, 0]
        log[L_FORCE_COMMAND, k] = m_out[O_FORCE_COMMAND, 0]
        log[L_ALPHA, k] = m_out[O_ALPHA, 0]
        log[L_ALPHA_DOT, k] = m_out[O_ALPHA_DOT, 0]
        log[L_GAMMA, k] = m_out[O_GAMMA, 0]
        log[L_P_OBS, k] = m_out[O_P_OBS, 0]
        log[L_E_OBS_GAIN, k] = m_out[O_E_OBS_GAIN, 0]
        log[L_BETA, k] = m_out[O_BETA, 0]
        log[L_W_M, k] = m_out[O_W_M, 0]
        log[L_W_S, k] = w_s[0]
        log[L_SLAVE_LIMITED, k] = limited[0]
        log[L_DELAY_FORWARD, k] = hold[3]
        log[L_DELAY_BACKWARD, k] = hold[1]
        log[L_E_OUT_S, k] = s_e_out[0]
        log[L_E_IN_M_RECEIVED, k] = s_e_in_remote[0]
        device_step_kernel(dev_x, dev_v, dev_f_h, x_d, dx_d, m_out[O_FORCE_COMMAND], dt, dp[0], dp[1], dp[2], dp[3],
                           dp[4], dp[5], dp[6])
        if sp[14] != 0.0:  # pose-command slave: the reference into the simulated impedance controller
            impedance_plant_step_kernel(p_x, p_v, x_ref, sp[7], sp[8], sp[0], sp[15], sp[9], sp[10], sp[11],
                                        sp[12] != 0.0, dt, IMPEDANCE_SUBSTEPS, actual)
        else:
            x0 = p_x[0]
            plant_step_kernel(p_x, p_v, f_c, f_e_meas, sp[7], sp[8], dt)
            w = f_c[0] * (p_x[0] - x0)
            if w > 0.0:
                actual[0] += w
            else:
                actual[1] -= w
        log[L_E_OUT_S_ACTUAL, k] = actual[0]


def compute_run_metrics(result: SimResult, params: MetricParams = MetricParams()) -> dict[str, Any]:
    s = result.series
    dv = result.values["master_device_sim"]
    dt = float(s["t"][1] - s["t"][0]) if s["t"].size > 1 else 1e-3
    device_p, _, _ = device_models_from_values(dv)
    friction = device_p.friction(s["v_m"])
    perceived = perceived_port_dissipation(
        s["v_m"], s["alpha"], s["alpha_dot"], s["gamma"], device_p.mass_kg, device_p.damping_Ns_m, friction, dt
    )
    power = power_port_dissipation(s["f_h"], s["f_m"], s["v_m"], s["gamma"], dt)
    return summarize(
        t=s["t"], f_h=s["f_h"], f_e=s["f_e"], x_m=s["x_m"], x_s=s["x_s"], gamma=s["gamma"], f_c=s["f_c"],
        violation_perceived_J=max_drawdown(perceived), violation_power_J=max_drawdown(power),
        method=result.method, params=params, phase_contact=s["phase_contact"] > 0.5 if "phase_contact" in s else None,
    )


def phase_mask(traj: Trajectory, t: FloatArray) -> NDArray[np.bool_]:
    """True where the trajectory is in a ``contact`` segment (its rest period included)."""
    mask = np.zeros(t.shape, dtype=bool)
    for start, end, label in traj.segment_bounds():
        if label == "contact":
            mask |= (t >= start) & (t < end)
    return mask


def warm_up() -> float:
    """Compile every kernel of the core, or load it from the on-disk cache, by running both engines for a
    few ticks with and without the random parts (sensor noise, jitter, loss); returns the wall time [s].
    ``make setup`` runs it (``python -m lff_bringup.offline.lockstep``), so no node and no test compiles later."""
    from time import perf_counter

    from ..config import resolve_graph

    t0 = perf_counter()
    random_parts = {
        "master_device_sim": {"sensor.noise_std": 0.1},
        "channel": {"forward.jitter_s": 0.001, "forward.loss": 0.1, "backward.jitter_s": 0.001, "backward.loss": 0.1},
    }
    for overrides in ({}, random_parts):
        values = resolve_graph(overrides)
        for engine in ENGINES:
            run_lockstep(values, duration_s=0.02, engine=engine)
    return perf_counter() - t0


def main() -> int:
    print(f"lff: core kernels ready in {warm_up():.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
