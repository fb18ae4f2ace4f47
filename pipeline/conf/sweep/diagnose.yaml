# @package _global_
# Sim-to-real gap diagnosis of a dataset against a nominal model:
#   python -m pipeline +sweep=diagnose data.path=FILE model=NAME diagnose.heldout=LABEL
# Writes diagnosis.json, report.md with figures, and every DE fit to results.zarr.
# The nominal's search box comes from the training experiments (pipeline/databox.py) wherever the
# command line sets no bounds (diagnosis.json: settings.search_box); degenerate records are refused
# before any fit (pipeline/diagnose/checks.py).
sweep:
  name: diagnose
diagnose:
  heldout: null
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
