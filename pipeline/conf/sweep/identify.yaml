# @package _global_
# Identification of any dataset in the DESIGN layout: `+sweep=identify data.path=FILE model=NAME`.
# One fit of every experiment with a summed cost, plus leave-one-experiment-out validation fits.
# Search box: derived from the record (pipeline/databox.py: a linear fit of its frequency response,
# a factor 10 either side, log-scaled) for every parameter whose bounds are not set on the command
# line (model.params.NAME.lower/upper); data.box=model keeps conf/model/NAME.yaml's. The fits table's
# `box` column says which was used.
# Refinement: de.polish=true (bounded least squares from each DE best, pipeline/polish.py). On a
# real record 200 generations of DE alone leave the seeds in different places: on the Keio damper
# the four seeds of one fit ended at training costs 2.22-3.27 % and of another 4.47-5.98 %; polished,
# three of four agree to 4 digits (2.2153 and 4.4627 %), for about 0.1 s a run.
sweep:
  name: identify
  seeds: null
  studies:
    identify:
      kind: fits
      seeds: 4
      de: {polish: true}
      fits:
        - {name: all, experiments: [all]}
      leave_one_out: true
