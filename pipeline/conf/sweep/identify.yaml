# @package _global_
# Identification of any dataset in the DESIGN layout: `+sweep=identify data.path=FILE model=NAME`.
# One fit of every experiment with a summed cost, plus leave-one-experiment-out validation fits.
sweep:
  name: identify
  seeds: null
  studies:
    identify:
      kind: fits
      seeds: 4
      fits:
        - {name: all, experiments: [all]}
      leave_one_out: true
