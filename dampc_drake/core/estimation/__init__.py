"""Disturbance and state estimation: the NDOB (paper Sec. III, eq. 13-18), its generic form, and the realistic loop's state estimator."""
