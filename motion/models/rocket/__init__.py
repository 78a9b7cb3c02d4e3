"""The MiniRocket model: the random-convolution features and its registry record."""
