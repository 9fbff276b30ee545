"""The pose-command slave (issue 14, docs/hardware.md "Pose-command slave: passivity"), offline: the
slave sends x_ref = x_s + F_c / K_p to a robot behind its own Cartesian impedance controller (simulated:
stiffness K_p, damping D_r, a 4 kHz inner loop against the wall).

Passive here means the slave port's energy bound of the channel TDPA holds for what the robot really
received: the energy the impedance spring put into the robot, summed over the run, never exceeds the
master's input energy received plus E0 (the booked output energy is held to that bound exactly by the PC;
the real one differs from the booking by the discretisation the force mode has too). Stable is the
lockstep's metric (bounded, no repeated contact onsets, no high-frequency force oscillation)."""

from __future__ import annotations

import numpy as np
import pytest

from lff_bringup.config import REPO_CONFIG, load_config_file, resolve_graph
from lff_bringup.offline.lockstep import run_lockstep
from lff_slave.core import (
    IMPEDANCE_SUBSTEPS, SlaveController, SlaveControllerParams, SlaveParamError, VirtualSlave, VirtualSlaveParams,
    VirtualWallParams,
)

E0 = 0.05
# the real port energy may exceed the booking by the discretisation (measured: below 0 J margin in every
# case here, i.e. inside the bound; this allows 5 mJ of rounding of that difference)
ENERGY_TOL_J = 5e-3
# the delay spikes + loss scenario of docs/safety_report.md section 4: 200 ms spikes of 0.3 s every 2 s and
# 10 % loss, both directions
SPIKES_LOSS = {f"{d}.{k}": v for d in ("forward", "backward") for k, v in (
    ("spike_period_s", 2.0), ("spike_duration_s", 0.3), ("spike_delay_s", 0.2), ("loss", 0.1))}


def _cases() -> dict[str, dict]:
    """The paper's cases of config/experiment.yaml with the channel TDPA on (the pose slave has no C3:
    the four-channel cases run with C3 0), and fig14 with delay spikes and loss."""
    import yaml

    cases = yaml.safe_load((REPO_CONFIG / "experiment.yaml").read_text())["cases"]
    out = {}
    for name, case in cases.items():
        ov = {k: dict(v) for k, v in case.items() if k != "description"}
        if ov.get("slave", {}).get("controller.tdpa") is False or ov.get("master_controller", {}).get(
                "bilateral.channel_tdpa") is False:
            continue  # figs. 4 and 5: no channel TDPA, nothing to keep passive
        ov.setdefault("slave", {}).update({"command": "pose", "controller.c3": 0.0})
        out[name] = ov
    spikes = {k: dict(v) for k, v in out["fig14_tdpa"].items()}
    spikes["channel"] = dict(SPIKES_LOSS)
    out["fig14_tdpa_spikes_loss"] = spikes
    return out


CASES = _cases()


def _graph(overrides: dict) -> dict:
    base = load_config_file(REPO_CONFIG / "lff.yaml")
    merged = {k: dict(v) for k, v in base.items()}
    for node, params in overrides.items():
        merged.setdefault(node, {}).update(params)
    return resolve_graph(merged)


@pytest.mark.parametrize("case", sorted(CASES))
def test_pose_command_slave_is_stable_and_passive(case: str) -> None:
    r = run_lockstep(_graph(CASES[case]))
    m, s = r.metrics, r.series
    assert m["stable"], (case, m)
    assert m["contact_episodes"] >= 1 and m["peak_fe_N"] > 5.0, (case, m)  # it reached the wall and pushed
    # the booking: E_out^S <= E_in^M(received) + E0 at every tick (the PC's own guarantee)
    booked = s["e_out_s"] - s["e_in_m_received"] - E0
    assert np.max(booked) <= 1e-9, (case, float(np.max(booked)))
    # what the robot really received from the impedance spring stays inside the same bound
    actual = s["e_out_s_actual"] - s["e_in_m_received"] - E0
    print(f"[pose] {case}: RMSE free {m['rmse_free_N']:.3f} N contact {m['rmse_contact_N']:.3f} N, peak F_e "
          f"{m['peak_fe_N']:.1f} N, slave port: booked out {s['e_out_s'][-1]:.3f} J, real out "
          f"{s['e_out_s_actual'][-1]:.3f} J, received {s['e_in_m_received'][-1]:.3f} J, worst margin "
          f"{float(np.max(actual)) * 1e3:+.2f} mJ")
    assert np.max(actual) <= ENERGY_TOL_J, (case, float(np.max(actual)))


def test_without_the_slave_pc_the_pose_slave_is_not_held_to_the_bound() -> None:
    """The check above can fail: with the slave-side PC off the same run puts more energy into the robot
    than the master ever sent (the delayed loop's energy generation at contact)."""
    ov = {k: dict(v) for k, v in CASES["fig14_tdpa_spikes_loss"].items()}
    ov["slave"]["controller.tdpa"] = False
    ov["master_controller"]["bilateral.channel_tdpa"] = False
    s = run_lockstep(_graph(ov)).series
    assert np.max(s["e_out_s_actual"] - s["e_in_m_received"] - E0) > ENERGY_TOL_J


def test_pose_engines_are_bit_identical() -> None:
    values = _graph(CASES["fig14_tdpa_spikes_loss"])
    a = run_lockstep(values, duration_s=3.0, engine="compiled").series
    b = run_lockstep(values, duration_s=3.0, engine="objects").series
    for k in a:
        assert a[k].tobytes() == b[k].tobytes(), k


def test_pose_step_sends_the_reference_of_the_allowed_force() -> None:
    """K_d is not used; x_ref = x_s + F_c / K_p, so the robot's spring K_p (x_ref - x_s) is F_c exactly,
    also when the PC or the fade reduce the force."""
    p = SlaveControllerParams(pose_command=True, e0_J=1e-4)
    c = SlaveController(1)
    x_s, v_s = np.array([0.01]), np.array([0.2])
    for fade in (1.0, 0.4):
        st = c.step(p, x_cmd=np.array([0.02]), v_cmd=np.array([0.3]), x_s=x_s, v_s=v_s, dt=1e-3, fade=fade)
        assert st.f_c[0] == pytest.approx(p.kp_N_m * (st.x_ref[0] - x_s[0]), rel=1e-12, abs=1e-12)
    assert st.limited[0]  # the budget of 0.1 mJ was used: the reference was pulled back
    with pytest.raises(SlaveParamError):
        SlaveControllerParams(pose_command=True, c3=1.0)
    with pytest.raises(SlaveParamError):
        SlaveControllerParams(pose_command=True, kp_N_m=0.0)


def test_impedance_robot_tracks_the_reference_and_books_the_spring_energy() -> None:
    robot, params = VirtualSlave(1), VirtualSlaveParams()
    wall = VirtualWallParams(enabled=False)
    energy = np.zeros(2)
    for _ in range(2000):  # 2 s toward a reference 5 mm ahead
        robot.step_impedance(params, wall, np.array([0.005]), 2500.0, 40.0, 1e-3, energy)
    assert robot.x[0] == pytest.approx(0.005, abs=1e-5) and abs(robot.v[0]) < 1e-4
    # the spring's net work: its energy 1/2 k e^2 at the start went into the robot (and its damping); it
    # overshoots (damping ratio 0.28), so the spring also took some back
    assert energy[0] - energy[1] == pytest.approx(0.5 * 2500.0 * 0.005**2, rel=0.01)
    assert energy[1] > 0.0
    assert IMPEDANCE_SUBSTEPS >= 1
