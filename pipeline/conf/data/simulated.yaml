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
# between samples the model holds the input (zoh) or interpolates it linearly (linear)
input_hold: zoh
input_kind: force
output_kind: displacement
