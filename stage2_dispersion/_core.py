"""ctypes binding of stage 2's compiled core (``_filament_core.c``, built by ``setup.py``).

The structures below mirror the C ones field by field (keep the two in step).  ctypes is
enough here: a call passes two structure addresses and a few integers (~1-2 us), and it
releases the GIL for the call's duration (the core's own helper threads do the parallel
work; see the C file's header).
"""

from __future__ import annotations

import ctypes

import numpy as np

from plumebench.errors import MissingPartError

try:
    from . import _filament_core
except ImportError as exc:  # installed without a C compiler, or a checkout never built
    raise MissingPartError("plumebench's compiled stage 2 core (_filament_core) is not built: install a C "
                           "compiler and the Python headers (Debian/Ubuntu: build-essential python3-dev), then "
                           "reinstall plumebench (`pip install .`, or `pip install -e .` in a checkout); the C "
                           "core needs POSIX threads (Linux, macOS)") from exc

_P, _I64, _D = ctypes.c_void_p, ctypes.c_int64, ctypes.c_double


class Model(ctypes.Structure):
    """What one run's calls share (``Model`` in the C file); pointers are array addresses."""
    _fields_ = [
        ("vel", _P), ("n_frames", _I64), ("nx", _I64), ("ny", _I64), ("nz", _I64),
        ("occ", _P), ("blocked", _P), ("clear", _P), ("origin", _D * 3), ("h", _D), ("inv_h", _D),
        ("trilinear", _I64), ("boundary_removes", _I64),
        ("dt", _D), ("walk_std", _D), ("gamma", _D), ("buoy_coef", _P), ("c0", _P), ("sigma0", _P),
        ("n_sources", _I64), ("poisson", _I64), ("shape", _P), ("centre", _P), ("radius", _P), ("size", _P),
        ("rate", _P), ("start", _P), ("stop", _P),
        ("keys", _P), ("accumulator", _P), ("released", _P), ("removed", _P), ("clock", _P),
        ("pos", _P), ("birth_step", _P), ("uid", _P), ("src", _P), ("cap", _I64),
        ("zig_x", _P), ("zig_ratio", _P), ("zig_r", _D),
    ]


class Steps(ctypes.Structure):
    """The steps ``step0 .. step1 - 1`` of one call (``Steps`` in the C file)."""
    _fields_ = [("step0", _I64), ("step1", _I64), ("frame0", _P), ("frame1", _P), ("weight", _P),
                ("step_keys", _P)]


lib = ctypes.CDLL(_filament_core.__file__)
for _name, _res, _args in (
        ("pb_advance_serial", ctypes.c_int, [_P, _P, _I64, _P, _P]),
        ("pb_advance_parallel", ctypes.c_int, [_P, _P, _I64, _I64, _I64, _P, _P, _P, _P]),
        ("pb_move_one", ctypes.c_int, [_P, _P, _P, _P]),
        ("pb_wind_at", None, [_P, _P, _I64, _I64, _D, _P]),
        ("pb_step_normals", None, [_P, ctypes.c_uint64, _P, _I64, _P]),
        ("pb_poisson_count", _I64, [ctypes.c_uint64, _D]),
        ("pb_set_simd", ctypes.c_int, [ctypes.c_int]),
        ("pb_pack_output", None, [_P, _P, _P, _I64, _I64, _D, _P, _D, _P, _D, _I64, _P])):
    _fn = getattr(lib, _name)
    _fn.restype, _fn.argtypes = _res, _args


def address(arr: np.ndarray, dtype, name: str = "array") -> int:
    """The data address of a C-contiguous ``dtype`` array (the core reads it in place)."""
    if arr.dtype != np.dtype(dtype) or not arr.flags.c_contiguous:
        raise TypeError(f"{name}: the compiled core needs a C-contiguous {np.dtype(dtype)} array, "
                        f"got {arr.dtype} (contiguous: {arr.flags.c_contiguous})")
    return arr.ctypes.data
