# @package _global_
# The Bouc-Wen benchmark (Noel & Schoukens 2016) with the benchmark's own structure: boucwen_general
# with k3 fixed at 0 and m, c, k, A, alpha, beta, n free (A = a_b, alpha = b_b gamma, beta = b_b delta,
# n = nu; nominal [2, 10, 5e4, 0, 5e4, 800, -1100, 1]), fitted on the whole sine-sweep test record
# (153 000 samples from rest, 18 to 52 Hz) and tested on the multisine. Write the data first:
#
#   python -m pipeline.loaders boucwen_benchmark outputs/data/boucwen_benchmark.zarr
#   python -m pipeline +sweep=boucwen_benchmark
#
# The benchmark's training convention (multisines from its MATLAB simulator, 5 x 8192 samples) cannot
# be followed: no training record is in the shared data. The sweep is the one record a fit that does
# not see the multisine can use, and the whole of it is fitted (the resonance lies past sample 90 000).
# Test: the loader marks the multisine periodic (one period of a steady state), so the fits table's
# rmse_multisine is the steady-state figure: 3 periods simulated from rest, the last scored.
# Input hold: the records sample continuous inputs at 750 Hz (the sweep is exactly
# 40 sin(2 pi (18 t + t^2 / 12)) N). With the nominal parameters the multisine's steady-state RMSE is
# 1.09e-4 m with a zero-order hold, 7.28e-6 m with the linear hold, 3.5e-7 m band-limited at 4
# substeps (1.04e-6 m at 2): bandlimited, 4 substeps.
# Refinement: de.polish=true; DE alone leaves the 7 correlated parameters far from the minimum
# (seed 0 after 300 generations: n 0.84, alpha 1650, cost 1.3e-2 %); least squares from there
# reaches the same minimum on every seed.
# Measured (3 seeds, about 15 min a seed on the loaded 2-core machine, 95 % of it DE): every seed
# ends at cost 4.77e-5 %, rmse_sinesweep 4.6e-7 m, rmse_multisine 4.94e-6 m (the issue's target
# 1.0e-6 m is NOT reached; the best published black-box figure is 7.16e-6 m), parameters m +0.3 %,
# c +7.5 %, k -3.4 %, A +4.0 %, alpha -6.4 %, beta -5.7 %, n +0.5 % (target 2 %: not reached for
# c, k, A, alpha, beta). DE alone ended 55 to 270 times above that cost (tables/polish.md).
# Why: the sweep record is less consistent with the nominal system than the multisine. The nominal
# parameters reproduce the multisine to 3.5e-7 m (0.05 % of its RMS) but the sweep only to 2.6e-6 m
# (0.4 %, the error growing towards the resonance); scipy's solve_ivp (DOP853, rtol 1e-11) on the
# closed-form sweep input gives the same 5.5e-7 m over the first 40 000 samples as this pipeline, so
# the mismatch is in the record, not in our simulation. Its shape: regressed on the nominal simulation
# (8 substeps) and its derivatives, the sweep's residual is 7.2e-8 s^2 times the acceleration plus 2.8e-4
# times the displacement (2.56e-6 -> 1.0e-7 m RMS left), a passband droop 1 - (omega T)^2 / 24 with
# T ~ 0.95 / fs: the sweep's output reads like the true output averaged over about one sample (a
# sample-averaging or rate-conversion filter, sinc(omega T / 2): 2.56e-6 -> 1.4e-7 m), which the
# multisine's (decimate 'fir' in the benchmark's example script: flat to 2e-4 below 50 Hz) does not show.
# A fit of the sweep therefore absorbs a readout filter into m, k and A. Modelling that filter would
# mean choosing it from the true parameters, which a fit may not see, so it is not done. The
# sweep's minimum (cost 4.8e-5 % against the nominal parameters' 1.5e-3 %) therefore lies away from
# the nominal parameters. For comparison, the multisine's own minimum (the refinement started by hand
# near the nominal parameters; that fit sees the test) is within 0.09 % of them (multisine 2.7e-7 m,
# sweep 2.4e-6 m).
# Not done: DE on a decimated or shorter part with the refinement on the whole sweep; a fit refines
# on its own objective, and a fit started from another's population (init) reruns DE on its own.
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
