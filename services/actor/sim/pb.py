"""pybullet, imported quietly.

pybullet's C module prints "pybullet build time: ..." to stderr when it loads, which would
put a second line beside every one-line CLI error. Importing it here with file descriptor 2
pointed at /dev/null for the duration keeps stderr ours. Every module imports pybullet from
here.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator


def _quiet_import():
    sys.stderr.flush()
    saved = os.dup(2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        import pybullet as _p
        import pybullet_data as _data
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)
    return _p, _data


p, pybullet_data = _quiet_import()


@contextlib.contextmanager
def quiet_native_output() -> Iterator[None]:
    """Silence what Bullet's C++ code prints (b3Warning/b3Error lines on stdout) while loading
    user files; the failure itself still surfaces as ``pybullet.error``, which callers turn
    into one clear message."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        try:
            import ctypes
            ctypes.CDLL(None).fflush(None)   # drop what C stdio still buffers
        except OSError:
            pass
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)
