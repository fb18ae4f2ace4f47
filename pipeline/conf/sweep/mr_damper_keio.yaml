# @package _global_
# The Keio MR damper (MATLAB mrdamper; Wang, Sano, Chen & Huang 2009): velocity (cm/s) in, force (N)
# out, 200 Hz, constant 1.25 V. Fits a Bouc-Wen damper (boucwen_damper, A = 1) on the `estimation`
# record (samples 0-1999) and tests it on `validation` (the whole record simulated from its start,
# scored on samples 2000-3498: mse_validation in the fits table).
# Write the data first (the loader flips the recorded force so that it follows the velocity):
#
#   python -m pipeline.loaders mr_damper_keio outputs/data/mr_damper_keio.zarr
#   python -m pipeline +sweep=mr_damper_keio
#
# The generic check `+sweep=identify data.path=... model=boucwen_damper` takes its box from the
# record (pipeline/databox.py); this file keeps a box written by hand from the record's magnitudes:
# velocity within 15.5 cm/s, force within 86 N, stroke (the integrated velocity) 2.2-2.7 cm peak
# to peak, i.e. X ~ 1.2 cm.
#   c0 in [0, 25] N s/cm: a purely viscous damper would need 86 / 15.5 = 5.5; a factor 4 above.
#   k0 in [-70, 70] N/cm: a spring force k0 X up to the peak force.
#   x0 in [-3, 3] cm: the integrated displacement is detrended, so its origin is within a stroke.
#   alpha in [1, 1e4] N/cm (log): alpha z_u is the hysteretic force, up to 86 N, with the yield
#     displacement z_u from 0.01 cm to 3 cm.
#   n in [0.5, 4]; gamma in [1e-2, 1e4] (log), beta in [-1e4, 1e4]: z_u = (1 / (beta + gamma))^(1/n)
#     from 0.1 cm up for every n <= 4 ((1 / 0.1)^4 = 1e4), with |beta| <= gamma for a bounded loop.
# Refinement: de.polish=true, as +sweep=identify: after 400 generations the four seeds ended at
# training costs 2.215-2.515 %; polished, three of four meet at the lowest (2.2153 %).
# Hold: the one the dataset declares (band-limited: the velocity is a smooth signal estimated from a
# 1 kHz displacement, 99.9 % of its power below 43 Hz), RK4 at the sample rate.
defaults:
  - override /model: boucwen_damper

data:
  path: outputs/data/mr_damper_keio.zarr

model:
  params:
    c0:    {reference: 2.0,   lower: 0.0,    upper: 25.0,   free: true, scale: linear}
    k0:    {reference: -1.0,  lower: -70.0,  upper: 70.0,   free: true, scale: linear}
    x0:    {reference: 0.0,   lower: -3.0,   upper: 3.0,    free: true, scale: linear}
    alpha: {reference: 400.0, lower: 1.0,    upper: 1.0e4,  free: true, scale: log}
    A:     {reference: 1.0,   lower: 0.1,    upper: 10.0,   free: false, scale: log}
    beta:  {reference: 0.0,   lower: -1.0e4, upper: 1.0e4,  free: true, scale: linear}
    gamma: {reference: 50.0,  lower: 1.0e-2, upper: 1.0e4,  free: true, scale: log}
    n:     {reference: 2.0,   lower: 0.5,    upper: 4.0,    free: true, scale: linear}

sweep:
  name: mr_damper_keio
  seeds: null
  studies:
    keio:
      kind: fits
      seeds: 4
      de: {generations: 400, polish: true}
      fits:
        - {name: estimation, experiments: [estimation]}
      leave_one_out: false
