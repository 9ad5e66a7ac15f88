"""The MPC's generated-C backend: agreement with the interpreted solver, the compile cache,
the fallback without a compiler, residual checks of a non-converged generated solve, and the
stand-alone C program."""

from __future__ import annotations

import gc
import logging
import math
import re
import shutil
import subprocess
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

import numpy as np
import pytest
from test_mpc import DT, closed_loop, straight_west

from wmnav_plan.control.export_c import BUILD_LINE
from wmnav_plan.control.export_c import main as export_main
from wmnav_plan.control.mpc import MPCConfig, MPCController

needs_cc = pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("mpc_cache")


@pytest.fixture(scope="module")
def c_mpc(cache) -> MPCController:
    mpc = MPCController(MPCConfig(backend="c", cache_dir=str(cache)))
    assert mpc.backend == "c" and mpc.backend_fallbacks == 0
    return mpc


@needs_cc
def test_generated_solver_agrees_with_the_interpreted_one(c_mpc) -> None:
    """The same problems (a cold start off the reference, then warm ticks of a closed loop)
    give the same solutions from the C and the interpreted solver, within 1e-6."""
    py = MPCController(MPCConfig())
    ref = straight_west(6.0)
    worst = 0.0
    for mpc in (c_mpc, py):
        mpc.set_reference(ref, t0=0.0)
    state, v = np.array([0.0, 0.04, math.pi - 0.1]), 0.0
    for k in range(25):
        cmds = [m.step(tuple(state), v, 0.0, k * DT) for m in (c_mpc, py)]
        assert c_mpc.last_status == py.last_status == "ok"
        worst = max(worst, float(np.abs(c_mpc.predicted - py.predicted).max()))
        assert abs(cmds[0].v - cmds[1].v) <= 1e-6 and abs(cmds[0].omega - cmds[1].omega) <= 1e-6
        v = cmds[1].v
        state = state + DT * np.array([v * math.cos(state[2]), v * math.sin(state[2]), cmds[1].omega])
    assert worst <= 1e-6, worst
    # and the raw solver outputs on one identical problem
    for mpc in (c_mpc, py):
        mpc._primary()
    assert np.abs(c_mpc._primary.x - py._primary.x).max() <= 1e-6
    assert np.abs(c_mpc._primary.lam_g - py._primary.lam_g).max() <= 1e-6


@needs_cc
def test_generated_solver_tracks_in_closed_loop(c_mpc) -> None:
    errs, cmds, _, _ = closed_loop(c_mpc, straight_west(), np.array([0.0, 0.03, -math.pi + 0.05]), 120, t0=5.0)
    assert c_mpc.done and c_mpc.fallbacks == 0 and c_mpc.rejections == 0
    assert float(np.sqrt(np.mean(errs**2))) < 0.05
    assert c_mpc.last_iterations == -1  # the generated solver reports no iteration count


@needs_cc
def test_library_is_compiled_once_per_problem_and_cached(c_mpc, cache) -> None:
    lib = c_mpc._primary.path
    assert lib.parent.parent == cache and lib.exists()
    mtime = lib.stat().st_mtime_ns
    again = MPCController(replace(c_mpc.config, v_max=0.4))  # limits are runtime bounds: same library
    assert again.backend == "c" and again._primary.path == lib and lib.stat().st_mtime_ns == mtime
    other = MPCController(replace(c_mpc.config, horizon=5, max_iter=1))  # another problem: its own library
    assert other.backend == "c" and other._primary.path != lib and other._primary.path.parent.parent == cache


def test_no_compiler_falls_back_to_the_interpreted_solver_logged_once(tmp_path, caplog) -> None:
    cfg = MPCConfig(horizon=5, backend="c", cache_dir=str(tmp_path), compiler="no-such-cc-wmnav")
    with caplog.at_level(logging.WARNING, logger="wmnav_plan.control.mpc_codegen"):
        mpcs = [MPCController(cfg) for _ in range(2)]
    assert [m.backend for m in mpcs] == ["python", "python"]
    assert [m.backend_fallbacks for m in mpcs] == [1, 1]
    assert sum("no-such-cc-wmnav" in r.getMessage() for r in caplog.records) == 1
    mpc = mpcs[0]
    errs, _, _, _ = closed_loop(mpc, straight_west(3.0), np.array([0.0, 0.0, math.pi]), 60)
    assert mpc.last_status in ("ok", "done") and mpc.fallbacks == 0


def test_executor_reports_the_backend_fallback_once(tmp_path) -> None:
    from test_executor import KinematicRobot, make, open_map

    from wmnav_plan.control.drive import PolarAction
    from wmnav_plan.interfaces import Pose2D

    cfg = MPCConfig(backend="c", cache_dir=str(tmp_path), compiler="no-such-cc-wmnav")
    ex = make(KinematicRobot(Pose2D(0.0, 0.0, 0.0)), open_map(), mpc=cfg)
    reps = [ex.execute(PolarAction(1.0, 0.0)) for _ in range(2)]
    assert ex.mpc.backend == "python" and all(r.reached for r in reps)
    assert [r.fallbacks.get("mpc_c_backend", 0) for r in reps] == [1, 0]


