# Spencer, Dyke, Sain & Carlson (1997) MR damper (pipeline/models/spencer_damper.py), displacement or
# velocity in (and the command voltage as the channel `voltage`), force out:
#   F = c1 y' + k1 (x - x0),  y' = (alpha z + c0 x' + k0 (x - y)) / (c0 + c1),
#   z' = -gamma |x' - y'| z |z|^(n-1) - beta (x' - y') |z|^n + A (x' - y'),
#   alpha = alpha_a + alpha_b u, c0 = c0a + c0b u, c1 = c1a + c1b u,  u' = -eta (u - v).
# References: the 1997 paper's values (cm, N, s, V); boxes one to two decades either side. The voltage
# terms (alpha_b, c0b, c1b, eta) are fixed: free them for a record with a voltage channel. RK4 is stable
# with these values from about 2 kHz (the Dyke records: 3 kHz); slower records need data.substeps.
name: spencer_damper
params:
  alpha_a: {reference: 140.0, lower: 1.0,    upper: 1.0e4, free: true,  scale: log}
  alpha_b: {reference: 695.0, lower: 1.0,    upper: 1.0e5, free: false, scale: log}
  c0a:     {reference: 21.0,  lower: 0.1,    upper: 1.0e3, free: true,  scale: log}
  c0b:     {reference: 3.5,   lower: 1.0e-2, upper: 1.0e3, free: false, scale: log}
  c1a:     {reference: 283.0, lower: 1.0,    upper: 1.0e4, free: true,  scale: log}
  c1b:     {reference: 2.95,  lower: 1.0e-2, upper: 1.0e3, free: false, scale: log}
  k0:      {reference: 46.9,  lower: -100.0, upper: 500.0, free: true}
  k1:      {reference: 5.0,   lower: -500.0, upper: 500.0, free: true}
  x0:      {reference: 14.3,  lower: -50.0,  upper: 50.0,  free: true}
  gamma:   {reference: 363.0, lower: 1.0,    upper: 1.0e5, free: true,  scale: log}
  beta:    {reference: 363.0, lower: 1.0,    upper: 1.0e5, free: true,  scale: log}
  A:       {reference: 301.0, lower: 1.0,    upper: 1.0e4, free: true,  scale: log}
  n:       {reference: 2.0,   lower: 0.5,    upper: 4.0,   free: true}
  eta:     {reference: 190.0, lower: 1.0,    upper: 1.0e4, free: false, scale: log}
