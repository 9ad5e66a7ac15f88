"""Eval throughput: episodes per hour of `wmnav-plan eval` for workers x episodes in flight,
with the offline VLM and with an HTTP VLM (the loopback fake server of tests/, every reply
delayed by --delay seconds).

Usage:
    python bench/eval_throughput.py [--episodes FILE] [--limit 4] [--steps 8] [--delay 2.0]
                                    [--runs offline:1:1,offline:2:1,http:1:1,http:1:4,http:1:6]
                                    [--out bench/results/eval_throughput.json]

Each run is `wmnav-plan eval --limit N --steps S --size 320x240 --workers W --in-flight K`
(WMNav preset f, optimising executor) on the same episodes, in a subprocess, timed from
start to exit; episodes per hour = N / wall x 3600. Without --episodes, the first episodes of
one per shared ProcTHOR house are generated. SR/SPL of each run are printed with it (the HTTP
runs get the fake's fixed replies, so they do not measure navigation). Figures are of one run
on a shared machine: its load moves them.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED_HOUSES = ROOT.parent / "shared" / "procthor" / "houses"
KEY_ENV = "WMNAV_BENCH_FAKE_KEY"
KEY = "sk-fake-bench-0000"


def _cli() -> list[str]:
    return [sys.executable, "-m", "wmnav_plan.cli.main"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=Path, help="episodes file (default: generated from the shared houses)")
    ap.add_argument("--limit", type=int, default=4, help="episodes per run (default 4)")
    ap.add_argument("--steps", type=int, default=8, help="decision steps per episode (default 8)")
    ap.add_argument("--delay", type=float, default=2.0, help="the fake VLM's reply delay, seconds (default 2)")
    ap.add_argument("--runs", default="offline:1:1,offline:2:1,http:1:1,http:1:4,http:1:6",
                    help="comma-separated VLM:WORKERS:IN_FLIGHT (VLM offline or http)")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "eval_throughput.json")
    args = ap.parse_args(argv)
    runs = []
    for item in args.runs.split(","):
        try:
            vlm, w, k = item.split(":")
            runs.append((vlm, int(w), int(k)))
        except ValueError:
            print(f"eval_throughput: bad run {item!r} (want VLM:WORKERS:IN_FLIGHT)", file=sys.stderr)
            return 2
    sys.path.insert(0, str(ROOT / "tests"))
    from fakevlm_server import FakeVLMServer

    results = {"command": " ".join(["eval_throughput.py"] + (argv if argv is not None else sys.argv[1:])),
               "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "limit": args.limit,
               "steps": args.steps, "delay_s": args.delay, "runs": []}
    with tempfile.TemporaryDirectory(prefix="eval_tp_") as tmpd:
        tmp = Path(tmpd)
        episodes = args.episodes
        if episodes is None:
            episodes = tmp / "episodes.json.gz"
            subprocess.run(_cli() + ["episodes", "--houses", str(SHARED_HOUSES), "--per-house", "1", "--seed", "0",
                                     "--out", str(episodes)], check=True, capture_output=True)
        env = dict(os.environ, **{KEY_ENV: KEY})
        n_requests = args.limit * args.steps * 6 * max(k for _, _, k in runs) + 100
        with FakeVLMServer(key=KEY, reply_delay_s=args.delay, max_requests=n_requests * len(runs)) as server:
            toml = tmp / "vlm.toml"
            toml.write_text(f'[openai]\nbase_url = "{server.url}/v1"\nmodel = "fake-vl"\n'
                            f'api_key_env = "{KEY_ENV}"\ntimeout_s = {args.delay + 30.0}\n')
            for i, (vlm, workers, in_flight) in enumerate(runs):
                out = tmp / f"run{i}"
                cmd = _cli() + ["eval", "--episodes", str(episodes), "--out", str(out), "--limit", str(args.limit),
                                "--steps", str(args.steps), "--size", "320x240", "--in-flight", str(in_flight)]
                if workers > 1:
                    cmd += ["--workers", str(workers)]
                if vlm == "http":
                    cmd += ["--vlm", "openai", "--vlm-config", str(toml)]
                print(f"{vlm} workers={workers} in_flight={in_flight} ...", file=sys.stderr, flush=True)
                n0 = len(server.requests)
                t0 = time.perf_counter()
                proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
                wall = time.perf_counter() - t0
                row = {"vlm": vlm, "workers": workers, "in_flight": in_flight, "wall_s": wall,
                       "returncode": proc.returncode, "episodes_per_hour": args.limit / wall * 3600.0,
                       "vlm_requests": len(server.requests) - n0 if vlm == "http" else None}
                if proc.returncode == 0:
                    res = json.loads((out / "results.json").read_text())
                    eps = res["episodes"]
                    row["sr"] = round(sum(e["success"] for e in eps) / max(len(eps), 1), 3)
                    row["spl"] = round(sum(e["spl"] for e in eps) / max(len(eps), 1), 3)
                    row["steps_total"] = sum(e["steps"] for e in eps)
                else:
                    row["error"] = proc.stderr.strip().splitlines()[-3:]
                results["runs"].append(row)
                print(f"  {wall:7.1f} s  {row['episodes_per_hour']:7.1f} episodes/h  rc={proc.returncode}",
                      file=sys.stderr, flush=True)
            problems = server.problems
        results["fake_server_problems"] = problems[:10]
    base = {r["vlm"]: r for r in results["runs"] if r["workers"] == 1 and r["in_flight"] == 1}
    print(f"\n{'vlm':8s} {'workers':>7s} {'in_flight':>9s} {'wall_s':>8s} {'episodes/h':>11s} {'x base':>7s}  SR/SPL")
    for r in results["runs"]:
        b = base.get(r["vlm"])
        speed = r["episodes_per_hour"] / b["episodes_per_hour"] if b else float("nan")
        print(f"{r['vlm']:8s} {r['workers']:7d} {r['in_flight']:9d} {r['wall_s']:8.1f} {r['episodes_per_hour']:11.1f} "
              f"{speed:7.2f}  {r.get('sr')}/{r.get('spl')}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
