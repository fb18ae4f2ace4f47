# @package _global_
# Silverbox (Wigren & Schoukens 2013): an electronic Duffing oscillator, m y'' + d y' + a y + b y^3 = u,
# fitted on the estimation multisines and tested on the arrow (rmse_arrow_no_extrapolation in the
# fits table, in V; the benchmark reports mV). Write the data first:
#
#   python -m pipeline.loaders silverbox outputs/data/silverbox.zarr
#   python -m pipeline +sweep=silverbox                                # cubic: m, c, k, k3 free
#   python -m pipeline +sweep=silverbox model.params.k3.free=false     # linear: m, c, k free
#
# The cubic is boucwen_general with the hysteresis switched off (A = 0, so z stays 0) and k, k3 free.
# The linear model is the same one with k3 fixed at 0: a study's own `model:` loads
# conf/model/NAME.yaml with that file's bounds (the paper's: m in [0.1, 10], k in [668, 66800]),
# which cannot fit the Silverbox (m ~ 5e-6, k ~ 1 in volts), and per-study bounds are not supported,
# so this sweep has one study on the global model and the linear fit is the override above.
# Box: m, c, k about a factor 5 either side of (5e-6, 2e-4, 1); it holds an equation-error least-squares
# fit of the multisine (m 8.3e-6, c 2.5e-4, k 1.27, k3 3.2, biased by differentiating at 610 Hz).
# k3 > 0 (a hardening spring), one order of magnitude either side of 3: at the multisine's output
# peak (0.22 V) k3 y^3 is then 1.5 % to 140 % of k y (the fit gives k3 = 3.8, 18 %).
# The models start from rest at the first sample; the circuit is moving at the multisine's start
# (a start-up transient in the fit) and nearly at rest at the arrow's.
defaults:
  - override /model: boucwen_general

data:
  path: outputs/data/silverbox.zarr
  # V1 is the measured input, sampled by the ADC like V2, not the DAC's held samples: linear
  # interpolation fits it far better than a zero-order hold (cubic, arrow without extrapolation:
  # 0.75 mV against 10.4 mV; linear model 6.6 mV against 12.1 mV). Resonance near 69 Hz at
  # 610 Hz: 1 substep leaves RK4 error that the parameters absorb (that fit scores 1.9 mV when
  # re-simulated at 4 substeps); 2 substeps agree with 4 and 8 to 0.01 mV
  input_hold: linear
  substeps: 2

model:
  params:
    m:     {reference: 5.0e-6, lower: 1.0e-6, upper: 3.0e-5, free: true}
    c:     {reference: 2.0e-4, lower: 2.0e-5, upper: 2.0e-3, free: true}
    k:     {reference: 1.0,    lower: 0.3,    upper: 3.0,    free: true}
    k3:    {reference: 0.0,    lower: 0.3,    upper: 30.0,   free: true}
    A:     {reference: 0.0,    lower: 0.0,    upper: 1.0,    free: false}
    alpha: {reference: 0.0,    lower: 0.0,    upper: 1.0,    free: false}
    beta:  {reference: 0.0,    lower: -1.0,   upper: 1.0,    free: false}
    n:     {reference: 1.0,    lower: 0.5,    upper: 2.0,    free: false}

sweep:
  name: silverbox
  seeds: null
  studies:
    silverbox:
      kind: fits
      seeds: 4
      fits:
        - {name: multisine, experiments: [multisine]}
      leave_one_out: false
