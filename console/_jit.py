"""Compiled kernels for the 1 kHz tick: numba's ``njit``, with the console's options in one place.

A kernel is an ordinary Python function on floats, tuples and small float arrays; :func:`kernel` compiles
it on its first call. The plain function stays importable and testable as Python (``NUMBA_DISABLE_JIT=1``
runs every kernel uncompiled).

Options: no ``fastmath``, so every operation rounds as Python's floats do and a kernel gives the numbers
its source gives in Python; numba's default ``error_model`` ("python": a float division by zero raises
``ZeroDivisionError``); ``cache=True``.

The compiled code is cached on disk, so a new process (the loop's, a worker's, a test's) loads it in a few
milliseconds instead of compiling for seconds. numba keys a cached function on its own file only, not on
the files of the functions it calls; so the cache directory is named after a hash of the whole
``console`` package's sources (:func:`cache_dir`), and any edit compiles afresh. ``NUMBA_CACHE_DIR``, when
set, is used as given instead.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

import numba
from numba.core import config as _numba_config

_PACKAGE = Path(__file__).resolve().parent


def sources_digest(package: Path = _PACKAGE) -> str:
    """Short hash of every ``.py`` file of the package (paths and contents)."""
    h = hashlib.sha1()
    for path in sorted(package.rglob("*.py")):
        h.update(str(path.relative_to(package)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def cache_dir() -> Path:
    """Where the kernels' compiled code lives: ``$XDG_CACHE_HOME`` (or ``~/.cache``)
    ``/telesurgery-console/numba/<sources digest>``, or the same under the temporary directory when that
    cannot be written (a read-only home)."""
    digest = sources_digest()
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "telesurgery-console"
    for root in (base, Path(tempfile.gettempdir()) / f"telesurgery-console-{os.getuid()}"):
        path = root / "numba" / digest
        if _writable(path):
            return path
    return path


def _writable(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / f".probe-{os.getpid()}"
        probe.touch()
        probe.unlink()
    except OSError:
        return False
    return True


# numba reads NUMBA_CACHE_DIR when it is first imported; setting its config works whether or not that
# happened before the console was imported.
if not _numba_config.CACHE_DIR:
    _numba_config.CACHE_DIR = str(cache_dir())


def kernel(fn):
    """``fn`` compiled (lazily, on its first call) by numba in nopython mode, cached."""
    return numba.njit(cache=True, nogil=True)(fn)
