# @package _global_
# Section 8 on the surrogate valve plant: linear fits per level with their cross MSE (Table 5), a
# Bouc-Wen fit on the low level, the two-step identification (the high-level DE starts from the
# low-level final population) and a joint fit of both levels.
defaults:
  - override /data: valve_surrogate
  - override /model: valve_boucwen

sweep:
  name: experimental
  seeds: null
  studies:
    linear:
      kind: fits
      model: valve_linear
      seeds: 10
      fits:
        - {name: low, experiments: [low]}
        - {name: high, experiments: [high]}
    boucwen:
      kind: fits
      model: valve_boucwen
      seeds: 10
      fits:
        - {name: low, experiments: [low]}
        - {name: two_step, experiments: [high], init: low}
        - {name: joint, experiments: [low, high]}
