"""The feel laws and the simulated steer-by-wire plant. Pure and deterministic: numpy only."""
