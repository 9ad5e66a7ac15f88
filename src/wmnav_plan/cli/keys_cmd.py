"""`wmnav-plan keys --out DIR`: CurveZMQ key pairs for a deployment (docs/deploy.md, "Keys").

Writes DIR/base/ (the base's key pair and its allow-list, allowed/, holding the brain's public
key) for the robot, and DIR/brain/ (the brain's key pair and the base's public key, pinned)
for the brain's machine. Secret files get mode 0600. Nothing secret is printed.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from wmnav_plan.deploy.link import LinkError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, required=True, help="directory to write base/ and brain/ into")


def run(args: argparse.Namespace) -> int:
    from wmnav_plan.deploy.security import make_keys

    try:
        made = make_keys(args.out)
    except (LinkError, OSError) as e:
        print(f"wmnav-plan keys: {e}", file=sys.stderr)
        return 2
    print(f"wrote {made['base']}/ (for the base: wmnav-plan base --keys {made['base']}; allow-list "
          f"{made['allowed']}/) and {made['brain']}/ (for the brain: wmnav-plan deploy --keys {made['brain']}); "
          "the *.key_secret files are mode 0600: copy each folder only to its own machine, over a secure channel")
    return 0
