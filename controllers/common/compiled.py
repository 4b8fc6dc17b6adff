"""A CasADi Function as generated C, built with gcc and called through ctypes.

Why: CasADi's own call from Python interprets the expression graph and converts every
argument (the field robot's KKT step: ~0.2 ms a call on this machine, the helicopter's
closed form ~65 us); the generated C of the same Function is ~3-60 us. Built once per
content hash into ``controllers/common/build/`` (git-ignored), atomically, so concurrent
processes share it. Without gcc the caller keeps the CasADi Function (the numbers are the
same: tested). Small Functions build in place (`compile_function`: the helicopter), large
ones in a process of their own (`LazyCompiled`: the RTI's KKT step).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

__all__ = ["BUILD_DIR", "CompiledFunction", "LazyCompiled", "compile_function"]

BUILD_DIR = Path(__file__).resolve().parent / "build"
_DBL_P = ctypes.POINTER(ctypes.c_double)


class CompiledFunction:
    """Call ``fn``'s generated C with preallocated buffers; returns views of the outputs
    (valid until the next call), or copies with ``copy_outputs`` (a caller that keeps them
    across calls, as the helicopter keeps its observer state)."""

    def __init__(self, fn: ca.Function, so: Path, copy_outputs: bool = False) -> None:
        self._copy = copy_outputs
        self._lib = ctypes.CDLL(str(so))
        self._f = getattr(self._lib, fn.name())
        self._f.argtypes = [ctypes.POINTER(_DBL_P), ctypes.POINTER(_DBL_P), ctypes.c_void_p,
                            ctypes.c_void_p, ctypes.c_int]
        self._f.restype = ctypes.c_int
        self.ins = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self.outs = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        self._arg = (_DBL_P * max(fn.sz_arg(), len(self.ins)))(
            *[a.ctypes.data_as(_DBL_P) for a in self.ins])
        self._res = (_DBL_P * max(fn.sz_res(), len(self.outs)))(
            *[o.ctypes.data_as(_DBL_P) for o in self.outs])
        self._iw = (ctypes.c_longlong * max(fn.sz_iw(), 1))()
        self._w = (ctypes.c_double * max(fn.sz_w(), 1))()
        self._iw_p = ctypes.cast(self._iw, ctypes.c_void_p)
        self._w_p = ctypes.cast(self._w, ctypes.c_void_p)

    def __call__(self, *args: object, first: int = 0) -> list[np.ndarray]:
        """Dense, column-major inputs in the Function's order; ``first``: how many leading
        inputs are the previous call's and stay in their buffers (an active-set step
        changes only the held bounds)."""
        for buf, val in zip(self.ins[first:], args[first:], strict=True):
            if type(val) is np.ndarray and val.ndim == 1:  # as it is (bools as 0.0 / 1.0)
                buf[:] = val
            else:
                buf[:] = np.asarray(val, dtype=float).ravel(order="F")
        if self._f(self._arg, self._res, self._iw_p, self._w_p, 0) != 0:
            raise RuntimeError(f"{self._f.__name__}: generated code returned an error")
        return [o.copy() for o in self.outs] if self._copy else self.outs


def _source(fn: ca.Function, folder: Path) -> Path:
    """The generated C of ``fn`` in ``folder`` (no change of working directory: a thread
    may be compiling meanwhile)."""
    cg = ca.CodeGenerator(f"{fn.name()}.c", {"with_header": False})
    cg.add(fn)
    return Path(cg.generate(f"{folder}/"))


# -ffp-contract=off: the same rounding as CasADi's own evaluation, so switching to the C
# mid-run changes no number
GCC_FLAGS = ("-O2", "-ffp-contract=off", "-shared", "-fPIC")


def _so_path(c_file: Path, build_dir: Path, name: str,
             flags: tuple[str, ...] = GCC_FLAGS) -> Path:
    """The library's cache name: a hash of the C source and the flags."""
    h = hashlib.sha256(c_file.read_bytes() + " ".join(flags).encode()).hexdigest()[:16]
    return build_dir / f"{name}_{h}.so"


def _gcc(c_file: Path, so: Path, flags: tuple[str, ...] = GCC_FLAGS) -> None:
    """Compile to ``so`` atomically (concurrent processes may build the same one)."""
    part = c_file.with_suffix(".so")
    subprocess.run(["gcc", *flags, str(c_file), "-o", str(part), "-lm"], check=True,
                   capture_output=True)
    os.replace(part, so)


def compile_function(fn: ca.Function, build_dir: Path = BUILD_DIR,
                     flags: tuple[str, ...] = GCC_FLAGS,
                     copy_outputs: bool = False) -> CompiledFunction | None:
    """The compiled ``fn``, built now, or None when gcc is not there (the caller keeps the
    Function). ``flags``: gcc's, so a caller keeps the rounding its numbers were made with."""
    if shutil.which("gcc") is None or os.environ.get("HILBENCH_NO_CODEGEN"):
        return None
    try:
        build_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=build_dir) as tmp:
            c_file = _source(fn, Path(tmp))
            so = _so_path(c_file, build_dir, fn.name(), flags)
            if not so.exists():
                _gcc(c_file, so, flags)
        return CompiledFunction(fn, so, copy_outputs)
    except (OSError, RuntimeError, subprocess.CalledProcessError):
        return None  # not writable, gcc failed, or the library does not load: CasADi


