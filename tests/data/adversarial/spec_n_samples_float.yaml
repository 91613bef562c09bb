base: scenario2
duration: 0.2
fast: true
n_samples: 1.0e+9
seed: 1
