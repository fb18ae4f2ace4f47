# Paper eq. 11; bounds one order of magnitude either side of the reference (section 6.2)
name: boucwen
params:
  m:     {reference: 1.0,    lower: 0.1,   upper: 10.0,    free: true, scale: linear}
  c:     {reference: 20.0,   lower: 2.0,   upper: 200.0,   free: true, scale: linear}
  alpha: {reference: 1.5,    lower: 0.15,  upper: 15.0,    free: true, scale: linear}
  beta:  {reference: -1.5,   lower: -15.0, upper: -0.15,   free: true, scale: linear}
  A:     {reference: 6680.0, lower: 668.0, upper: 66800.0, free: true, scale: linear}
