"""The tracking MPC as generated C: CasADi generates a whole nlpsol (for the MPC,
`mpc.sqp_solver`'s sqpmethod + qrqp: plain C, libc and libm only), the system C compiler builds it with the
small API in `c/wmnav_mpc.c` into a shared library in a cache directory, and ctypes calls it.

The cache key is a hash of everything that goes into the library: the generated source (so
the horizon, dt, weights, iteration limit and tolerances), the wrapper's source, the compiler
and its flags. A library is built once per key (2-3 s on a quiet 2-core machine, -O2: -O3 solved no faster) and reused by later processes;
builds write to a temporary name and rename, so concurrent processes never see half a file.
Limits (speed, rate) are not compiled in: they are runtime bounds.

ctypes releases the GIL for the duration of each foreign call, so the solve runs in parallel
with other Python threads. `export_c` writes the same sources plus `mpc_main.c`, a closed-loop
demo of the solver alone, for an embedded target (see that file for how to build it).
This module knows nothing of the MPC's formulation: `mpc.MPCController` and `mpc.export_c`
hand it the solver Function and the settings.
"""

from __future__ import annotations

import ctypes
import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
import threading
import weakref
from pathlib import Path

import casadi as ca
import numpy as np


log = logging.getLogger(__name__)

C_DIR = Path(__file__).with_name("c")
"""The hand-written C sources shipped with the package (wrapper API and the demo program)."""
GENERATED = "wmnav_mpc_nlp"
"""Name of the generated solver Function, and of its .c/.h files."""
CFLAGS = ("-O2", "-fPIC", "-shared", "-DCASADI_MAX_NUM_THREADS=64")
"""Flags of the library build (64 memory slots: that many live solvers per process)."""
BUILD_TIMEOUT_S = 300.0
"""A compiler run taking longer than this counts as a failed build, seconds."""

_warned: set[str] = set()
_new_lock = threading.Lock()  # the generated checkout of solver memory is not thread-safe


class CBuildError(RuntimeError):
    """The C solver could not be generated, compiled or loaded."""


def default_cache_dir() -> Path:
    """~/.cache/wmnav-plan/mpc."""
    return Path.home() / ".cache" / "wmnav-plan" / "mpc"


def generated_source(solver: ca.Function) -> tuple[str, str]:
    """(C source, header) of `solver` generated as C; its name must be GENERATED."""
    if solver.name() != GENERATED:
        raise ValueError(f"the solver to generate must be named {GENERATED!r}, got {solver.name()!r}")
    cg = ca.CodeGenerator(f"{GENERATED}.c", {"with_header": True})
    cg.add(solver)
    with tempfile.TemporaryDirectory() as tmp:
        cg.generate(tmp + os.sep)
        return (Path(tmp) / f"{GENERATED}.c").read_text(), (Path(tmp) / f"{GENERATED}.h").read_text()


def problem_header(defines: dict[str, float | int]) -> str:
    """wmnav_mpc_problem.h: `#define WMNAV_MPC_<KEY> value` for each entry."""
    body = "".join(f"#define WMNAV_MPC_{k} {v!r}\n" for k, v in defines.items())
    return ("/* Written by wmnav_plan.control.mpc_codegen from an MPCConfig. */\n"
            "#ifndef WMNAV_MPC_PROBLEM_H\n#define WMNAV_MPC_PROBLEM_H\n" + body + "#endif\n")


