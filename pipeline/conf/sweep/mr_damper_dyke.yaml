# @package _global_
# Dyke's prototype MR damper (NEES-2012-1158): displacement (cm) and command voltage (V) in, force (N)
# out, 3004.8 Hz, band-limited random displacement and random voltage. Two studies, each fitted on
# `ranran_50_fit` (the first 30 % of ranran_50, 7.4 s) and tested on `ranran_50_test` (the rest of
# that record, simulated from its start: mse_ranran_50_test) and on `ransim_u` (the other record,
# its 217 clipped samples weighted 0: mse_ransim_u):
#   voltage   spencer_damper (Spencer, Dyke, Sain & Carlson 1997) with its voltage terms free:
#             alpha, c0, c1 linear in the filtered voltage u' = -eta (u - v);
#   constant  boucwen_damper, which reads no voltage (the constant-parameter model beside it).
# Write the data first:
#
#   python -m pipeline.loaders mr_damper_dyke outputs/data/mr_damper_dyke.zarr
#   python -m pipeline +sweep=mr_damper_dyke
#
# Box (spencer_damper): the model file's, one to two decades either side of the 1997 paper's values
# for a damper of this group and period in the same units (cm, N, s, V); this record's magnitudes
# fit it: force within 1.9 kN, displacement within 0.67 cm, velocity within 59 cm/s, voltage -0.4 to
# 2.7 V (c0 v up to 1e3 N s/cm x 59 cm/s; alpha z with z near 1 cm). Here the voltage terms are
# freed in the same boxes (alpha_b [1, 1e5] N/cm/V, c0b, c1b [1e-2, 1e3] N s/cm/V, eta [1, 1e4] /s:
# a driver lag from 0.1 ms to 1 s), and A is fixed at the paper's 301: A and alpha are redundant
# (z -> s z scales them apart), as in boucwen_damper.
# Box (boucwen_damper): the model file's (c0 up to 100 N s/cm, k0 within 50 N/cm, alpha up to 1e4
# N/cm, beta, gamma [1e-3, 1e4], log): a study's own model takes its file's box, and per-study boxes
# are not supported. Its fit on ranran_50_fit ends on the edges of k0 (lower) and alpha (upper), so
# its figures are those of a constant-parameter model held in a box written for the Keio damper.
# Inputs: the displacement is an anti-aliased (100 Hz) record of a continuous stroke, interpolated
# linearly; the velocity is the providers' (the `velocity` channel). RK4 at the sample rate, 1 substep:
# enough for ranran_50 (the voltage fit's mse_ranran_50_test is the same at 4 substeps), but the best
# Spencer vector diverges on ransim_u (faster strokes, up to 95 cm/s against 59), so that column is inf;
# re-simulated at 2 substeps it scores 10.5 % there. Give data.substeps=2 for a test on ransim_u.
defaults:
  - override /model: spencer_damper

data:
  path: outputs/data/mr_damper_dyke.zarr
  input_hold: linear
  substeps: 1

# one store holds both studies: one DE setting (12 free parameters; 50 members, 500 generations)
de:
  pop_size: 50
  generations: 500

model:
  params:
    alpha_b: {free: true}
    c0b:     {free: true}
    c1b:     {free: true}
    eta:     {free: true}
    A:       {free: false}

sweep:
  name: mr_damper_dyke
  seeds: null
  studies:
    voltage:
      kind: fits
      seeds: 4
      fits:
        - {name: ranran_50_fit, experiments: [ranran_50_fit]}
      leave_one_out: false
    constant:
      kind: fits
      seeds: 4
      model: boucwen_damper
      fits:
        - {name: ranran_50_fit, experiments: [ranran_50_fit]}
      leave_one_out: false
