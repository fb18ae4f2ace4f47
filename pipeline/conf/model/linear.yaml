# m x'' + c x' + k x = f
name: linear
params:
  m: {reference: 1.0,    lower: 0.1,   upper: 10.0,    free: true, scale: linear}
  c: {reference: 20.0,   lower: 2.0,   upper: 200.0,   free: true, scale: linear}
  k: {reference: 6680.0, lower: 668.0, upper: 66800.0, free: true, scale: linear}
