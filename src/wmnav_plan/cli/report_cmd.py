"""`wmnav-plan report DIR...`: eval runs side by side.

    wmnav-plan report runs/eval_f runs/eval_a [--markdown]

Per run: SR (Habitat's rule), SPL, soft SPL, distance to goal, WMNav's lenient SR, with 95%
intervals (Wilson for rates, Student t for means), per goal category, failure causes, VLM
calls, collisions and the executions' fallbacks. The numbers are recomputed from each run's
episodes.jsonl (restricted to the episodes of its results.json when that is complete); a run
without complete results (killed, interrupted) is marked "partial". With two runs or more,
each later run is compared with the first episode by episode, over the episodes both ran:
the ones it won (success where the first failed) and lost, with the failure cause.
"""

from __future__ import annotations

import argparse
import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from wmnav_plan.errors import UserError
from wmnav_plan.eval.aggregate import RULES, aggregate

from wmnav_plan.experiment.eval_store import CONFIG, EPISODES, RESULTS, StoreError, read_rows



class ReportError(UserError):
    """A directory that is not a readable eval run."""


@dataclass
class Run:
    label: str
    """Column title: the directory name."""
    agent: str
    """Agent (and preset) of the run."""
    results: dict[str, Any]
    """eval.aggregate of its episodes."""
    partial: bool
    rows: list[dict[str, Any]] = field(default_factory=list)
    """The episodes' rows the results were computed from."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("dirs", nargs="+", type=Path, metavar="DIR", help="eval output directories")
    p.add_argument("--markdown", action="store_true", help="a Markdown table (for pasting)")


def load_run(d: Path) -> Run:
    """A run's aggregate from its directory; raises ReportError."""
    if not d.is_dir():
        raise ReportError(f"{d}: no such directory")
    if not (d / EPISODES).exists():
        raise ReportError(f"{d}: not an eval directory (no {EPISODES})")
    try:
        rows = read_rows(d / EPISODES)
    except StoreError as e:
        raise ReportError(str(e)) from None
    if not rows:
        raise ReportError(f"{d}: no finished episodes yet")
    partial = True
    if (d / RESULTS).exists():
        try:
            res = json.loads((d / RESULTS).read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
            raise ReportError(f"{d / RESULTS}: cannot read ({e})") from None
        if res.get("complete"):
            ids = {str(r["episode_id"]) for r in res.get("episodes", [])}
            rows = [r for r in rows if str(r["episode_id"]) in ids]
            partial = len(rows) != len(ids)
    agent = "?"
    try:
        ag = tomllib.loads((d / CONFIG).read_text(encoding="utf-8")).get("agent", {})  # experiment.config
        agent = ag.get("name", "?") + (f" {ag.get('preset')}" if ag.get("name") == "wmnav" else "")
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        pass
    return Run(d.name or str(d), agent, aggregate(rows), partial, rows)


def _ci(m: dict[str, Any], digits: int = 3) -> str:
    if m is None or m.get("mean") is None:
        return "-"
    s = f"{m['mean']:.{digits}f}"
    if m.get("ci95"):
        lo, hi = m["ci95"]
        s += f" [{lo:.{digits}f}, {hi:.{digits}f}]"
    return s


def _oscillation(o: dict[str, Any]) -> str:
    if o["share"]["mean"] is None:
        return "-"
    return f"{_ci(o['share'])} ({o['turn_backs']}/{o['moves']})"


def table(runs: list[Run]) -> list[list[str]]:
    """Rows of the side-by-side table: [metric, value per run...]."""
    rows: list[list[str]] = [
        ["run"] + [r.label for r in runs],
        ["agent"] + [r.agent for r in runs],
        ["episodes"] + [f"{r.results['n_episodes']}{' (partial)' if r.partial else ''}" for r in runs],
        ["SR (Habitat)"] + [_ci(r.results["success"]) for r in runs],
        ["SPL (Habitat)"] + [_ci(r.results["spl"]) for r in runs],
        ["soft SPL"] + [_ci(r.results["soft_spl"]) for r in runs],
        ["DTG (m)"] + [_ci(r.results["distance_to_goal"], 2) for r in runs],
        ["SR lenient (WMNav)"] + [_ci(r.results["success_lenient"]) for r in runs],
        ["steps / episode"] + [_ci(r.results["steps"], 1) for r in runs],
        ["VLM calls / episode"] + [_ci(r.results["vlm"]["calls_per_episode"], 1) for r in runs],
        ["VLM parse failures"] + [str(r.results["vlm"]["parse_failures"]) for r in runs],
        ["collisions / episode"] + [_ci(r.results["collisions"]["per_episode"], 2) for r in runs],
        ["false-positive stops"] + [_ci(r.results["false_positive_stops"]) for r in runs],
        ["oscillation (turn-backs / moves)"] + [_oscillation(r.results["oscillation"]) for r in runs],
    ]
    cats = sorted({c for r in runs for c in r.results["per_category"]})
    for c in cats:
        per = [r.results["per_category"].get(c) for r in runs]
        rows.append([f"{c}: SR"] + [f"{_ci(p['success'])} (n={p['n_episodes']})" if p else "-" for p in per])
        rows.append([f"{c}: SPL"] + [_ci(p["spl"]) if p else "-" for p in per])
    causes = sorted({c for r in runs for c in r.results["failure_causes"]},
                    key=lambda c: (-sum(r.results["failure_causes"].get(c, {}).get("count", 0) for r in runs), c))
    for c in causes:
        vals = []
        for r in runs:
            f = r.results["failure_causes"].get(c)
            vals.append(f"{f['count']} ({100 * f['fraction']:.0f}%)" if f else "0")
        rows.append([f"failure: {c}"] + vals)
    for name in sorted({f for r in runs for f in r.results.get("fallbacks", {})}):
        vals = []
        for r in runs:
            f = r.results["fallbacks"].get(name)
            vals.append(f"{f['total']} in {f['episodes']} ep." if f else "0")
        rows.append([f"fallback: {name}"] + vals)
    return rows


def paired(runs: list[Run]) -> list[str]:
    """Lines comparing each run after the first with the first, over the episodes both ran
    (by episode_id, unique in a run's rows: eval_store.read_rows): how many, the ones won
    (success here, not there) and lost, with the failure cause."""
    if len(runs) < 2:
        return []
    base = {str(r["episode_id"]): r for r in runs[0].rows}
    out = [f"Episode by episode against {runs[0].label}:"]
    for run in runs[1:]:
        mine = {str(r["episode_id"]): r for r in run.rows}
        both = sorted(set(base) & set(mine), key=lambda k: (int(k) if k.isdigit() else 0, k))
        won = [k for k in both if mine[k]["success"] and not base[k]["success"]]
        lost = [k for k in both if base[k]["success"] and not mine[k]["success"]]

        def names(keys, rows):
            return ", ".join(f"{k} ({rows[k].get('failure_cause') or '-'})" for k in keys)

        out.append(f"- {run.label}: {len(both)} episodes in both, {len(won)} won, {len(lost)} lost"
                   + (f"; won {names(won, base)}" if won else "") + (f"; lost {names(lost, mine)}" if lost else ""))
    return out


def render_text(rows: list[list[str]]) -> str:
    widths = [max(len(r[k]) for r in rows) for k in range(len(rows[0]))]
    lines = ["  ".join(v.ljust(w) for v, w in zip(r, widths)).rstrip() for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def render_markdown(rows: list[list[str]]) -> str:
    head, body = rows[0], rows[1:]
    out = ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] + ["---:"] * (len(head) - 1)) + "|"]
    out += ["| " + " | ".join(v.replace("|", "\\|") for v in r) + " |" for r in body]
    return "\n".join(out)


NOTE = ("SR: Habitat's rule (stop called within 0.1 m of the goal region, i.e. about 1 m of a goal object); "
        "SR lenient: WMNav's (within range at the end, stopped or not); SPL uses Habitat's SR. "
        f"Oscillation: {RULES['oscillation']}. "
        "95% intervals: Wilson (rates), Student t (means).")


def run(args: argparse.Namespace) -> int:
    runs = [load_run(d) for d in args.dirs]
    if len({r.label for r in runs}) < len(runs):  # the same folder name twice: the paths tell them apart
        for r, d in zip(runs, args.dirs):
            r.label = str(d)
    rows = table(runs)
    print(render_markdown(rows) if args.markdown else render_text(rows))
    print()
    for line in paired(runs):
        print(line)
    if len(runs) > 1:
        print()
    print(NOTE)
    return 0
