# Paper eqs. 19-21: u'' + P1 u' + P2 u + z = -P3 y'', z' = P4 u' - (P5 |u'||z| + P6 u'|z|^2)
name: valve_boucwen
params:
  P1: {reference: 4.767,  lower: 0.5,    upper: 60.0,    free: true}
  P2: {reference: 9457.0, lower: 2000.0, upper: 20000.0, free: true}
  P3: {reference: 1.275,  lower: 0.1,    upper: 5.0,     free: true}
  P4: {reference: 487.0,  lower: 0.0,    upper: 5000.0,  free: true}
  P5: {reference: 4.2e6,  lower: 0.0,    upper: 2.0e8,   free: true}
  P6: {reference: 9.0e6,  lower: -2.0e8, upper: 2.0e8,   free: true}
