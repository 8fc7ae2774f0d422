"""Stage 3: plume playback, simulated sensors, robot + navigation, trial runner, logs."""
