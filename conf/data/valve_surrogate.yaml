# The surrogate valve plant of pipeline.surrogate (section 8 stand-in for the EDF records)
kind: valve_surrogate
path: null
n_samples: null
fs: null
force_rms: null
# fixes the surrogate's excitation and noise
seed: 0
substeps: 1
input_kind: base_acceleration
output_kind: acceleration
