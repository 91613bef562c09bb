name: adv
description: 'Obstacle avoidance (paper Fig. 10): straight-line reference (0, 0, 2)
  -> (5, 0, 2) over 10 s through two spheres, d(t) = sin(pi t / 7) [0.5, 0.5, -0.5,
  0.1, 0.1, 0.1] (world force N, torque N m); DA-MPC tightens the obstacle constraints
  by the bound of eq. 45.'
duration: 1.2
p0:
- 0.0
- 0.0
- 2.0
reference:
  type: LinearReference
  p0:
  - 0
  - 0
  - 2
  p1:
  - 1.0e+200
  - 0
  - 2
  duration: 10.0
disturbance:
  type: SinusoidalWrench
  offset:
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  amplitude:
  - 0.5
  - 0.5
  - -0.5
  - 0.1
  - 0.1
  - 0.1
  omega:
  - 0.4487989505128276
  - 0.4487989505128276
  - 0.4487989505128276
  - 0.4487989505128276
  - 0.4487989505128276
  - 0.4487989505128276
  phase:
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
obstacles:
- kind: sphere
  center:
  - 1.5
  - 0.0
  - 1.8
  radius: 0.4
- kind: sphere
  center:
  - 3.2
  - 0.0
  - 2.2
  radius: 0.4
controllers:
- vanilla-mpc
- da-mpc
disturbance_intervals:
- t0: 0.0
  t1: 1.2
  label: sinusoidal wrench
plant_dt: 0.001
ndob_dt: 0.001
mpc_dt: 0.01
horizon_dt: 0.05
horizon_steps: 20
ndob_gamma2: 0.02
bound_dt: 0.005
vehicle_radius: null
intersample: true
plant: mujoco
plant_mismatch: null
is_fast: true