def write_sources(solver: ca.Function, defines: dict[str, float | int], out_dir: str | Path) -> Path:
    """Write a self-contained C solver to `out_dir`: the generated wmnav_mpc_nlp.c/.h, the
    wrapper wmnav_mpc.c/.h, wmnav_mpc_problem.h (from `defines`) and mpc_main.c."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    src, header = generated_source(solver)
    (out / f"{GENERATED}.c").write_text(src)
    (out / f"{GENERATED}.h").write_text(header)
    (out / "wmnav_mpc_problem.h").write_text(problem_header(defines))
    for name in ("wmnav_mpc.c", "wmnav_mpc.h", "mpc_main.c"):
        shutil.copyfile(C_DIR / name, out / name)
    return out


def build_library(solver: ca.Function, compiler: str = "cc", cache_dir: str | Path | None = None) -> Path:
    """The compiled library of `solver` (named GENERATED) with the wrapper, built into
    `cache_dir` (None: `default_cache_dir()`) on first use. Raises CBuildError when there
    is no compiler or the build fails."""
    path = shutil.which(compiler)
    if path is None:
        raise CBuildError(f"no C compiler {compiler!r} on PATH")
    src, header = generated_source(solver)
    wrapper = (C_DIR / "wmnav_mpc.c").read_text() + (C_DIR / "wmnav_mpc.h").read_text()
    key = hashlib.sha256("\0".join([src, header, wrapper, compiler, *CFLAGS]).encode()).hexdigest()[:20]
    cache = Path(cache_dir).expanduser() if cache_dir else default_cache_dir()
    lib = cache / key / "libwmnav_mpc.so"
    if lib.exists():
        return lib
    try:
        lib.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=lib.parent) as tmp:
            t = Path(tmp)
            (t / f"{GENERATED}.c").write_text(src)
            (t / f"{GENERATED}.h").write_text(header)
            shutil.copyfile(C_DIR / "wmnav_mpc.c", t / "wmnav_mpc.c")
            shutil.copyfile(C_DIR / "wmnav_mpc.h", t / "wmnav_mpc.h")
            cmd = [path, *CFLAGS, "wmnav_mpc.c", f"{GENERATED}.c", "-o", "lib.so", "-lm"]
            run = subprocess.run(cmd, cwd=t, capture_output=True, text=True, timeout=BUILD_TIMEOUT_S)
            if run.returncode != 0:
                tail = (run.stderr or run.stdout).strip().splitlines()[-3:]
                raise CBuildError(f"{compiler} failed ({run.returncode}): {' | '.join(tail)}")
            os.replace(t / "lib.so", lib)
    except (OSError, subprocess.SubprocessError) as err:
        raise CBuildError(f"building the C solver in {lib.parent} failed: {err}") from err
    log.info("MPC C solver compiled into %s", lib)
    return lib


class CSolver:
    """The compiled solver bound to the controller's arrays, with `_BufferedSolver`'s
    interface: call it to solve (the GIL is released meanwhile); x, g, lam_x, lam_g hold the
    result. It reports no convergence: `__call__` is True when the evaluation ran, and the
    caller checks the residuals."""

    def __init__(self, lib_path: Path, arrays_in: list[np.ndarray], nx: int, ng: int, npar: int) -> None:
        self.path = Path(lib_path)
        """The compiled library in the cache."""
        lib = ctypes.CDLL(str(lib_path))
        lib.wmnav_mpc_new.restype = ctypes.c_void_p
        lib.wmnav_mpc_new.argtypes = []
        lib.wmnav_mpc_solve.restype = ctypes.c_int
        lib.wmnav_mpc_solve.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
        lib.wmnav_mpc_free.restype = None
        lib.wmnav_mpc_free.argtypes = [ctypes.c_void_p]
        lib.wmnav_mpc_size.restype = ctypes.c_int
        lib.wmnav_mpc_size.argtypes = [ctypes.c_int]
        sizes = tuple(lib.wmnav_mpc_size(i) for i in range(3))
        if sizes != (nx, ng, npar):
            raise CBuildError(f"the C solver's sizes {sizes} differ from the problem's {(nx, ng, npar)}")
        for a in arrays_in:
            if a.dtype != np.float64 or not a.flags.c_contiguous:
                raise CBuildError("the C solver's inputs must be contiguous float64 arrays")
        with _new_lock:
            ctx = lib.wmnav_mpc_new()
        if not ctx:
            raise CBuildError("wmnav_mpc_new failed (out of memory or of solver memory slots)")
        self._lib, self._ctx = lib, ctypes.c_void_p(ctx)
        self._finalizer = weakref.finalize(self, _free, lib, self._ctx)
        self.x = np.zeros(nx)
        self.f = np.zeros(1)
        self.g = np.zeros(ng)
        self.lam_x = np.zeros(nx)
        self.lam_g = np.zeros(ng)
        self.lam_p = np.zeros(npar)
        self.iterations = -1
        """Unknown: the generated solver does not report its iteration count."""
        self._inputs = arrays_in  # keep the bound arrays alive
        self._in = (ctypes.c_void_p * 8)(*[a.ctypes.data for a in arrays_in])
        outs = [self.x, self.f, self.g, self.lam_x, self.lam_g, self.lam_p]
        self._out = (ctypes.c_void_p * 6)(*[a.ctypes.data for a in outs])
        self._solve = lib.wmnav_mpc_solve

    def reset(self) -> None:
        """Nothing to renew: the generated solver keeps no state between calls."""

    def __call__(self) -> bool:
        return self._solve(self._ctx, self._in, self._out) == 0


def load_c_solver(solver: ca.Function, compiler: str, cache_dir: str | Path | None,
                  arrays_in: list[np.ndarray], nx: int, ng: int, npar: int) -> CSolver | None:
    """The compiled `solver` bound to the arrays, or None (logged once per reason) when it
    cannot be built or loaded; the caller then uses the interpreted solver."""
    try:
        return CSolver(build_library(solver, compiler, cache_dir), arrays_in, nx, ng, npar)
    except (CBuildError, OSError) as err:
        reason = str(err)
        if reason not in _warned:
            _warned.add(reason)
            log.warning("MPC: generated C solver unavailable, using the interpreted one: %s", reason)
        return None


def _free(lib: ctypes.CDLL, ctx: ctypes.c_void_p) -> None:
    with _new_lock:
        lib.wmnav_mpc_free(ctx)
