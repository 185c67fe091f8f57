"""Lap time of a setup: the ride feeds grip and downforce back into the lap."""
