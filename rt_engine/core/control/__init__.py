"""Controllers as data (discrete-time blocks) and the voltage laws of the paper."""
