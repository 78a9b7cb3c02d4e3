"""Affinity Propagation: the policy that decides how a similarity is clustered at any size
(policy.py), the dense engine and its kernels, the preference, warm starts, leveraged AP, the
target-K search, the preference sweep and the label-free choice, and the scikit-learn-style
estimator. Imports motion.data and motion.similarity; beside motion.models (neither imports
the other)."""
