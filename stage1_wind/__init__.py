"""Stage 1: geometry -> occupancy voxel grid; wind import/generation -> ``wind.h5``."""
