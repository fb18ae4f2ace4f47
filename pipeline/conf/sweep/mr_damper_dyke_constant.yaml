# @package _global_
# Dyke's prototype MR damper (NEES-2012-1158), the constant-parameter model in a box of this damper's
# size: boucwen_damper (reads no voltage) fitted on `ranran_50_fit` (the first 30 % of ranran_50) and
# tested on `ranran_50_test` (the other 70 %, simulated from the record's start) and on `ransim_u`
# (217 clipped samples weighted 0). The baseline beside the voltage-dependent fit of
# `+sweep=mr_damper_dyke`, whose `constant` study can only use conf/model/boucwen_damper.yaml's box
# (written for the Keio damper's tens of newtons; that fit ends on its k0 and alpha edges).
#
#   python -m pipeline.loaders mr_damper_dyke outputs/data/mr_damper_dyke.zarr
#   python -m pipeline +sweep=mr_damper_dyke_constant
#
# Box from the fit record's magnitudes: force within 1.9 kN with a mean of -130 N, displacement
# within 0.56 cm (std 0.18 cm), velocity within 55 cm/s.
#   c0 in [0, 100] N s/cm: a purely viscous damper would need 1900 / 55 = 35; a factor 3 above.
#   k0 in [-3000, 3000] N/cm: a spring force k0 x up to the peak force at 0.6 cm.
#   x0 in [-10, 10] cm: -k0 x0 is the mean force, -130 N, with |k0| down to 13 N/cm.
#   alpha in [10, 1e6] N/cm (log): alpha z_u is the hysteretic force, up to 1.9 kN, with the yield
#     displacement z_u from 2e-3 cm to 1 cm.
#   n in [0.5, 4]; beta, gamma in [1e-3, 1e10] (log): z_u = (1 / (beta + gamma))^(1/n) from
#     0.005 cm (n = 4: 200^4 = 1.6e9) up.
# Inputs as in mr_damper_dyke.yaml: displacement interpolated linearly, the providers' velocity;
# 2 RK4 substeps per sample (the fast strokes of ransim_u).
defaults:
  - override /model: boucwen_damper

data:
  path: outputs/data/mr_damper_dyke.zarr
  input_hold: linear
  substeps: 2

model:
  params:
    c0:    {reference: 20.0,  lower: 0.0,     upper: 100.0,   free: true, scale: linear}
    k0:    {reference: 0.0,   lower: -3000.0, upper: 3000.0,  free: true, scale: linear}
    x0:    {reference: 0.0,   lower: -10.0,   upper: 10.0,    free: true, scale: linear}
    alpha: {reference: 1.0e4, lower: 10.0,    upper: 1.0e6,   free: true, scale: log}
    A:     {reference: 1.0,   lower: 0.1,     upper: 10.0,    free: false, scale: log}
    beta:  {reference: 1.0,   lower: 1.0e-3,  upper: 1.0e10,  free: true, scale: log}
    gamma: {reference: 100.0, lower: 1.0e-3,  upper: 1.0e10,  free: true, scale: log}
    n:     {reference: 2.0,   lower: 0.5,     upper: 4.0,     free: true, scale: linear}

sweep:
  name: mr_damper_dyke_constant
  seeds: null
  studies:
    constant:
      kind: fits
      seeds: 4
      de: {generations: 400}
      fits:
        - {name: ranran_50_fit, experiments: [ranran_50_fit]}
      leave_one_out: false
