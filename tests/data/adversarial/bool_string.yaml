name: adv
description: 'Circle tracking under a sinusoidal disturbance (paper Fig. 9): horizontal
  circle of radius 1 m at z = 1 m centred at the origin, starting at (1, 0, 1), counter-clockwise
  seen from above, period 10 s (two turns in 20 s); d(t) = [1.2 + 0.15 sin(0.4 pi
  t), 0.5 + 0.2 sin(2 pi t), 2 + 0.4 sin(pi t), 0, 0, 0] (world force, N).'
duration: 1.2
p0:
- 1.0
- 0.0
- 1.0
reference:
  type: CircleReference
  center:
  - 0.0
  - 0.0
  radius: 1.0
  period: 10.0
  z: 1.0
  ccw: true
disturbance:
  type: SinusoidalWrench
  offset:
  - 1.2
  - 0.5
  - 2.0
  - 0.0
  - 0.0
  - 0.0
  amplitude:
  - 0.15
  - 0.2
  - 0.4
  - 0.0
  - 0.0
  - 0.0
  omega:
  - 1.2566370614359172
  - 6.283185307179586
  - 3.141592653589793
  - 0.0
  - 0.0
  - 0.0
  phase:
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
obstacles: []
controllers:
- vanilla-mpc
- l1-nmpc
- da-mpc
disturbance_intervals:
- t0: 0.0
  t1: 1.2
  label: sinusoidal force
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
is_fast: 'yes'
