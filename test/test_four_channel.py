"""The four-channel architecture (paper Fig. 2): the master renders C2 F_e(t - T_b) plus a position
coupling to the delayed slave, the slave adds C3 F_h(t - T_f); hand-computed ticks, the channel TDPA's
energy bound, and the offline runs (stable, passive, better than P-Fc in contact, both engines equal)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from lff_bringup.offline.experiment import case_values, load_cases
from lff_bringup.offline.lockstep import ENGINES, SERIES, run_lockstep
from lff_master.core.controller import MasterController, MasterInputs, MasterParamError, MasterParams
from lff_master.core.gain_schedule import GainScheduleParams
from lff_master.core.passivity import PassivityParams
from lff_slave.core import SlaveController, SlaveControllerParams, SlaveParamError

DT = 1e-3
A = np.array
FOUR_CHANNEL = ["master_controller.bilateral.architecture=four_channel", "slave.controller.c3=1.0"]


def _master(**kw) -> MasterParams:
    # no local force feedback, no PC, no rate limits in the way: u = -F~_m
    return MasterParams(schedule=GainScheduleParams(kind="none"), passivity=PassivityParams(method="none"),
                        channel_tdpa=False, force_rate_limit_N_s=1e9, architecture="four_channel", **kw)


def test_master_renders_c2_fe_plus_the_coupling_to_the_delayed_slave() -> None:
    ctl = MasterController(1, DT)
    p = _master(c2=1.5, k_m_N_m=300.0, b_m_Ns_m=40.0)
    ctl.x_m[0] = 0.11  # (the live state: x_m as integrated so far)
    step = ctl.step(p, MasterInputs(A([0.0]), A([0.2]), A([99.0]), A([8.0]), A([0.0]),
                                    x_s_received=A([0.1]), v_s_received=A([0.05])))
    # F~_m = C2 F_e + K_m (x_m - x_s) + B_m (V_m - V_s) = 12 + 3 + 6 = 21 N; F_c (99 N) is not rendered
    assert step.f_m[0] == pytest.approx(1.5 * 8.0 + 300.0 * 0.01 + 40.0 * 0.15, rel=1e-12)
    assert step.force_command[0] == pytest.approx(-step.f_m[0], rel=1e-12)


def test_p_fc_ignores_the_slave_position_and_renders_c2_fc() -> None:
    ctl = MasterController(1, DT)
    p = MasterParams(schedule=GainScheduleParams(kind="none"), channel_tdpa=False, c2=1.5)
    step = ctl.step(p, MasterInputs(A([0.0]), A([0.2]), A([10.0]), A([8.0]), A([0.0]),
                                    x_s_received=A([5.0]), v_s_received=A([5.0])))
    assert step.f_m[0] == 15.0


def test_stale_slave_data_fades_the_whole_rendered_force() -> None:
    ctl = MasterController(1, DT)
    step = ctl.step(_master(c2=1.0, k_m_N_m=300.0, b_m_Ns_m=0.0),
                    MasterInputs(A([0.0]), A([0.0]), A([0.0]), A([10.0]), A([0.0]), slave_fade=0.5,
                                 x_s_received=A([-0.1]), v_s_received=A([0.0])))
    assert step.f_m[0] == pytest.approx(0.5 * (10.0 + 30.0))


def test_malformed_slave_position_is_held_not_used() -> None:
    ctl = MasterController(1, DT)
    p = _master(c2=0.0, k_m_N_m=100.0, b_m_Ns_m=0.0)
    ctl.step(p, MasterInputs(A([0.0]), A([0.0]), A([0.0]), A([0.0]), A([0.0]), x_s_received=A([0.1]),
                             v_s_received=A([0.0])))
    step = ctl.step(p, MasterInputs(A([0.0]), A([0.0]), A([0.0]), A([0.0]), A([0.0]), x_s_received=A([np.nan]),
                                    v_s_received=A([np.inf])))
    assert step.f_m[0] == pytest.approx(100.0 * (0.0 - 0.1))  # the last good x_s, V_s
    assert np.isfinite(step.force_command).all()


def test_channel_tdpa_bounds_what_the_four_channel_master_puts_out() -> None:
    # W_M = 0.5 J; the rendered force would take 100 N * 1 m/s * 0.01 s = 1 J out of the channel
    ctl = MasterController(1, 0.01)
    p = _master(c2=1.0, k_m_N_m=0.0, b_m_Ns_m=0.0)
    p = replace(p, channel_tdpa=True, beta_max_Ns_m=1e6, force_limit_N=1e3)
    step = ctl.step(p, MasterInputs(A([0.0]), A([1.0]), A([0.0]), A([-100.0]), A([0.5]),
                                    x_s_received=A([0.0]), v_s_received=A([0.0])))
    assert step.beta[0] == pytest.approx(50.0)
    assert step.w_m[0] == pytest.approx(0.0, abs=1e-12)


def test_slave_adds_c3_fh_and_its_pc_shift_excludes_it() -> None:
    ctl = SlaveController(1)
    p = SlaveControllerParams(tdpa=False, c3=1.0)
    s = ctl.step(p, x_cmd=A([0.01]), v_cmd=A([0.0]), x_s=A([0.0]), v_s=A([0.0]), dt=DT, f_h_cmd=A([7.0]))
    assert s.f_c[0] == pytest.approx(2500.0 * 0.01 + 7.0)
    assert s.x_ref[0] == pytest.approx(0.01)  # the position part only
    # with the PC: the limited force's equivalent reference is x_s + (F_allowed - K_d dv - C3 F_h) / K_p
    ctl = SlaveController(1)
    p = SlaveControllerParams(tdpa=True, e0_J=1e-4, c3=1.0)
    s = ctl.step(p, x_cmd=A([0.01]), v_cmd=A([0.0]), x_s=A([0.0]), v_s=A([0.5]), dt=DT, f_h_cmd=A([7.0]))
    assert bool(s.limited[0])
    allowed = 1e-4 / (0.5 * DT)
    assert s.f_c[0] == pytest.approx(allowed)
    assert s.x_app[0] == pytest.approx((allowed - 40.0 * (0.0 - 0.5) - 7.0) / 2500.0)


def test_parameters_are_validated() -> None:
    with pytest.raises(MasterParamError, match="architecture"):
        MasterParams(architecture="three_channel")
    with pytest.raises(MasterParamError, match="k_m_N_m"):
        MasterParams(k_m_N_m=-1.0)
    with pytest.raises(SlaveParamError, match="c3"):
        SlaveControllerParams(c3=float("nan"))


@pytest.fixture(scope="module")
def offline() -> dict[str, object]:
    cases = load_cases()
    return {
        "fig14": run_lockstep(case_values({}, cases["fig14_tdpa"], FOUR_CHANNEL)),
        "fig13": run_lockstep(case_values({}, cases["fig13_model_based"], FOUR_CHANNEL)),
        "fig14_p_fc": run_lockstep(case_values({}, cases["fig14_tdpa"], [])),
    }


@pytest.mark.parametrize("name", ["fig14", "fig13"])
def test_four_channel_runs_are_stable_passive_and_reach_the_wall(offline, name: str) -> None:
    r = offline[name]
    m = r.metrics
    assert m["stable"] and m["peak_fe_N"] > 15.0
    assert m["passivity_violation_J"] <= 1e-6
    # both channel observers stay non-negative (the slave's includes its initial budget E0)
    assert r.series["w_m"].min() >= -1e-9 and r.series["w_s"].min() >= -1e-9
    assert r.values["master_controller"]["bilateral.architecture"] == "four_channel"


def test_four_channel_tracks_contact_at_least_as_well_as_p_fc(offline) -> None:
    # the measured-force channel C2 F_e renders the wall itself, not the slave controller's force
    four, p_fc = offline["fig14"].metrics, offline["fig14_p_fc"].metrics
    assert four["nrmse_contact"] <= p_fc["nrmse_contact"]
    assert four["nrmse_free"] <= 1.1 * p_fc["nrmse_free"]


def test_both_engines_agree_on_the_four_channel_loop() -> None:
    values = case_values({}, load_cases()["fig14_tdpa"], FOUR_CHANNEL + [
        "channel.forward.jitter_s=0.003", "channel.forward.loss=0.05", "channel.backward.loss=0.05",
        "master_device_sim.sensor.noise_std=0.2"])
    a, b = (run_lockstep(values, duration_s=3.0, engine=e) for e in ENGINES)
    for name in SERIES:
        np.testing.assert_array_equal(a.series[name], b.series[name], err_msg=name)
