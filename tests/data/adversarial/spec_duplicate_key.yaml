base: scenario2
duration: 0.2
fast: true
n_samples: 2
seed: 1
seed: 2
