# A measured dataset in the DESIGN.md layout: `data=file data.path=FILE` (data.path alone also works)
kind: file
path: ???
# n_samples, fs, force_rms: those of the file
seed: 0
substeps: 1
# between samples the model holds the input (zoh) or interpolates it linearly (linear)
input_hold: zoh
# used only for CSV files, which cannot carry the kinds
input_kind: force
output_kind: displacement
