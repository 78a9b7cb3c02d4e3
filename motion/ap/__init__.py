"""Affinity Propagation: the dense engine and its kernels, leveraged AP, the target-K search,
the preference sweep and the label-free choice, and the scikit-learn-style estimator.
Imports motion.data and motion.similarity.matrices; beside motion.models (neither imports the
other)."""
