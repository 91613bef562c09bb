# Realistic loop against sensor noise: scenario 2 (circle under the paper's sinusoidal force),
# cut to 4 s with the MPC at 100 Hz, with the --realistic preset (motion capture + IMU, Kalman estimator, 30 ms rotor lag,
# 2 ms latency) at 0.3x, 1x and 3x its sensor noise, 30 seeded samples per level.
#
#   dampc campaign scenarios/examples/campaign_noise_scenario2.yaml --out docs/campaign_noise_scenario2
name: noise_scenario2
base: scenario2
duration: 4.0
fast: true                     # MPC at 100 Hz (the paper's 500 Hz would take 5x longer here)
n_samples: 90
seed: 11
controllers: [vanilla-mpc, l1-nmpc, da-mpc]
success_rmse_m: 0.1
noise_levels: [0.3, 1.0, 3.0]
