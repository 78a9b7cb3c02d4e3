"""Similarity matrices and what builds them at any size: dense matrices, candidate pairs,
parallel row blocks, the memory budget and the random-pair preference. Imports motion.data."""
