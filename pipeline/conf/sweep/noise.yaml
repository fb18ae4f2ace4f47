# @package _global_
# Table 4: output noise at eight NSR levels, 20 seeds each
sweep:
  name: noise
  seeds: null
  studies:
    noise:
      kind: noise
      noise_kinds: [output]
      levels: [0.1, 1, 10, 20, 40, 60, 80, 100]
      seeds: 20
