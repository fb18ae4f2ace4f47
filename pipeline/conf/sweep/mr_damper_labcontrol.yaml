# @package _global_
# The Labcontrol (UTFPR) MR damper on a harmonically driven shaking table: position (mm) in, with the
# recorded velocity (mm/s) as a channel, force (N) out; the 65 distinct tests at 100 Hz in one
# dataset (the 50 Hz and 66.7 Hz tests need their own: pipeline.loaders.mr_damper_labcontrol(ts=...)).
# Fits a Bouc-Wen damper (boucwen_damper, A = 1) on each of the five tests of the lab log's A series
# ensaio_A_1 ... ensaio_A_5 (one setting, stroke amplitude from about 10 mm down), one fit per test,
# and scores every fit on every test: the fits table is the cross-test matrix (rows: fitted on,
# columns mse_E), its 5 x 5 block the A series and the other 60 columns the other series and settings.
# Write the data first:
#
#   python -m pipeline.loaders mr_damper_labcontrol outputs/data/mr_damper_labcontrol.zarr
#   python -m pipeline +sweep=mr_damper_labcontrol
#
# Box from the A series' magnitudes (tests_index.csv): stroke 17-21 mm peak to peak (X ~ 10 mm),
# velocity within 59 mm/s, force -820 ... +1010 N with a mean of 100-130 N (a force at rest: 95 N at
# the first sample of ensaio_A_1).
#   c0 in [0, 50] N s/mm: a purely viscous damper would need 1010 / 59 = 17; a factor 3 above.
#   k0 in [-100, 100] N/mm: a spring force k0 X up to the peak force.
#   x0 in [-300, 300] mm: -k0 x0 is the force at rest, 100 N or so, with k0 down to 0.3 N/mm.
#   alpha in [1, 1e5] N/mm (log): alpha z_u is the hysteretic force, up to 1000 N, with the yield
#     displacement z_u from 0.01 mm to 10 mm.
#   n in [0.5, 4]; beta, gamma in [1e-4, 1e4] (log, as in the model file): z_u = (1 / (beta +
#     gamma))^(1/n) from 0.1 mm (n = 4) to 10 mm and more.
# Hold: position and velocity are records of a continuous stroke, interpolated linearly; 4 RK4
# substeps per 10 ms sample (the Wen rate v / z_u reaches 600 / s at 60 mm/s and z_u = 0.1 mm).
defaults:
  - override /model: boucwen_damper

data:
  path: outputs/data/mr_damper_labcontrol.zarr
  input_hold: linear
  substeps: 4

model:
  params:
    c0:    {reference: 5.0,   lower: 0.0,    upper: 50.0,   free: true, scale: linear}
    k0:    {reference: 1.0,   lower: -100.0, upper: 100.0,  free: true, scale: linear}
    x0:    {reference: -50.0, lower: -300.0, upper: 300.0,  free: true, scale: linear}
    alpha: {reference: 300.0, lower: 1.0,    upper: 1.0e5,  free: true, scale: log}
    A:     {reference: 1.0,   lower: 0.1,    upper: 10.0,   free: false, scale: log}
    beta:  {reference: 1.0,   lower: 1.0e-4, upper: 1.0e4,  free: true, scale: log}
    gamma: {reference: 1.0,   lower: 1.0e-4, upper: 1.0e4,  free: true, scale: log}
    n:     {reference: 2.0,   lower: 0.5,    upper: 4.0,    free: true, scale: linear}

sweep:
  name: mr_damper_labcontrol
  seeds: null
  studies:
    labcontrol:
      kind: fits
      seeds: 4
      de: {generations: 400}
      fits:
        - {name: ensaio_A_1, experiments: [ensaio_A_1]}
        - {name: ensaio_A_2, experiments: [ensaio_A_2]}
        - {name: ensaio_A_3, experiments: [ensaio_A_3]}
        - {name: ensaio_A_4, experiments: [ensaio_A_4]}
        - {name: ensaio_A_5, experiments: [ensaio_A_5]}
      leave_one_out: false
