# @package _global_
# Tables 1-3: three stages of 100 runs, the range reduced to mean +- std (eq. 13) between stages.
# With the default DE every run finds the truth and nothing is left to reduce, so this study runs
# with the paper-like DE settings (de=paper) unless `de` is set on the command line.
sweep:
  name: ranges
  seeds: null
  studies:
    ranges:
      kind: ranges
      stages: 3
      seeds: 100
      de: {F: 0.9, CR: 0.5}
