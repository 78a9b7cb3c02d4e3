"""The DTW model: the multichannel DTW distance and its registry record."""
