# Composed by Hydra: `python -m pipeline` runs one identification; `+sweep=NAME` runs a study.
defaults:
  - model: boucwen
  - data: simulated
  - de: default
  - cluster: local
  - store: zarr
  - _self_

# root of every seed in a run or sweep: runs derive their generators from it and their key
seed: 0

hydra:
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  job:
    chdir: false
  job_logging:
    loggers:
      # the scheduler's and workers' routine INFO lines would bury the progress bar and results
      distributed: {level: WARNING}
      numba: {level: WARNING}
