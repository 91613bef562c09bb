"""The optimal-control problem and the IP-DDP solver (paper Sec. IV): problem data, the solver's model Protocol, compiled kernels, the numpy reference and warm starts."""
