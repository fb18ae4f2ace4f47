# Settings whose spreads and best MSEs resemble the paper's Tables 1-3 (the paper gives no F, CR)
pop_size: 30
generations: 200
F: 0.9
CR: 0.5
strategy: rand1bin
penalty: true
polish: false
polish_max_nfev: 200
