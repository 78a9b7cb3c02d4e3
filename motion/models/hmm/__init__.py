"""The HMM model: the Gaussian HMM, its kernels, the eq. (4) distance and its registry record."""
