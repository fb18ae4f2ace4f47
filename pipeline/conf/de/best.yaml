pop_size: 30
generations: 200
F: 0.5
CR: 0.9
strategy: best1bin
penalty: true
polish: false
polish_max_nfev: 200
