# Randomised obstacle field: scenario 3's line (0, 0, 2) -> (5, 0, 2) and its disturbance family,
# with random spheres and pillars around the first 3 m of the line, the real airframe (vehicle
# radius 0.353 m, the default) and constraints between knots (the default).
#
#   dampc campaign scenarios/examples/campaign_obstacle_field.yaml --out docs/campaign_obstacle_field
#
# Every field is documented in dampc_drake/campaign.py. Re-running the command resumes.
name: obstacle_field
base: scenario3
duration: 6.0                  # s: the vehicle covers the first 3 m of the line
n_samples: 100
seed: 7
controllers: [vanilla-mpc, da-mpc]
success_rmse_m: 0.5            # success = no collision and position RMSE <= 0.5 m (detours are long)
obstacle_field:
  n_spheres: [1, 4]
  n_pillars: [0, 2]
  radius: [0.15, 0.4]          # m
  along: [0.2, 0.55]           # centres at x in [1.0, 2.75] m
  lateral: 0.3                 # m, offset from the line in y (and z for spheres)
  start_clearance: 0.2
disturbance:                   # the paper's family d(t) = a sin(omega t + phi), scaled and rephased
  amplitude_scale: [0.5, 1.5]
  omega: [0.2, 1.0]
  random_phase: true
