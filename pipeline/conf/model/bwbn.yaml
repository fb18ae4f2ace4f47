# Bouc-Wen-Baber-Noori (pipeline/models/bwbn.py): degradation and pinching, displacement in, force out,
# rate-independent (a quasi-static record may count load steps as time, fs = 1):
#   F = alpha k x + (1 - alpha) k z,  z' = h(z)/eta [A v - nu (beta |v| |z|^(n-1) z + gamma v |z|^n)],
#   eps' = z v,  A = A0 - dA eps,  nu = 1 + dnu eps,  eta = 1 + deta eps,
#   h = 1 - zeta1 exp(-(z sgn(v) - q z_u)^2 / zeta2^2),  z_u = (A / (nu (beta + gamma)))^(1/n),
#   zeta1 = zeta_s (1 - exp(-p eps)),  zeta2 = (psi + dpsi eps)(lam + zeta1).
# A0 is redundant with k and fixed at 1 (z is a displacement). Boxes for a column test in metres with the
# load normalised by weight (the Gill 1979 record: about +-0.03 m, +-0.42); references near a quick fit
# of that whole record (1.23 %). Other units: scale k, beta, gamma, psi and the d* terms accordingly.
name: bwbn
params:
  k:      {reference: 53.0,   lower: 1.0,    upper: 1.0e3, free: true, scale: log}
  alpha:  {reference: 0.09,   lower: 0.0,    upper: 0.5,   free: true}
  A0:     {reference: 1.0,    lower: 0.1,    upper: 10.0,  free: false}
  beta:   {reference: 2.5e5,  lower: 1.0,    upper: 1.0e7, free: true, scale: log}
  gamma:  {reference: 3.0e4,  lower: 1.0,    upper: 1.0e7, free: true, scale: log}
  n:      {reference: 2.6,    lower: 0.5,    upper: 4.0,   free: true}
  dA:     {reference: 3.4,    lower: 0.0,    upper: 3.0e3, free: true}
  dnu:    {reference: 3.0e3,  lower: 0.0,    upper: 1.0e4, free: true}
  deta:   {reference: 1.1e3,  lower: 0.0,    upper: 3.0e3, free: true}
  zeta_s: {reference: 0.88,   lower: 0.0,    upper: 0.99,  free: true}
  p:      {reference: 1.4e4,  lower: 1.0,    upper: 1.0e6, free: true, scale: log}
  q:      {reference: 0.29,   lower: 0.0,    upper: 0.5,   free: true}
  psi:    {reference: 1.1e-3, lower: 1.0e-4, upper: 0.1,   free: true, scale: log}
  dpsi:   {reference: 0.06,   lower: 0.0,    upper: 10.0,  free: true}
  lam:    {reference: 0.67,   lower: 0.01,   upper: 1.0,   free: true}
