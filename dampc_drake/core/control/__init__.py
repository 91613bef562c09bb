"""Controllers built on the solver: the MPC loop with recovery (Problem 2), its LQR fallback, L1-NMPC and the robot/generic-quadrotor MPCs."""
