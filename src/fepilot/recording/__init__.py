"""Run logs: the CSV log of the authors' columns and MCAP files for Foxglove."""
