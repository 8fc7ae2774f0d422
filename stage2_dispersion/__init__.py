"""Stage 2: filament dispersion (Farrell et al. 2002 as in GADEN) -> ``plume.h5``."""
