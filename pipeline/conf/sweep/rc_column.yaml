# @package _global_
# Reinforced-concrete column under quasi-static reversed cyclic displacement (Gill, Park & Priestley
# 1979, PEER Structural Performance Database): lateral displacement (m) in, lateral load / weight (-)
# out, 481 load steps and no time base. Fits the Bouc-Wen-Baber-Noori model (bwbn: degradation and
# pinching, rate-independent) twice, each simulated over the whole record from its first step:
#   `record`    on every step, scored on every step (mse_record);
#   `first_60`  on steps 0-288 only (weight 0 after), scored on steps 289-480 (mse_last_40).
# Write the data first (the loader adds the two weighted views of the one record):
#
#   python -m pipeline.loaders rc_column outputs/data/rc_column.zarr
#   python -m pipeline +sweep=rc_column
#
# Time: the layout's `time` counts load steps (fs = 1); bwbn's rates are all proportional to the
# displacement rate, so its output depends on the displacement path only. The linear hold makes the
# path between two steps the straight line; 4 substeps, since one step (up to 1 mm) crosses a fair
# part of a loop whose yield displacement is a few mm.
# Box: conf/model/bwbn.yaml's, written for this record's magnitudes (displacement within 0.031 m, load
# within 0.42): k in [1, 1e3] per m (the first step, 1 mm to a load of 0.14, is a secant of 140),
# alpha in [0, 0.5] (post-yield stiffness ratio), beta, gamma in [1, 1e7] (log; an ultimate
# displacement z_u = (A / (nu (beta + gamma)))^(1/n) from about 0.3 mm to the stroke for n = 2),
# degradation rates d* up to 1e4 per m^2 of dissipated energy (eps = int z dx stays below about
# 5e-3 m^2: a 0.47 m displacement path times |z| < 0.01 m, so d* eps spans 0-50), pinching zeta_s in [0, 0.99], q in [0, 0.5], psi in [1e-4,
# 0.1] m (log), lam in [0.01, 1]. 13 free parameters: 60 members.
# Budget: the whole-record cost has two basins, 1.05 % (n near 2, z_u a few mm) and 1.37 % (n near
# 0.8, z_u beyond the stroke), and DE settles in one per seed. On tuning seeds 100-107, 600
# generations reached the lower one from 1 start in 8, 1500 generations from 3 in 8 (population 120
# or jDE at 600: 1 in 8). 8 seeds of 1500 generations, so that the whole-record figure does not hang
# on one lucky start: the sweep's own 8 reached 1.048 and 1.137 %, so 5 of 16 starts got under
# 1.2 %, and all 8 miss with a chance of about (11/16)^8 = 5 % (with 4 seeds of 600, (3/4)^4 = 32 %).
# About 4 minutes on 2 cores.
defaults:
  - override /model: bwbn

data:
  path: outputs/data/rc_column.zarr
  input_hold: linear
  substeps: 4

sweep:
  name: rc_column
  seeds: null
  studies:
    rc_column:
      kind: fits
      seeds: 8
      de: {pop_size: 60, generations: 1500}
      fits:
        - {name: record, experiments: [record]}
        - {name: first_60, experiments: [first_60]}
      leave_one_out: false
