# @package sweep
# Every simulated study of the paper into one store
defaults:
  - noise
  - equation_noise
  - ranges
  - _self_
name: paper
