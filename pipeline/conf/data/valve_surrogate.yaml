# The surrogate valve plant of pipeline.surrogate (section 8 stand-in for the EDF records): levels "low"
# and "high", 8 s at 500 Hz each, base acceleration in, relative acceleration out, output NSR 35 %.
# A fixed file instead: `python -m pipeline.surrogate OUT.zarr --seed S`, then `data.path=OUT.zarr`.
kind: valve_surrogate
path: null
# n_samples, fs, force_rms: those of the surrogate record
# fixes the surrogate's excitation and noise
seed: 0
# RK4 steps per sample for the models. Bouc-Wen members with large P5, P6 make z' stiff: at 1 substep
# RK4 can blow up (cost +inf) where 2 substeps give a finite MSE
substeps: 1
# between samples the input is held (zoh), interpolated linearly (linear) or band-limited
# (bandlimited: a record of a continuous input without content above Nyquist; see the README)
input_hold: zoh
# an experiment marked periodic (one period of a steady state) is simulated over this many
# periods from rest and scored on the last
periods: 3
# samples at the start of every simulated record left out of the cost and the scores
warmup: 0
# the search box (a data box applies to measured records only, data.kind=file)
box: auto
# the record's kinds and a CSV's extra input channels (null: the model's defaults; a file says its own)
input_kind: null
output_kind: null
input_channels: null
