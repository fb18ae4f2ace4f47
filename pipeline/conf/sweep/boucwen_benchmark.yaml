# @package _global_
# The Bouc-Wen benchmark (Noel & Schoukens 2016) with the benchmark's own structure: boucwen_general
# with k3 fixed at 0 and m, c, k, A, alpha, beta, n free (A = a_b, alpha = b_b gamma, beta = b_b delta,
# n = nu; nominal [2, 10, 5e4, 0, 5e4, 800, -1100, 1]), fitted on the first 20 000 samples of the
# sine-sweep test record and tested on the multisine. Write the data first:
#
#   python -m pipeline.loaders boucwen_benchmark outputs/data/boucwen_benchmark.zarr --segment sinesweep:0:20000
#   python -m pipeline +sweep=boucwen_benchmark
#
# The segment starts the record, from rest: 18.6-23 Hz, output RMS 3.4e-4 to 4e-4 m. A segment
# through the resonance (samples 90 000-120 000, 38-45 Hz) starts while the system moves: a model
# started from rest there fits a start-up transient, and the fit's minimum (cost 0.049 % against the
# nominal parameters' 0.060 %) predicts the multisine 4 times worse than this one's.
# Test: the tables' multisine figures simulate its one period from rest, but the record is one period
# of a periodic steady state; with the nominal parameters the RMSE is 4.7e-5 m from rest and 7.3e-6 m
# over the second of two periods. Compute the steady-state figure from the stored best vectors.
# Input hold: the records sample a continuous input at 750 Hz. A zero-order hold gives 16 % RMS error
# with the nominal parameters (1.1e-4 m), the linear hold 1.1 % (7.3e-6 m: 2, 3 or 4 substeps alike),
# about the published black-box best; a band-limited input reaches the README's 2.3e-7 m.
# Box: a factor of about 3 either side of the nominal magnitudes (one decade wide), beta < 0.
defaults:
  - override /model: boucwen_general

data:
  path: outputs/data/boucwen_benchmark.zarr
  input_hold: bandlimited
  substeps: 4
  periods: 3

de:
  polish: true

model:
  params:
    m:     {reference: 2.0,     lower: 0.6,     upper: 6.0,     free: true}
    c:     {reference: 10.0,    lower: 3.0,     upper: 30.0,    free: true}
    k:     {reference: 5.0e4,   lower: 1.5e4,   upper: 1.5e5,   free: true}
    k3:    {reference: 0.0,     lower: -1.0,    upper: 1.0,     free: false}
    A:     {reference: 5.0e4,   lower: 1.5e4,   upper: 1.5e5,   free: true}
    alpha: {reference: 800.0,   lower: 250.0,   upper: 2500.0,  free: true}
    beta:  {reference: -1100.0, lower: -3500.0, upper: -350.0,  free: true}
    n:     {reference: 1.0,     lower: 0.5,     upper: 2.0,     free: true}

sweep:
  name: boucwen_benchmark
  seeds: null
  studies:
    benchmark:
      kind: fits
      seeds: 3
      # 7 correlated parameters: the best cost still falls after 200 generations
      de: {generations: 300, polish: true}
      fits:
        - {name: sinesweep, experiments: [sinesweep]}
      leave_one_out: false