def test_failing_compiler_falls_back(tmp_path) -> None:
    false = shutil.which("false")
    if false is None:
        pytest.skip("no `false` command")
    mpc = MPCController(MPCConfig(horizon=5, backend="c", cache_dir=str(tmp_path), compiler=false))
    assert mpc.backend == "python" and mpc.backend_fallbacks == 1
    assert not list(tmp_path.glob("*/libwmnav_mpc.so"))


@needs_cc
def test_unconverged_generated_solve_is_rejected_by_the_residual_check(cache) -> None:
    """The generated solver returns 0 after its iteration limit whether converged or not;
    one SQP iteration from a cold start off the reference leaves a dynamics residual, which
    the check rejects (counted) before IPOPT takes over."""
    mpc = MPCController(MPCConfig(horizon=5, backend="c", cache_dir=str(cache), max_iter=1))
    assert mpc.backend == "c"
    ref = straight_west(3.0)
    mpc.set_reference(ref, t0=0.0)
    cmd = mpc.step((0.0, 0.1, math.pi - 0.3), 0.0, 0.0, 0.0)
    assert mpc.rejections == 1 and mpc.fallbacks == 1 and mpc.last_solver == "ipopt"
    assert np.max(np.abs(mpc._primary.g)) > mpc.config.check_tol
    assert math.isfinite(cmd.v) and math.isfinite(cmd.omega)


@pytest.mark.slow
@needs_cc
def test_standalone_c_program_builds_and_tracks(tmp_path, capsys) -> None:
    """The export command writes the sources; mpc_main.c builds with the system compiler
    alone (no CasADi, no Python) by the printed line and tracks its circular reference with
    every solve checked."""
    out = tmp_path / "mpc_c"
    assert export_main([str(out)]) == 0
    assert BUILD_LINE in capsys.readouterr().out
    build = subprocess.run(BUILD_LINE.split(), cwd=out, capture_output=True, text=True)
    assert build.returncode == 0, build.stderr[-2000:]
    run = subprocess.run([str(out / "mpc_main"), "200"], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, (run.stdout, run.stderr)
    fields = dict(re.findall(r"(\w+)=([-+.\w]+)", run.stdout))
    assert fields["ticks"] == "200" and fields["rejected"] == "0"
    assert float(fields["rmse_m"]) < 0.05 and float(fields["max_violation"]) <= 1e-5
    assert float(fields["solve_us_median"]) > 0.0


def test_export_command_rejects_bad_settings(tmp_path, capsys) -> None:
    assert export_main([str(tmp_path / "x"), "--horizon", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "horizon" in err[0]


@needs_cc
def test_auto_backend_is_c_for_sqp_and_python_for_the_other_solvers(cache) -> None:
    """Backend "auto", the default, generates the sqp solver as C (where a compiler builds
    it) and runs fatrop and IPOPT interpreted, without counting a fallback."""
    assert MPCConfig().backend == "auto"
    sqp = MPCController(MPCConfig(backend="auto", cache_dir=str(cache)))
    assert sqp.backend == "c" and sqp.backend_fallbacks == 0
    for solver in ("fatrop", "ipopt"):
        other = MPCController(MPCConfig(solver=solver, backend="auto", cache_dir=str(cache)))
        assert other.backend == "python" and other.backend_fallbacks == 0


@needs_cc
def test_controllers_solving_on_threads_at_once_give_the_serial_answers(cache) -> None:
    """Solver memory slots are never shared: after every instance has been freed, new ones
    running their solves at once on three threads (the C solve runs without the GIL) give
    what one at a time gives. CasADi's generated pool handed one slot to two instances once
    its reference count had been back at zero (wrong commands, then heap corruption)."""
    cfg = MPCConfig(horizon=10, backend="c", cache_dir=str(cache))
    gone = [MPCController(cfg) for _ in range(2)]
    del gone
    gc.collect()  # every instance freed: the generated pool's reference count would be 0
    starts = [np.array([0.0, dy, math.pi]) for dy in (0.0, 0.03, -0.03)]

    def run(mpc, start):
        errs, cmds, _, final = closed_loop(mpc, straight_west(3.0), start, 60)
        return cmds, final

    serial = [run(MPCController(cfg), s) for s in starts]
    for _ in range(3):
        mpcs = [MPCController(cfg) for _ in starts]
        with ThreadPoolExecutor(max_workers=3) as pool:
            threaded = list(pool.map(run, mpcs, starts))
        for (c1, f1), (c2, f2) in zip(serial, threaded):
            assert np.array_equal(c1, c2) and np.array_equal(f1, f2)
        del mpcs
        gc.collect()
