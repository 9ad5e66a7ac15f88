"""A whole episode through brain + base on loopback, with the link cut for 2 s mid-episode:
the brain holds, re-synchronises and goes on; the run's outputs are those of `run`."""

from __future__ import annotations

import json
import threading

import numpy as np
import pytest

from deploy_util import BaseProcess, Proxy, free_ports
from wmnav_plan.cli.main import main


@pytest.mark.slow
def test_deploy_episode_survives_a_dropped_link(tmp_path, capsys):
    port, lport = free_ports(), free_ports()
    out = tmp_path / "deploy"
    with BaseProcess(port, "--seed", "0") as base:
        proxy = Proxy(lport, port)
        cutter = threading.Timer(12.0, proxy.cut, args=(2.0,))
        cutter.start()
        try:
            rc = main(["deploy", "--base", f"tcp://127.0.0.1:{lport}", "--steps", "4", "--out", str(out)])
        finally:
            cutter.cancel()
            proxy.close()
        assert base.stop() == 0
    printed = capsys.readouterr().out
    assert rc == 0, printed
    for name in ("config.toml", "deploy.json", "meta.json", "steps.jsonl", "maps.npz", "topdown.png", "episode.mp4"):
        assert (out / name).exists(), name
    meta = json.loads((out / "meta.json").read_text())
    m = meta["metrics"]
    assert isinstance(m["success"], bool) and m["steps"] >= 1 and m["error"] == ""
    assert m["deploy"]["brain"]["faults"].get("link_down", 0) >= 1
    assert m["deploy"]["base"]["watchdog"]["events"]["heartbeat_lost"] >= 1
    steps = [json.loads(line) for line in (out / "steps.jsonl").read_text().splitlines()]
    assert len(steps) == m["steps"]
    maps = np.load(out / "maps.npz")
    assert maps["true_path"].shape[1] == 3 and len(maps["true_path"]) > 20
    assert m["path_length"] > 0.5 and m["ekf_pos_rmse_m"] < 0.5
