# A measured dataset in the dataset layout (README, "Datasets"): `data=file data.path=FILE` (data.path alone also works)
kind: file
path: ???
# n_samples, fs, force_rms: those of the file
seed: 0
substeps: 1
# between samples the input is held (zoh), interpolated linearly (linear) or band-limited
# (bandlimited: a record of a continuous input without content above Nyquist; see the README);
# auto takes the hold the dataset declares (its attribute input_hold, written by its loader), zoh
# where it declares none (a CSV, a dataset written by hand)
input_hold: auto
# an experiment marked periodic (one period of a steady state) is simulated over this many
# periods from rest and scored on the last
periods: 3
# samples at the start of every simulated record left out of the cost and the scores
warmup: 0
# the search box: auto takes it from the record (pipeline/databox.py) for every parameter whose
# bounds are not set on the command line or in a sweep file; model keeps conf/model/NAME.yaml's
box: auto
# for CSV files only, which cannot carry them (Zarr and NetCDF files say their own):
# data.input_kind=force data.output_kind=displacement, data.input_channels=[voltage]
input_kind: null
output_kind: null
input_channels: null
