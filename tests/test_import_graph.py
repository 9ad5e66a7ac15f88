"""The import graph of wmnav_plan and wmnav_sim (read with ast, every import statement,
including those inside functions and under TYPE_CHECKING): no cycles, and the layers point one
way.

The navigation stack's data flow is observation (perception, estimation) -> world model ->
policy -> planning -> control -> robot. In imports: the world model reads perception's
outputs; the policy reads the world model and the VLM and commands the execution layer
(control's executor, which runs planning and the MPC); nothing below the policy imports it,
and nothing imports the wiring (experiment, cli) but the CLI. The base modules beside
interfaces.py (frames, vocabulary, metrics, ...) import only each other, interfaces.py imports
nothing of the package, and the simulator (wmnav_sim) sees only the base of the stack: only
cli/ and experiment/ may import wmnav_sim.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = {"wmnav_plan": ROOT / "src" / "wmnav_plan", "wmnav_sim": ROOT / "sim" / "wmnav_sim",
            "wmnav_prompts": ROOT / "prompts"}

# Sub-packages of wmnav_plan by level: an import must go to a strictly lower level (or stay in
# its own sub-package). Level 0 is the base: the top-level modules and the prompt templates.
LEVELS = {
    "viz": 1,           # painting images (markers, mosaics, heat maps): plain arrays in, pixels out
    "vlm": 1,           # the VLM interface, backends, prompts, the offline VLM
    "perception": 1,    # observation: depth, navigability, occupancy
    "estimation": 1,    # observation: the EKF pose
    "world_model": 2,   # the curiosity value map, from perception's outputs
    "planning": 2,      # OMPL paths, CasADi trajectories, grid search
    "control": 3,       # MPC and the executor (runs planning, tracks with the MPC, drives the robot)
    "policy": 4,        # the agents: world model + VLM -> an action for the execution layer
    "eval": 5,          # aggregation of finished episodes
    "deploy": 5,        # the deployment link: schema, base loop and watchdog, the brain's LinkRobot
    "experiment": 6,    # the simulator wiring: configs, one episode, the eval runner
    "cli": 7,           # the wmnav-plan command
}
MAY_IMPORT_SIM = {"experiment", "cli"}


def _modules() -> dict[str, Path]:
    mods = {}
    for pkg, root in PACKAGES.items():
        for p in root.rglob("*.py"):
            parts = [pkg, *p.relative_to(root).with_suffix("").parts]
            if parts[-1] == "__init__":
                parts = parts[:-1]
            mods[".".join(parts)] = p
    return mods


def _graph() -> dict[str, set[str]]:
    mods = _modules()
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for m, p in mods.items():
        is_pkg = p.name == "__init__.py"
        for node in ast.walk(ast.parse(p.read_text(), str(p))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = m.split(".") if is_pkg else m.split(".")[:-1]
                    base = base[:len(base) - node.level + 1]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                names = [target] + [f"{target}.{a.name}" for a in node.names]
            else:
                continue
            for n in names:
                while n and n not in mods:
                    n = n.rpartition(".")[0]
                if n and n != m:
                    graph[m].add(n)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def _sub(m: str) -> str | None:
    """The wmnav_plan sub-package of a module, None for a base module."""
    parts = m.split(".")
    if parts[0] != "wmnav_plan" or len(parts) < 2 or parts[1] not in LEVELS:
        return None
    return parts[1]


def _level(m: str) -> int:
    if m.startswith("wmnav_sim"):
        return -1  # the simulated robot: below the whole stack
    s = _sub(m)
    return 0 if s is None else LEVELS[s]


def test_the_graph_is_read():
    g = _graph()
    assert "wmnav_plan.interfaces" in g and "wmnav_sim.env" in g
    assert "wmnav_plan.interfaces" in g["wmnav_sim.env"]
    assert "wmnav_plan.world_model.cvm" in g["wmnav_plan.policy.wmnav"]
    # every sub-package has a level
    subs = {p.name for p in PACKAGES["wmnav_plan"].iterdir() if (p / "__init__.py").exists()}
    assert subs == set(LEVELS), subs ^ set(LEVELS)


def test_no_import_cycles():
    assert _cycles(_graph()) == []


def test_interfaces_imports_nothing_of_the_package():
    g = _graph()
    assert g["wmnav_plan.interfaces"] == set()


def test_layers_point_one_way():
    bad = []
    for a, targets in _graph().items():
        if not a.startswith("wmnav_plan"):
            continue
        for b in targets:
            if b.startswith("wmnav_sim") or b.startswith("wmnav_prompts") or _sub(a) == _sub(b) is not None:
                continue
            if _level(a) == _level(b) == 0:
                continue  # base modules import each other (without cycles, see above)
            if _level(b) >= _level(a):
                bad.append(f"{a} -> {b}")
    assert bad == []


def test_only_the_wiring_imports_the_simulator():
    bad = [f"{a} -> {b}" for a, targets in _graph().items() if a.startswith("wmnav_plan")
           for b in targets if b.startswith("wmnav_sim") and _sub(a) not in MAY_IMPORT_SIM]
    assert bad == []


def test_the_simulator_sees_only_the_base_of_the_stack():
    bad = [f"{a} -> {b}" for a, targets in _graph().items() if a.startswith("wmnav_sim")
           for b in targets if b.startswith("wmnav_plan") and _level(b) != 0]
    assert bad == []
