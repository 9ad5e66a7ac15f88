"""Packaging and layout rules: every package is listed in pyproject, prompts ship, and the
navigation stack never imports pybullet."""

from __future__ import annotations

import ast
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _listed_packages() -> set[str]:
    return set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])


def test_every_package_dir_is_listed_in_pyproject():
    found = set()
    for base, prefix in ((ROOT / "src", ""), (ROOT / "sim", "")):
        for init in base.rglob("__init__.py"):
            rel = init.parent.relative_to(base)
            found.add(prefix + ".".join(rel.parts))
    found.add("wmnav_prompts")
    assert found == _listed_packages()


def test_navigation_stack_never_imports_pybullet():
    offenders = []
    for f in (ROOT / "src" / "wmnav_plan").rglob("*.py"):
        tree = ast.parse(f.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            if any(n.split(".")[0] == "pybullet" or n.startswith("pybullet_") for n in names):
                offenders.append(str(f.relative_to(ROOT)))
    assert offenders == []


def test_importing_the_stack_does_not_load_pybullet():
    modules = sorted(
        ".".join(("wmnav_plan",) + f.relative_to(ROOT / "src" / "wmnav_plan").with_suffix("").parts)
        .removesuffix(".__init__")
        for f in (ROOT / "src" / "wmnav_plan").rglob("*.py")
        if not {"cli", "experiment"} & set(f.parts)  # these attach the stack to the simulator on demand
    )
    code = "import importlib, sys\n" + "".join(f"importlib.import_module({m!r})\n" for m in modules) + \
        "print('pybullet' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_cli_help_lists_commands():
    out = subprocess.run([sys.executable, "-m", "wmnav_plan.cli.main", "--help"], capture_output=True, text=True)
    assert out.returncode == 0
    for cmd in ("run", "episodes", "house"):
        assert cmd in out.stdout
