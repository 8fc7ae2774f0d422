"""Errors shown to users as one line.

Any :class:`PlumebenchError` that reaches the CLI is printed as ``error: <message>`` and
exits with code 2.  The message must name the file and/or field at fault and say what is
wrong with it, in one line.
"""


import re

# numpy >= 2 scalar reprs (``np.float64(50.0)``, ``np.int64(3)``) inside a message -> the value.
_NUMPY_SCALAR_REPR = re.compile(r"\bnp\.(?:float|int|uint|bool|complex|str)\w*\(([^()]*)\)")


class PlumebenchError(Exception):
    """A user-facing error: bad input, a missing or foreign file, an invalid parameter."""

    exit_code = 2

    def __init__(self, message: str):
        # Keep the message on one line whatever the caller built, and show numbers as
        # numbers (a tuple of numpy scalars formats as "(np.int64(3), ...)").
        text = _NUMPY_SCALAR_REPR.sub(r"\1", " ".join(str(message).split()))
        super().__init__(text)


class ConfigError(PlumebenchError):
    """A scenario/parameter value is missing, unknown, of the wrong type or out of range."""


class FileFormatError(PlumebenchError):
    """A file is missing, truncated, foreign or of an unsupported format version."""


class MissingPartError(PlumebenchError, ImportError):
    """A compiled part of plumebench was not built at install time (stage 2's C core
    without a C compiler): an ImportError too, so ``except ImportError`` still sees it."""
