"""Deterministic offline simulation of the whole teleoperation loop, in lockstep at the control rate.

It composes exactly the core objects the ROS nodes use (``MasterController``, ``SlaveController``,
``DeviceSim``, ``VirtualSlave``, ``DelayLine``), tick by tick, in the order the graph runs them:

  device sensor sample -> master controller (with the newest slave data delivered by T_b) ->
  forward delay line -> slave controller (with the newest master data delivered by T_f) ->
  backward delay line; then the device and the virtual slave/wall are integrated over the tick.

Only ROS, threads and wall-clock jitter are absent, so a node-graph run of the same configuration
should reproduce these results up to real-time jitter.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lff_channel.delay_line import DelayLine
from lff_channel.params import delay_model_from_values
from lff_master.core.controller import MasterController, MasterInputs
from lff_master.core.device_sim import DeviceSim, Trajectory
from lff_master.params import device_models_from_values, master_params_from_values, trajectory_from_values
from lff_slave.core import SlaveController, VirtualSlave, wall_force
from lff_slave.params import slave_models_from_values

from .metrics import MetricParams, max_drawdown, perceived_port_dissipation, power_port_dissipation, summarize

__all__ = ["SERIES", "SimResult", "run_lockstep"]

FloatArray = NDArray[np.float64]

# time series recorded per tick (axis 0 of every vector quantity)
SERIES = (
    "t", "x_d", "x_m", "x_s", "v_m", "v_s", "f_h", "f_h_true", "f_e", "f_e_received", "f_c", "f_m",
    "force_command", "alpha", "alpha_dot", "gamma", "p_obs", "e_obs_gain", "beta", "w_m", "w_s",
    "slave_limited", "delay_forward", "delay_backward",
)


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
) -> SimResult:
    """Run one configuration ({node: resolved parameter values}) and compute its metrics."""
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
    log = {k: np.zeros(steps) for k in SERIES}
    zero = np.zeros(n)
    # newest data received on each side (held between deliveries)
    back_seq, f_c_rx, f_e_rx, e_s_rx, back_delay = -1, zero, zero, zero, 0.0
    fwd_seq, x_cmd, v_cmd, fwd_delay = -1, zero, zero, 0.0
    progress_every = max(1, steps // 20)

    for k in range(steps):
        t = k * dt
        x_d, dx_d = traj.desired(t)
        f_h_meas, v_meas = device.sense()
        for pkt in bwd.pop_ready(t):
            seq, f_c, f_e, e_in = pkt.payload
            if seq > back_seq:  # drop reordered older samples
                back_seq, f_c_rx, f_e_rx, e_s_rx, back_delay = seq, f_c, f_e, e_in, pkt.delay
        ms = master.step(mparams, MasterInputs(f_h_meas, v_meas, f_c_rx, f_e_rx, e_s_rx))
        fwd.push(t, (k, ms.x_m, ms.v_m, ms.e_in))
        for pkt in fwd.pop_ready(t):
            seq, xm, vm, e_in = pkt.payload
            if seq > fwd_seq:
                fwd_seq, x_cmd, v_cmd, fwd_delay = seq, xm, vm, pkt.delay
                slave.receive_master_energy(sparams, e_in, t)
        f_e_meas = wall_force(wall_p, plant.x, plant.v)
        ss = slave.step(sparams, x_cmd=x_cmd, v_cmd=v_cmd, x_s=plant.x, v_s=plant.v, dt=dt)
        bwd.push(t, (k, ss.f_c, f_e_meas, slave.energy.e_in))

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

        device.step(x_d, dx_d, ms.force_command, dt)
        plant.step(plant_p, ss.f_c, f_e_meas, dt)
        if progress is not None and k % progress_every == 0:
            progress(k / steps)

    log["phase_contact"] = phase_mask(traj, log["t"]).astype(np.float64)
    result = SimResult(values={k: dict(v) for k, v in values.items()}, series=log)
    result.metrics = compute_run_metrics(result, metric_params)
    return result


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
