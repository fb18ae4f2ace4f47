# @package _global_
# Identification of any dataset in the DESIGN layout: `+sweep=identify data.path=FILE model=NAME`.
# One fit of every experiment with a summed cost, plus leave-one-experiment-out validation fits.
# Search box: derived from the record (pipeline/databox.py: a linear fit of its frequency response,
# a factor 10 either side, log-scaled) for every parameter whose bounds are not set on the command
# line (model.params.NAME.lower/upper); data.box=model keeps conf/model/NAME.yaml's. The fits table's
# `box` column says which was used.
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
