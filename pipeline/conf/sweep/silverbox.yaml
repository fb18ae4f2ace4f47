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
# Input hold: V1 and V2 are anti-aliased ADC samples of continuous signals, so bandlimited. The
# multisine's least-squares minimum (refined, 2 substeps, no warm-up) scores on the arrow without
# extrapolation 0.338 mV band-limited against 0.749 mV with the linear hold (and 10.4 mV with a
# zero-order hold, DE alone): the linear hold's lag and smoothing bias m, c, k by 4 %.
# Warm-up: data.warmup=50, the benchmark's own convention (50 samples initialise the state): the
# multisine starts while the circuit moves, and that start-up transient was about 90 % of the fit's
# cost (0.050 % against 0.0058 %); the arrow starts from a zero section, so its figure barely moves
# (0.338 mV scored from its first sample).
# Quadratic term: an equation-error fit of the multisine (band-limited derivatives) finds k2 y^2
# with k2 = -0.023 (the arrow gives -0.025), lowering the equation error by 0.8 %: a small asymmetry
# the data show, but no model of conf/model/ has a quadratic spring (the diagnosis's
# linear+quadratic_stiffness takes no band-limited hold), so the grey box stays cubic.
# Measured (4 seeds, about 1 min each on the loaded 2-core machine): every seed ends at cost
# 5.84e-3 %, m 5.374e-6, c 2.251e-4, k 0.9905, k3 3.916; RMSE on the arrow without extrapolation
# 0.336 mV (the literature's best grey- and black-box figures are about 0.26-0.3 mV), the whole arrow
# 0.422 mV, the test multisines 0.357 mV. DE alone had already found that minimum: the refinement
# lowered no seed's cost (tables/polish.md). The linear model (override above, 2 seeds): 6.58 mV.
# Box: m, c, k about a factor 5 either side of (5e-6, 2e-4, 1); it holds an equation-error least-squares
# fit of the multisine (m 5.4e-6, c 2.25e-4, k 0.99, k3 3.45, band-limited derivatives).
# k3 > 0 (a hardening spring), one order of magnitude either side of 3: at the multisine's output
# peak (0.22 V) k3 y^3 is then 1.5 % to 140 % of k y (the fit gives k3 = 3.9, 19 %).
defaults:
  - override /model: boucwen_general

data:
  path: outputs/data/silverbox.zarr
  # V1 is the measured input, sampled by the ADC like V2 after anti-aliasing, not the DAC's held
  # samples: a record of a continuous band-limited input (see the header for the three holds)
  input_hold: bandlimited
  # resonance near 69 Hz at 610 Hz: 2 substeps agree with 4 to 0.001 mV on the arrow
  substeps: 2
  # the benchmark's convention: the first 50 samples of a record initialise the state and are not
  # scored; the multisine starts while the circuit moves (its start-up transient was 90 % of the
  # fit's cost without it)
  warmup: 50

de:
  polish: true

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
      de: {polish: true}
      fits:
        - {name: multisine, experiments: [multisine]}
      leave_one_out: false
