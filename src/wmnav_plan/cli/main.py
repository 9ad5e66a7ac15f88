"""The `wmnav-plan` command line.

Sub-commands are wired here explicitly (no registry): each lives in its own module with an
`add_arguments(parser)` and a `run(args) -> int`. Modules that need the simulator import it
only when their sub-command runs, so the navigation stack itself never imports pybullet.
Expected user errors (a bad house, episode file or argument) end with one line on stderr
and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from wmnav_plan.errors import UserError

# sub-command -> (module, one-line help)
_COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("wmnav_plan.cli.run_cmd", "run one episode on the embedded defaults or a given house"),
    "eval": ("wmnav_plan.cli.eval_cmd", "evaluate an agent on an episodes file (results.json, resumable)"),
    "report": ("wmnav_plan.cli.report_cmd", "compare eval runs side by side (SR, SPL, soft SPL, DTG, with 95 percent intervals)"),
    "episodes": ("wmnav_sim.episodes.cli", "make an ObjectNav dataset (Habitat json.gz)"),
    "base": ("wmnav_plan.cli.base_cmd", "run the simulated base of a deployment (real time, behind the link)"),
    "deploy": ("wmnav_plan.cli.deploy_cmd", "run an episode as the brain of a deployment, on a base over the link"),
    "keys": ("wmnav_plan.cli.keys_cmd", "make CurveZMQ key pairs for the base and the brain of a deployment"),
    "house": ("wmnav_plan.cli.house_cmd", "generate or import a house; save its JSON and a top-down picture"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="wmnav-plan", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="log at DEBUG level")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_) in _COMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_)
        importlib.import_module(module).add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(levelname)s %(name)s: %(message)s")
    if args.command is None:
        parser.print_help()
        return 2
    module = importlib.import_module(_COMMANDS[args.command][0])
    try:
        return int(module.run(args))
    except UserError as e:
        print(e.line(f"wmnav-plan {args.command}"), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("wmnav-plan: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
