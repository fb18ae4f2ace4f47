# jDE (Brest et al. 2006): self-adaptive per-member F and CR; F and CR here are the starting values
pop_size: 30
generations: 200
F: 0.5
CR: 0.9
strategy: jde
penalty: true
polish: false
polish_max_nfev: 200
