"""The data layer: the capture format, segmentation, the block generator, the
clustering metrics and the trajectory standardiser. Imports nothing of motion but settings."""
