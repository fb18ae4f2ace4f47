# Paper eq. 18: u'' + P1 u' + P2 u = -P3 y''; references near Table 5's low-level fit
name: valve_linear
params:
  P1: {reference: 5.42,   lower: 0.5,    upper: 60.0,    free: true, scale: linear}
  P2: {reference: 9687.0, lower: 2000.0, upper: 20000.0, free: true, scale: linear}
  P3: {reference: 1.22,   lower: 0.1,    upper: 5.0,     free: true, scale: linear}
