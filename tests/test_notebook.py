"""notebooks/path_analysis.ipynb runs (nbclient) on a run and on an eval made here, and its
printed figures agree with the directories' own files."""

from __future__ import annotations

import json
import re
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

from wmnav_plan.cli.main import main

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "path_analysis.ipynb"
pytestmark = pytest.mark.slow


def execute(run_dir: Path) -> tuple[str, int]:
    """Run the notebook on run_dir (written into its parameter cell); its printed text and
    the number of pictures it showed."""
    nb = nbformat.read(NOTEBOOK, as_version=4)
    assert nb.cells[0].source.lstrip().startswith("# Parameters")
    nb.cells[0].source = f"RUN_DIR = {str(run_dir)!r}"
    NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(run_dir)}}).execute()
    text, images = [], 0
    for cell in nb.cells:
        for out in cell.get("outputs", []):
            assert out.get("output_type") != "error", out
            if out.get("name") == "stdout":
                text.append(out["text"])
            images += "image/png" in out.get("data", {})
    return "".join(text), images


def test_notebook_on_a_run(tmp_path):
    out = tmp_path / "run"
    assert main(["run", "--seed", "5", "--rooms", "4", "--goal", "toilet", "--size", "160x120", "--steps", "3",
                 "--out", str(out)]) == 0
    text, images = execute(out)
    meta = json.loads((out / "meta.json").read_text())
    assert "run directory" in text
    got = float(re.search(r"executed path length ([\d.]+) m", text).group(1))
    assert got == pytest.approx(meta["metrics"]["path_length"], abs=2e-3)
    assert f"CVM snapshots: {meta['metrics']['steps']}" in text
    vmax = float(re.search(r"max speed ([\d.]+) m/s \(limit ([\d.]+)\)", text).group(2))
    assert vmax == meta["robot"]["v_max"]
    rmse = float(re.search(r"EKF position RMSE ([\d.]+) m", text).group(1))
    assert rmse == pytest.approx(meta["metrics"]["ekf_pos_rmse_m"], rel=0.05, abs=2e-3)
    assert "execute  median" in text
    assert images >= 5  # path, CVM, speed, EKF error, timings


def test_notebook_on_an_eval(tmp_path):
    from wmnav_sim.episodes.generate import EpisodeConfig, generate_episodes
    from wmnav_sim.episodes.habitat_format import save_dataset
    from wmnav_sim.episodes.scenes import gen_scene_id, generated_house

    ds = tmp_path / "eps.json.gz"
    save_dataset(generate_episodes([(gen_scene_id(7), generated_house(7))], EpisodeConfig(per_house=2, seed=3)), ds)
    out = tmp_path / "eval"
    assert main(["eval", "--episodes", str(ds), "--out", str(out), "--size", "128x96", "--steps", "2"]) == 0
    text, images = execute(out)
    res = json.loads((out / "results.json").read_text())
    assert "eval directory" in text
    assert f"{res['n_episodes']} episodes: SR {res['success']['mean']:.3f}" in text
    for cat, per in res["per_category"].items():
        assert f"{cat:12s} n={per['n_episodes']:3d}  SR {per['success']['mean']:.3f}" in text
    assert images >= 2
