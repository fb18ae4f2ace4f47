# Wen's form with free exponent n, a linear spring k and a cubic spring k3:
#   m x'' + c x' + k x + k3 x^3 + z = f,  z' = A x' - alpha |x'| |z|^(n-1) z - beta x' |z|^n
# Defaults: the paper's system (k = k3 = 0, n = 2) in an order-of-magnitude box; set bounds for your data.
name: boucwen_general
params:
  m:     {reference: 1.0,    lower: 0.1,    upper: 10.0,    free: true, scale: linear}
  c:     {reference: 20.0,   lower: 2.0,    upper: 200.0,   free: true, scale: linear}
  k:     {reference: 0.0,    lower: -1000.0, upper: 1000.0, free: false, scale: linear}
  k3:    {reference: 0.0,    lower: -1.0e9, upper: 1.0e9,   free: false, scale: linear}
  A:     {reference: 6680.0, lower: 668.0,  upper: 66800.0, free: true, scale: linear}
  alpha: {reference: 1.5,    lower: 0.15,   upper: 15.0,    free: true, scale: linear}
  beta:  {reference: -1.5,   lower: -15.0,  upper: -0.15,   free: true, scale: linear}
  n:     {reference: 2.0,    lower: 0.5,    upper: 4.0,     free: true, scale: linear}
