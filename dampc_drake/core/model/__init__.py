"""The vehicle and robot models: parameters, SO(3)/quaternion helpers, the quadrotor dynamics (paper Sec. II, eq. 1-4), the generic robot model and the MuJoCo model writer."""
