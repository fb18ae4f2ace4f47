# @package _global_
# Clamped-clamped beam under impact-hammer hits, with a permanent magnet (mag_t1..3) and without
# (mec_t1..3): hammer force (N) in, beam velocity (m/s, laser vibrometer) out, 10 kHz, the first
# 0.3 s of each hit; the loader low-passes the velocity at 400 Hz (zero phase) to keep the first
# mode (129-139 Hz, 88-94 % of the power; the next are near 370, 490 and 905 Hz) and flips its sign
# (the vibrometer's axis opposes the hammer's; pipeline.loaders.duffing_beam says why). Fits a
# single-mode hardening Duffing oscillator m x'' + c x' + k x + k3 x^3 = f, read out as velocity,
# on each hit alone (one fit per hit) and scores it on every hit: the fits table's mse_E of the
# fit named E is that hit's NMSE, the other columns how a hit's model predicts the other hits.
# Write the data first:
#
#   python -m pipeline.loaders duffing_beam outputs/data/duffing_beam.zarr
#   python -m pipeline +sweep=duffing_beam
#
# The model is boucwen_general with the hysteresis off (A = 0, so z stays 0) and m, c, k, k3 free.
# Box from the records (all six hits alike) and the data's README:
#   m in [0.01, 1] kg (log): the hammer impulse over the peak velocity, 0.016-0.052 N s over
#     0.2-0.5 m/s, gives an effective mass of 0.08-0.1 kg; a decade either side.
#   k in [3e3, 3e6] N/m (log): k = m (2 pi f)^2 for that mass range and a first mode within the
#     README's 100-230 Hz (the records ring at 130-150 Hz).
#   c in [1e-3, 300] N s/m (log): c = 2 zeta m 2 pi f with zeta from 1e-4 to 0.1.
#   k3 in [1e6, 1e14] N/m^3 (log, > 0: hardening, as the README's stepped sines show): the peak
#     displacement v / (2 pi f) is about 2.3e-4 m, where k3 x^2 runs from 1e-6 to about 90 times k
#     (k = 6e4 N/m, the mid-range mass at 140 Hz).
# Hold: the hammer force is a measured continuous signal, interpolated linearly; 1 RK4 step per
# 0.1 ms sample (omega h = 0.09).
defaults:
  - override /model: boucwen_general

data:
  path: outputs/data/duffing_beam.zarr
  input_hold: linear
  substeps: 1

model:
  params:
    m:     {reference: 0.08,  lower: 0.01,  upper: 1.0,    free: true, scale: log}
    c:     {reference: 1.0,   lower: 1.0e-3, upper: 300.0, free: true, scale: log}
    k:     {reference: 6.0e4, lower: 3.0e3, upper: 3.0e6,  free: true, scale: log}
    k3:    {reference: 1.0e10, lower: 1.0e6, upper: 1.0e14, free: true, scale: log}
    A:     {reference: 0.0,   lower: 0.0,   upper: 1.0,    free: false}
    alpha: {reference: 0.0,   lower: 0.0,   upper: 1.0,    free: false}
    beta:  {reference: 0.0,   lower: -1.0,  upper: 1.0,    free: false}
    n:     {reference: 1.0,   lower: 0.5,   upper: 2.0,    free: false}

sweep:
  name: duffing_beam
  seeds: null
  studies:
    duffing_beam:
      kind: fits
      seeds: 4
      de: {generations: 300}
      fits:
        - {name: mag_t1, experiments: [mag_t1]}
        - {name: mag_t2, experiments: [mag_t2]}
        - {name: mag_t3, experiments: [mag_t3]}
        - {name: mec_t1, experiments: [mec_t1]}
        - {name: mec_t2, experiments: [mec_t2]}
        - {name: mec_t3, experiments: [mec_t3]}
      leave_one_out: false
