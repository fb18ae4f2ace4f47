# DE/rand/1/bin, population 30, 200 generations (section 6.2); F and CR found while planning
pop_size: 30
generations: 200
F: 0.5
CR: 0.9
strategy: rand1bin
penalty: true
polish: false
polish_max_nfev: 200
