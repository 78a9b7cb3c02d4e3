"""The comparison clusterers (HAC, K-means, K-medoids, spectral) and their registry."""
