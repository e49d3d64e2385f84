"""Compiled kernels for the 1 kHz tick: numba's ``njit``, with the console's options in one place.

A kernel is an ordinary Python function on floats, tuples and small float arrays; :func:`kernel` compiles
it on its first call. The plain function stays importable and testable as Python (``NUMBA_DISABLE_JIT=1``
runs every kernel uncompiled).

Options: no ``fastmath``, so every operation rounds as Python's floats do and a kernel gives the numbers
its source gives in Python; numba's default ``error_model`` ("python": a float division by zero raises
``ZeroDivisionError``); ``cache=True``.

The compiled code is cached on disk, so a new process (the loop's, a worker's, a test's) loads it in a few
milliseconds instead of compiling for seconds. Importing a module that defines kernels touches no disk and
no environment: the cache is set up (:func:`use_disk_cache`) when the first kernel is first compiled, and
every kernel's cache is switched on then, before anything is compiled. numba keys a cached function on its
own file only, not on the files of the functions it calls; so the cache directory is named after a hash of
the whole ``console`` package's sources (:func:`cache_dir`), and any edit compiles afresh; directories of
other sources untouched for 30 days are removed. ``NUMBA_CACHE_DIR``, when set, is used as given instead.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
import time
from pathlib import Path

import numba
import numpy as np
from numba.core import config as _numba_config
from numba.core.dispatcher import Dispatcher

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
    ``/telesurgery-console/numba/<sources digest>``; when that cannot be written (a read-only home), a
    directory of this user's own under the temporary directory (mode 0700, checked), else a fresh one."""
    digest = sources_digest()
    home = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "telesurgery-console" / "numba"
    if _writable(home / digest):
        _prune(home, keep=digest)
        return home / digest
    uid = os.getuid() if hasattr(os, "getuid") else 0
    private = Path(tempfile.gettempdir()) / f"telesurgery-console-{uid}"
    try:
        private.mkdir(mode=0o700, exist_ok=True)
        st = private.lstat()
        # Someone else's directory (or one others may write) could hold planted cache files, which numba
        # unpickles: not used.
        if (hasattr(os, "getuid") and st.st_uid != uid) or st.st_mode & 0o022 or not private.is_dir():
            raise PermissionError(f"{private} is not this user's own")
        if _writable(private / digest):
            return private / digest
    except OSError:
        pass
    return Path(tempfile.mkdtemp(prefix="telesurgery-console-numba-"))


#: Cache directories of other sources (earlier versions, edits) older than this are removed.
STALE_S = 30 * 86400.0


def _prune(root: Path, keep: str) -> None:
    """Remove the cache directories under ``root`` untouched for :data:`STALE_S` (best effort)."""
    try:
        old = [p for p in root.iterdir() if p.name != keep and time.time() - p.stat().st_mtime > STALE_S]
    except OSError:
        return
    for path in old:
        shutil.rmtree(path, ignore_errors=True)


def _writable(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / f".probe-{os.getpid()}"
        probe.touch()
        probe.unlink()
    except OSError:
        return False
    return True


#: The dispatcher method numba calls to compile for a call from Python with new argument types.
_FIRST_COMPILE = "_compile_for_args"
#: Kernels defined before the cache was set up; :func:`use_disk_cache` switches their caches on.
_UNCACHED: list = []
_cache_ready = False


def use_disk_cache() -> str:
    """Set up the compiled-code cache (once per process) and switch it on for every kernel; its directory.

    numba reads ``NUMBA_CACHE_DIR`` when it is first imported, and again whenever a ``NUMBA_*`` variable
    changes: both the variable (for later re-reads and child processes) and the live config are set. Called
    by the first compile of any kernel, so a caller needs it only to read the directory."""
    global _cache_ready
    if not os.environ.get("NUMBA_CACHE_DIR"):
        os.environ["NUMBA_CACHE_DIR"] = str(cache_dir())
    # numba.core.config makes its NUMBA_* settings at import through globals(): numba's own type information
    # (py.typed) does not declare them.
    if _numba_config.CACHE_DIR != os.environ["NUMBA_CACHE_DIR"]:  # type: ignore[attr-defined]
        _numba_config.CACHE_DIR = os.environ["NUMBA_CACHE_DIR"]  # type: ignore[attr-defined]
    if not _cache_ready:
        _cache_ready = True
        for d in _UNCACHED:
            d.enable_caching()
            d.__dict__.pop(_FIRST_COMPILE, None)  # the class's own again
        _UNCACHED.clear()
    return os.environ["NUMBA_CACHE_DIR"]


#: A kernel the loop's world compiles when it is built, last among them: its index file in the cache says
#: the tick's kernels were compiled for these sources (and this Python).
_PROBE = "orientation._tool_rotation_floats-*.nbi"


def cache_is_warm(directory: str | os.PathLike | None = None) -> bool:
    """Whether the cache (``NUMBA_CACHE_DIR`` by default) holds the loop's kernels for these sources: when
    not, the next world built compiles them (10 s to a minute, once)."""
    root = Path(directory if directory is not None else use_disk_cache())
    try:
        return next(root.rglob(_PROBE), None) is not None
    except OSError:
        return False


def kernel(fn):
    """``fn`` compiled (lazily, on its first call) by numba in nopython mode, cached on disk.

    numba fixes a function's cache directory when its cache is switched on, so until the cache is set up
    the kernel is built without one, and its first compile from Python (numba's ``_compile_for_args``, where
    every compile from Python starts; a kernel called by a kernel is compiled inside that) sets the cache up
    for all kernels first (:func:`use_disk_cache`)."""
    d = numba.njit(nogil=True)(fn)
    if not isinstance(d, Dispatcher):  # NUMBA_DISABLE_JIT: the Python function itself
        return d
    if _cache_ready:
        d.enable_caching()
        return d
    compile_for_args = getattr(d, _FIRST_COMPILE)

    def first_compile(*args, **kws):
        use_disk_cache()
        return compile_for_args(*args, **kws)

    setattr(d, _FIRST_COMPILE, first_compile)
    _UNCACHED.append(d)
    return d


def elementwise(fn):
    """``fn``, a function of scalars, as a numpy ufunc compiled by numba (``numba.vectorize``): it broadcasts
    over arrays as numpy's own ufuncs do, and is the same source as the scalar law the kernels call.

    Compiled once per process and argument types (a fraction of a second), not cached on disk: numba files a
    ufunc's compiled loop under the same key as the :func:`kernel` of the same function, and loading one as
    the other crashes the interpreter."""
    return numba.vectorize(nopython=True)(fn)


_F64 = np.dtype(np.float64)  # compared by equality: a kernel loaded from the cache makes an equal copy


def kernel_layout(a, shape: tuple[int, ...]) -> bool:
    """``a`` is a writeable C-ordered float64 array of ``shape``: the one layout the kernels are compiled
    for (another would compile another signature, in the middle of a run)."""
    if type(a) is not np.ndarray or a.shape != shape or a.dtype != _F64:
        return False
    flags = a.flags
    return flags.c_contiguous and flags.writeable


def kernel_array(values, shape: tuple[int, ...], what: str) -> np.ndarray:
    """``values`` as a kernel takes them, so that it meets one signature and never compiles another in a
    tick: ``values`` itself when already a writeable C-contiguous float64 array of ``shape``, else a copy
    that is; ValueError naming ``what`` for another shape."""
    if kernel_layout(values, shape):
        return values
    a = np.array(values, dtype=float, order="C")
    if a.shape != shape:
        raise ValueError(f"{what}: expected shape {shape}, got {a.shape}")
    return a
