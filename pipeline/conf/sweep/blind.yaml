# @package _global_
# Out-of-class blind study of the diagnosis: for each nominal of diagnose.blind_nominals, datasets of
# a hidden truth (the nominal plus one mechanism written with other equations than the effect
# library's, or none; pipeline/diagnose/truths.py) on multisine or filtered-Gaussian inputs with
# white, AR(1) or 1/f noise, diagnosed without their labels, then scored. Each nominal writes its own
# folder: NOMINAL/blind/ (summary, confusion, per_effect tables), NOMINAL/figures/blind_confusion.png
# and NOMINAL/datasets/NNN/ (results.zarr, diagnosis.json). Rerunning the command resumes it.
#
# Seed split: the datasets of root seed s are SeedSequence((s, i)).
#   scoring seed 20261224 (the default below): the reported figures only; never tune on them
#   (retired: 20261222 scored protocol 2, its misses led to protocol 3; 20261223 scored protocol 3,
#   its misses led to the training visibility of pipeline/diagnose/blind.py and to protocol 4);
#   tuning seeds 1-99 (seed=N on the command line): anything looked at while developing or adjusting.
#
#   python -m pipeline +sweep=blind                                   # both nominals, scoring seed
#   python -m pipeline +sweep=blind diagnose.blind_nominals=[boucwen]  # one nominal
#   python -m pipeline +sweep=blind seed=3 diagnose.datasets=6         # a tuning run
defaults:
  - override /model: linear

seed: 20261224
data:
  # the truths' inputs are continuous band-limited signals, sampled: the README's rule says bandlimited
  input_hold: bandlimited
sweep:
  name: blind
diagnose:
  heldout: high
  seeds: 4
  generations: 150
  refit_generations: 80
  where_generations: 40
  top_k: 3
  max_effects: 2
  # training-only criterion: fpe (Akaike's FPE over the training experiments) or cv (leave one
  # training experiment out); pipeline/diagnose/core.py, step 2c
  criterion: fpe
  candidates: null
  datasets: 40
  blind_samples: 1500
  blind_nsr: 2.0
  blind_none_fraction: 0.2
  blind_nominals: [linear, boucwen]
