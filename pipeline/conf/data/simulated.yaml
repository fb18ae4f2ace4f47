# The paper's simulated record: Gaussian force of RMS 9.92 N sampled at 250 Hz (section 6.1)
kind: simulated
path: null
n_samples: 2500
fs: 250.0
force_rms: 9.92
# fixes the excitation record; noise realisations are fixed by (level, seed) instead
seed: 0
# RK4 steps per sample, for the data and the model alike
substeps: 1
# between samples the input is held (zoh), interpolated linearly (linear) or band-limited
# (bandlimited: a record of a continuous input without content above Nyquist; see the README).
# auto: zoh for the simulated records (generated held); with data.path=FILE (no data=file), the
# hold the file declares, as data=file does
input_hold: auto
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
