"""The DMP model: the primitive (eq. 1-3), its kernels and features, and its registry record."""
