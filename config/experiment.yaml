# Cases of the offline reproduction (lff-experiment). Each case overrides node parameters of
# config/lff.yaml ({node: {param: value}}); everything not named here comes from that file.
# Paper Sec. 2.2 and 5: Figs. 4-7 (constant gain, with/without delay, TDPA), 12-14 (varying gain).
cases:
  fig4_const_nodelay:
    description: "constant alpha 1.4, C2 2.4, no delay (Fig. 4): transparent"
    master_controller: {gain.schedule: constant, passivity.method: none, bilateral.c2: 2.4, bilateral.channel_tdpa: false}
    slave: {controller.tdpa: false}
    channel: {forward.delay_s: 0.0, backward.delay_s: 0.0}
  fig5_const_delay:
    description: "constant alpha 1.4, C2 2.4, 30 ms round trip, no TDPA (Fig. 5): unstable at contact"
    master_controller: {gain.schedule: constant, passivity.method: none, bilateral.c2: 2.4, bilateral.channel_tdpa: false}
    slave: {controller.tdpa: false}
  fig6_noff:
    description: "no local force feedback, C2 1, 30 ms, channel TDPA (Fig. 6)"
    master_controller: {gain.schedule: none, passivity.method: none}
  fig7_const:
    description: "constant alpha 1.4, C2 1, 30 ms, channel TDPA (Fig. 7)"
    master_controller: {gain.schedule: constant, passivity.method: none}
  fig12_varying_unpassivated:
    description: "logistic alpha(F_e), no gain-port PC (Fig. 12)"
    master_controller: {gain.schedule: logistic, passivity.method: none}
  fig13_model_based:
    description: "logistic alpha(F_e), model-based damping injection eq. 9 (Fig. 13)"
    master_controller: {gain.schedule: logistic, passivity.method: model_based}
  fig14_tdpa:
    description: "logistic alpha(F_e), power-based TDPA eq. 10-11 (Fig. 14)"
    master_controller: {gain.schedule: logistic, passivity.method: tdpa}
  extra_tdpa_filtered:
    description: "fig14 with the passive force filter (gamma release 20 ms) against TDPA chatter"
    master_controller: {gain.schedule: logistic, passivity.method: tdpa, passivity.gamma_release: 0.02}
  extra_linear_tdpa:
    description: "linear alpha(F_e) (Fig. 8 left, F_e_max 20 N) with TDPA"
    master_controller: {gain.schedule: linear, gain.f_e_max: 20.0, passivity.method: tdpa}
  extra_full_dissipation:
    description: "logistic alpha(F_e) with the naive full dissipation of eq. 5"
    master_controller: {gain.schedule: logistic, passivity.method: full}
  extra_four_channel_tdpa:
    description: "fig14 with the four-channel architecture (paper Fig. 2): C2 F_e + master coupling K_m 300 N/m, B_m 40 N s/m; slave C3 F_h, C3 1"
    master_controller: {gain.schedule: logistic, passivity.method: tdpa, bilateral.architecture: four_channel}
    slave: {controller.c3: 1.0}
  extra_four_channel_model_based:
    description: "fig13 with the four-channel architecture"
    master_controller: {gain.schedule: logistic, passivity.method: model_based, bilateral.architecture: four_channel}
    slave: {controller.c3: 1.0}