POLL_S = 1.0  # seconds between looks for a library another process is building
STALE_LOCK_S = 1800.0  # a build lock older than this is a dead process's


def _lock(so: Path) -> Path:
    return so.with_suffix(".building")


def _claim(so: Path) -> bool:
    """True if this process may build ``so``: one gcc per library however many controllers
    start at once on a fresh checkout (each takes minutes of CPU)."""
    lock = _lock(so)
    try:
        if time.time() - lock.stat().st_mtime > STALE_LOCK_S:
            lock.unlink(missing_ok=True)
    except FileNotFoundError:
        pass
    try:
        os.close(os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
        return True
    except FileExistsError:
        return False


def _spawn_build(c_file: Path, so: Path, tmp: str) -> None:
    """gcc, the rename into the cache and the clean-up, in a process of its own session: the
    build lands even when the controller that asked for it has exited (a short run, a kill
    of the controller's group), and no lock or half-built folder is left behind."""
    part = c_file.with_suffix(".so")
    script = 'gcc "$@" && mv -f "$PART" "$SO"; rm -f "$LOCK"; rm -rf "$TMP"'
    env = {**os.environ, "PART": str(part), "SO": str(so), "LOCK": str(_lock(so)), "TMP": tmp}
    subprocess.Popen(["sh", "-c", script, "gcc", *GCC_FLAGS, str(c_file), "-o", str(part),
                      "-lm"], env=env, start_new_session=True, stdin=subprocess.DEVNULL,
                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


class LazyCompiled:
    """``fn``'s first output, flattened: through CasADi until its generated C is built, then
    through the C. Why: a large Function (the tricopter's KKT step: 2.5 MB of C) takes gcc a
    minute or more on a loaded machine, longer than a controller may take to start; the
    build runs as a process of its own (`_spawn_build`) and is cached by content hash, so
    only the first process on a fresh checkout waits at all."""

    def __init__(self, fn: ca.Function, build_dir: Path = BUILD_DIR) -> None:
        self.fn = fn
        self._c: CompiledFunction | None = None
        self._so: Path | None = None
        self._calls = 0  # calls through CasADi
        self._next_poll = 0.0  # monotonic time of the next look for the built library
        self._c_warm = False  # the C has been called: its input buffers hold the last call's
        if shutil.which("gcc") is None or os.environ.get("HILBENCH_NO_CODEGEN"):
            return
        try:  # a build folder that cannot be written, a library that does not load: CasADi
            self._start(build_dir)
        except (OSError, RuntimeError):
            self._so = None

    def _start(self, build_dir: Path) -> None:
        build_dir.mkdir(parents=True, exist_ok=True)
        tmp = tempfile.mkdtemp(dir=build_dir)
        c_file = _source(self.fn, Path(tmp))
        so = self._so = _so_path(c_file, build_dir, self.fn.name())
        if so.exists() or not _claim(so):  # built, or another process builds it
            shutil.rmtree(tmp, ignore_errors=True)
            if so.exists():
                self._c = CompiledFunction(self.fn, so)
            return
        _spawn_build(c_file, so, tmp)

    @property
    def compiled(self) -> bool:
        return self._c is not None

    def poll(self) -> bool:
        """True if the C is in use, looking for a library that has landed at most once every
        ``POLL_S``: one clock compare a call otherwise. Why by time, not by a count of calls:
        a Function called only now and then (the QR step behind the Riccati step) would run
        through CasADi long after its C was built; and a caller that routes away from this
        Function while it is not compiled (``ShootingOCP._kkt_once``) still sees it land."""
        if self._c is not None:
            return True
        so = self._so
        if so is None:
            return False
        now = time.monotonic()
        if now < self._next_poll:
            return False
        self._next_poll = now + POLL_S
        if so.exists():
            try:
                self._c = CompiledFunction(self.fn, so)  # the build has landed
            except OSError:
                self._so = None  # a library that does not load: CasADi for good
        return self._c is not None

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the build ends or ``timeout`` passes (a benchmark measures the C);
        True if compiled. A library already built is taken even with a timeout of 0."""
        end = time.monotonic() + (timeout if timeout is not None else STALE_LOCK_S)
        while self._c is None and self._so is not None:
            so = self._so
            if so.exists():
                try:
                    self._c = CompiledFunction(self.fn, so)
                except OSError:
                    self._so = None  # a library that does not load: CasADi's evaluation
            elif not _lock(so).exists() and not so.exists():  # (it may land in between)
                break  # nobody builds it (that build failed): CasADi's evaluation stays
            elif time.monotonic() >= end:
                break
            else:
                time.sleep(max(0.0, min(0.5, end - time.monotonic())))
        return self._c is not None

    def __call__(self, *args: object, first: int = 0) -> np.ndarray:
        """``first`` as in `CompiledFunction`: leading inputs the same as the previous call's
        (ignored on the first call through the C, whose buffers hold nothing yet)."""
        c = self._c
        if c is None and self._so is not None and self.poll():
            c = self._c  # the build has landed: this call through the C already
        if c is not None:
            out = c(*args, first=first if self._c_warm else 0)[0]
            self._c_warm = True
            return out
        self._calls += 1
        return self.fn(*args).full().ravel(order="F")
