# @package _global_
# Every simulated study of the paper into one store
defaults:
  - noise
  - equation_noise
  - ranges
  - _self_
sweep:
  name: paper
