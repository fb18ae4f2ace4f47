# @package _global_
# Withheld-effect check of the diagnosis: datasets of the nominal truth plus one hidden effect at a
# random severity (or none), diagnosed without their labels, then scored.
defaults:
  - override /model: linear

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
  candidates: null
  datasets: 40
  blind_samples: 1500
  blind_nsr: 2.0
  blind_none_fraction: 0.2
