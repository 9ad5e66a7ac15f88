"""Write the tracking MPC as a self-contained C solver for an embedded target: the generated
sqpmethod + qrqp solver (wmnav_mpc_nlp.c/.h), its small API (wmnav_mpc.c/.h), the problem's
settings (wmnav_mpc_problem.h) and `mpc_main.c`, a closed-loop demo of the solver alone.

    python -m wmnav_plan.control.export_c OUT_DIR [--horizon 20] [--dt 0.1] [--v-max 0.5] ...

The limits default to `RobotSpec`'s (what the executor gives the MPC); the printed line
builds the demo with any C99 compiler (libc and libm only).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from wmnav_plan.control.mpc import MPCConfig, export_c
from wmnav_plan.interfaces import RobotSpec

BUILD_LINE = "cc -O2 -std=c99 -DCASADI_MAX_NUM_THREADS=4 mpc_main.c wmnav_mpc.c wmnav_mpc_nlp.c -lm -o mpc_main"


def main(argv: list[str] | None = None) -> int:
    spec = RobotSpec()
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path, help="directory to write the C sources to")
    ap.add_argument("--horizon", type=int, default=MPCConfig.horizon, help="prediction intervals N")
    ap.add_argument("--dt", type=float, default=spec.control_dt, help="control period, s")
    ap.add_argument("--v-max", type=float, default=spec.v_max, help="m/s")
    ap.add_argument("--omega-max", type=float, default=spec.omega_max, help="rad/s")
    ap.add_argument("--accel-max", type=float, default=spec.accel_max, help="m/s^2")
    ap.add_argument("--alpha-max", type=float, default=spec.alpha_max, help="rad/s^2")
    args = ap.parse_args(argv)
    try:
        cfg = replace(MPCConfig(), horizon=args.horizon, dt=args.dt, v_max=args.v_max, omega_max=args.omega_max,
                      accel_max=args.accel_max, alpha_max=args.alpha_max)
        out = export_c(cfg, args.out)
    except (ValueError, OSError) as err:
        print(f"export_c: {err}", file=sys.stderr)
        return 2
    print(f"wrote the MPC's C sources (N = {cfg.horizon}, dt = {cfg.dt} s) to {out}")
    print(f"build: cd {out} && {BUILD_LINE} && ./mpc_main")
    return 0


if __name__ == "__main__":
    sys.exit(main())
