"""Build of plumebench's one compiled part, stage 2's filament core (everything else is in
pyproject.toml).  Plain C, no OpenMP: threads are Python's (see the C file's header)."""

import sys

from setuptools import Extension, setup

# No fused multiply-adds: the same seed gives the same bits whatever the CPU.  Inline sqrt
# (no errno) and no trapping math change no result.
flags = [] if sys.platform == "win32" else ["-O3", "-std=gnu11", "-ffp-contract=off", "-fno-math-errno",
                                             "-fno-trapping-math"]

# optional: where it cannot be built (no C compiler, no POSIX threads) the rest of the
# package still installs, and stage 2 says at its first use that its core is missing.
setup(ext_modules=[Extension("plumebench.stage2_dispersion._filament_core",
                             sources=["stage2_dispersion/_filament_core.c"], extra_compile_args=flags,
                             optional=True)])
