# A tuned gain schedule (issue 13, docs/tuning.md): lff-tune --delays 0.03 --budget 160 --seed 0 on config/lff.yaml
# (the nominal 4 kg / 2 N s/m device, TDPA, 15 + 15 ms). lff-bringup --config config/tuned_nominal.yaml,
# or lff-param load /master_controller config/tuned_nominal.yaml on a running graph.
master_controller:
  ros__parameters:
    gain:
      alpha_max: 3.9359195895353256
      k: 1.5334248287787924
      f_e0: 3.1926336376098674
