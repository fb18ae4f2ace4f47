# Motion-driven viscous damper (pipeline/models/viscous_damper.py), velocity or displacement in, force out:
#   F = c0 v + k0 x + f0
# The nominal of the gap diagnosis on damper records (pipeline/models/effects_motion.py). Boxes for the
# Keio record's units (cm/s, cm, N: velocity within 15.5 cm/s, force within 86 N, so a purely viscous
# damper needs c0 = 5.5 N s/cm); a measured record gets a data box from F ~ c0 v + k0 x + f0 wherever
# the command line sets none (pipeline/databox.py).
name: viscous_damper
params:
  c0: {reference: 5.0, lower: -60.0,  upper: 60.0,  free: true}
  k0: {reference: 0.0, lower: -700.0, upper: 700.0, free: true}
  f0: {reference: 0.0, lower: -500.0, upper: 500.0, free: true}
