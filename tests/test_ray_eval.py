"""`wmnav-plan eval --ray ADDRESS`: a local Ray cluster (started here with two CPUs, stopped
at the end) runs the episodes as tasks; the results equal a local run's."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import ray  # the test extra's (and the "ray" extra's)

from wmnav_plan.cli.main import main

pytestmark = pytest.mark.slow
SMALL = ["--size", "128x96", "--steps", "2"]
"""Tiny episodes, the default (optimising) executor: its RRTConnect runs every attempt
whatever the load, so runs compare exactly."""
VOLATILE = ("wall_s", "step_timing")


def _dataset(path: Path) -> Path:
    from wmnav_sim.episodes.generate import EpisodeConfig, generate_episodes
    from wmnav_sim.episodes.habitat_format import save_dataset
    from wmnav_sim.episodes.scenes import gen_scene_id, generated_house

    houses = [(gen_scene_id(s), generated_house(s)) for s in (5, 6)]
    save_dataset(generate_episodes(houses, EpisodeConfig(per_house=2, seed=2)), path)
    return path


@pytest.fixture(scope="module")
def cluster():
    """A local Ray head owned by this process (no dashboard, 2 CPUs); shut down afterwards."""
    ctx = ray.init(num_cpus=2, include_dashboard=False, _node_ip_address="127.0.0.1",
                   logging_level="WARNING", log_to_driver=False)
    try:
        yield ctx.address_info["gcs_address"]
    finally:
        ray.shutdown()


def test_ray_eval_matches_a_local_run(cluster, tmp_path):
    ds = _dataset(tmp_path / "eps.json.gz")
    local, remote = tmp_path / "local", tmp_path / "ray"
    assert main(["eval", "--episodes", str(ds), "--out", str(local), *SMALL]) == 0
    p = subprocess.run([sys.executable, "-m", "wmnav_plan.cli.main", "eval", "--episodes", str(ds), "--out",
                        str(remote), *SMALL, "--ray", cluster], capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "Ray cluster at" in p.stdout and "2 CPUs" in p.stdout
    a, b = (json.loads((d / "results.json").read_text()) for d in (local, remote))
    assert a["n_episodes"] == b["n_episodes"] == 4
    strip = [[{k: v for k, v in r.items() if k not in VOLATILE} for r in x["episodes"]] for x in (a, b)]
    assert strip[0] == strip[1]
    for key in ("success", "spl", "soft_spl", "distance_to_goal", "per_category", "failure_causes", "vlm"):
        assert a[key] == b[key]


def test_unreachable_cluster_is_one_line_and_exit_code_2(tmp_path, capsys):
    import socket

    with socket.socket() as s:  # a free port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    ds = _dataset(tmp_path / "eps.json.gz")
    assert main(["eval", "--episodes", str(ds), "--out", str(tmp_path / "o"), "--ray", f"127.0.0.1:{port}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot reach the Ray cluster" in err[0]
    assert not (tmp_path / "o").exists()
