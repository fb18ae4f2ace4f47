# Motion-driven Bouc-Wen damper (pipeline/models/boucwen_damper.py), displacement or velocity in, force out:
#   F = c0 v + k0 (x - x0) + alpha z,  z' = A v - gamma |v| z |z|^(n-1) - beta v |z|^n  (Spencer's names)
# A is redundant with alpha and fixed at 1: z is then a displacement, (1/(beta+gamma))^(1/n) its bound.
# Boxes for damper records in cm or mm, cm/s or mm/s and N (Keio, Labcontrol); references near a quick
# fit of the Keio estimation record with its force sign flipped: that record's force opposes the velocity
# (its sign convention), which a positive alpha cannot follow; a loader or +sweep file flips it.
# beta < 0 (a softer loading branch, |beta| <= gamma) needs `scale: linear` with a negative lower bound:
# on the Keio record it fits better (2.8 % against 3.2 % on the validation part, quick fits).
name: boucwen_damper
params:
  c0:    {reference: 1.3,   lower: -100.0, upper: 100.0, free: true}
  k0:    {reference: -1.4,  lower: -50.0,  upper: 50.0,  free: true}
  x0:    {reference: -0.5,  lower: -50.0,  upper: 50.0,  free: true}
  alpha: {reference: 375.0, lower: 1.0e-2, upper: 1.0e4, free: true,  scale: log}
  A:     {reference: 1.0,   lower: 0.1,    upper: 10.0,  free: false, scale: log}
  beta:  {reference: 1.0,   lower: 1.0e-3, upper: 1.0e4, free: true,  scale: log}
  gamma: {reference: 123.0, lower: 1.0e-3, upper: 1.0e4, free: true,  scale: log}
  n:     {reference: 2.0,   lower: 0.5,    upper: 4.0,   free: true}
