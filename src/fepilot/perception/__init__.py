"""Onboard camera image -> lane pose (d, phi): detection, ground projection, histogram filter."""
