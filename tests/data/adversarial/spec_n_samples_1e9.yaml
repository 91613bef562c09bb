base: scenario2
n_samples: 1000000000
seed: 1
fast: true
duration: 0.2
