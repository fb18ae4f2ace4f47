# @package _global_
# DE variants on the noise-free reference problem over the one-order-of-magnitude box: success rate
# (share of seeds reaching MSE < 1e-6 %) and evaluations to that target, per setting.
sweep:
  name: de_settings
  seeds: null
  studies:
    de_settings:
      kind: noise
      noise_kinds: [output]
      levels: [0]
      seeds: 20
      settings:
        rand_F0.5_CR0.9: {strategy: rand1bin, F: 0.5, CR: 0.9}
        rand_F0.9_CR0.5_paper: {strategy: rand1bin, F: 0.9, CR: 0.5}
        rand_F0.7_CR0.9: {strategy: rand1bin, F: 0.7, CR: 0.9}
        rand_F0.5_CR0.5: {strategy: rand1bin, F: 0.5, CR: 0.5}
        rand_F0.3_CR0.9: {strategy: rand1bin, F: 0.3, CR: 0.9}
        rand_F0.5_CR0.9_pop15: {strategy: rand1bin, F: 0.5, CR: 0.9, pop_size: 15}
        rand_F0.5_CR0.9_pop50: {strategy: rand1bin, F: 0.5, CR: 0.9, pop_size: 50}
        best_F0.5_CR0.9: {strategy: best1bin, F: 0.5, CR: 0.9}
        best_F0.9_CR0.5: {strategy: best1bin, F: 0.9, CR: 0.5}
        best_F0.7_CR0.9: {strategy: best1bin, F: 0.7, CR: 0.9}
        jde_pop30: {strategy: jde}
        jde_pop50: {strategy: jde, pop_size: 50}
        jde_pop15: {strategy: jde, pop_size: 15}
