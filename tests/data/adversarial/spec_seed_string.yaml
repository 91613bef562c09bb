base: scenario2
n_samples: 2
seed: '1'
fast: true
duration: 0.2
