# Viscous Dahl friction damper (pipeline/models/dahl.py), displacement or velocity in, force out:
#   F = Kx v + Kw w + k0 x + F0,  w' = rho (v - |v| w)   (|w| <= 1: Kw is the friction force)
# Boxes for the Labcontrol records (mm, mm/s, N); references near a quick fit of ensaio_A_1 (2.5 %).
# RK4 needs rho |v| h below about 2.8 (h = dt / substeps): rho = 20 /mm at 60 mm/s and 100 Hz needs
# data.substeps=8.
name: dahl
params:
  Kx:  {reference: 12.0,  lower: 0.0,    upper: 100.0, free: true}
  Kw:  {reference: 300.0, lower: 0.1,    upper: 1.0e4, free: true, scale: log}
  rho: {reference: 20.0,  lower: 1.0e-2, upper: 100.0, free: true, scale: log}
  k0:  {reference: 0.0,   lower: -50.0,  upper: 50.0,  free: false}
  F0:  {reference: 0.0,   lower: -500.0, upper: 500.0, free: false}
