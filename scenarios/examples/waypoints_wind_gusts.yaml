# Your own reference and disturbance: `dampc run scenarios/examples/waypoints_wind_gusts.yaml`
#
# The reference is read from a CSV file of time-stamped waypoints (columns t,x,y,z[,yaw]; path
# relative to this file), interpolated by a clamped cubic spline (position and velocity
# feed-forward, held at the end points). With a yaw column the reference attitude is hover turned
# by the yaw, and the MPC tracks it (dampc_drake/core/profiles.py, WaypointReference). The same
# waypoints can be written inline:
#   reference: {type: WaypointReference, times: [0, 3, 6], positions: [[0, 0, 1], [1, 0, 1.2], [1, 1, 1.2]],
#               yaw: [0, 1.5708, 3.1416]}         # or yaw: 0.5 (constant), or no yaw at all
# The disturbance is a sum of profiles: a constant push with sinusoidal gusts, plus the wind of a
# Dryden turbulence model (MIL-F-8785C) acting through a linear drag.
name: waypoints_wind_gusts
description: >-
  A 1 m square from CSV waypoints, turning the nose 90 degrees per side, in a 2.2 m/s wind with
  Dryden turbulence (low-altitude MIL-F-8785C parameters for 3 m height, W20 = 3 m/s) and
  sinusoidal gusts.
duration: 12.0                   # s
p0: [0.0, 0.0, 1.0]              # m, start at rest, level (yaw 0)
reference:
  type: WaypointReference
  file: waypoints_square.csv     # t [s], x, y, z [m], yaw [rad]
disturbance:                     # world wrench at the CoM: the sum of the profiles below
  sum:
    - type: SinusoidalWrench     # constant part plus sinusoidal gusts
      offset: [0.3, 0.0, 0.0, 0.0, 0.0, 0.0]          # N, N m
      amplitude: [0.3, 0.2, 0.2, 0.01, 0.01, 0.005]   # N, N m
      omega: [1.3, 2.1, 0.7, 3.0, 2.5, 1.0]           # rad/s
      phase: [0.0, 1.0, 2.0, 0.0, 0.5, 0.0]           # rad
    - type: DrydenGust           # force = drag * (mean_wind + gust), world frame
      mean_wind: [2.0, 1.0, 0.0]                      # m/s
      intensity: [0.589, 0.589, 0.3]                  # m/s, sigma_u, sigma_v, sigma_w
      length_scale: [23.05, 23.05, 3.048]             # m, L_u, L_v, L_w
      airspeed: 2.24                                  # m/s, about |mean_wind| for a hovering vehicle
      drag: [0.35, 0.35, 0.35]                        # N s/m, linear drag coefficient per axis
      seed: 7                                         # same seed, same gusts
obstacles: []
controllers: [vanilla-mpc, l1-nmpc, da-mpc]
disturbance_intervals:
  - {t0: 0.0, t1: 12.0, label: "wind and gusts"}
