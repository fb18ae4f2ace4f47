# Paper eqs. 19-21 (eq. 21 with the sign of z restored, see pipeline/models/valve.py):
#   u'' + P1 u' + P2 u + z = -P3 y'',  z' = P4 u' - (P5 |u'| z|z| + P6 u' z^2)
# The paper's P5 = 4.2e6, P6 = 9e6 belong to its printed form and units; boxes of that size make the
# z equation stiff enough that RK4 at the sample rate diverges for nearly every member.
name: valve_boucwen
params:
  P1: {reference: 4.767,  lower: 0.5,    upper: 60.0,    free: true, scale: linear}
  P2: {reference: 9457.0, lower: 2000.0, upper: 20000.0, free: true, scale: linear}
  P3: {reference: 1.275,  lower: 0.1,    upper: 5.0,     free: true, scale: linear}
  P4: {reference: 487.0,  lower: 0.0,    upper: 1.0e4,   free: true, scale: linear}
  P5: {reference: 0.0,    lower: -5.0e3, upper: 5.0e3,   free: true, scale: linear}
  P6: {reference: 0.0,    lower: -5.0e3, upper: 5.0e3,   free: true, scale: linear}
