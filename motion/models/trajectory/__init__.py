"""The standardised-trajectory model: its registry record."""
