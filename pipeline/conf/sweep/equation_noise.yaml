# @package _global_
# Noise in the model equations (section 7): an unmeasured force disturbance, and noise on the
# measured input; NSR relative to the force RMS
sweep:
  name: equation_noise
  seeds: null
  studies:
    equation_noise:
      kind: noise
      noise_kinds: [force_disturbance, input_noise]
      levels: [0.1, 1, 10, 20, 40, 60, 80, 100]
      seeds: 20
