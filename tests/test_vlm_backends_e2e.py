"""Episodes on the simulated robot whose VLM is an HTTP backend pointed at the fake server on
loopback (tests/fakevlm_server.py): `wmnav-plan run --vlm openai --vlm-config FILE` through a
scheduled fault of every kind, recording the replies; the same run replayed from the cache with
no server; a short Gemini episode. Asserts the episodes finish, every fault is counted where
it belongs (retries, fallbacks), no key appears in any output, and the replay reproduces the
trajectory and the metrics."""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

import pytest

from fakevlm_server import FakeVLMServer
from wmnav_plan.cli import run_cmd

KEY = "sk-fake-e2e-8c41d2f09b6a4e11"
KEY_ENV = "WMNAV_TEST_E2E_KEY"
pytestmark = pytest.mark.slow

SCHEDULE = {0: "503", 2: "429", 4: "slow", 6: "truncated", 8: "drop", 10: "malformed",
            12: "500", 13: "500", 14: "500", 15: "prose", 16: "echo_key"}
"""Request index -> fault. Calls 0-5 are each answered on their second attempt; call 6 runs out
of its 3 attempts (500 x3); call 7's reply is prose; call 8 gets a 401 that echoes the key."""
RETRIED = {"http_503": 1, "http_429": 1, "timeout": 1, "connection": 2, "bad_response": 1, "http_500": 2}
FAILED = {"http_500": 1, "http_401": 1}
# The client's 4 s timeout: the slow fault (6 s) always passes it, an answered request never
# comes near it however loaded the machine (a timeout there would shift every later index).
RUN_ARGS = ["--size", "160x120", "--steps", "4", "--rooms", "3", "--vlm", "openai"]


def config(path: Path, url: str, mode: str) -> Path:
    path.write_text(f"""
[openai]
base_url = "{url}/v1"
model = "fake-vl"
api_key_env = "{KEY_ENV}"
timeout_s = 4.0

[retry]
max_attempts = 3
base_delay_s = 0.01
max_delay_s = 0.05
seed = 3

[cache]
mode = "{mode}"
path = "cache.sqlite"

[prices."fake-vl"]
usd_per_mtok_in = 0.5
usd_per_mtok_out = 1.5
""")
    return path


def run(argv: list[str]) -> int:
    p = argparse.ArgumentParser()
    run_cmd.add_arguments(p)
    return run_cmd.run(p.parse_args(argv))


def steps(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "steps.jsonl").read_text().splitlines()]


def no_key_anywhere(root: Path, *texts: str) -> list[str]:
    """The places (files under root, or the given texts) that hold the key or part of it."""
    needles = (KEY.encode(), KEY[8:].encode())
    bad = [str(f) for f in root.rglob("*") if f.is_file() and any(n in f.read_bytes() for n in needles)]
    return bad + [f"text {i}" for i, t in enumerate(texts) if any(n.decode() in t for n in needles)]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    root = tmp_path_factory.mktemp("e2e")
    with pytest.MonkeyPatch.context() as mp, FakeVLMServer(key=KEY, slow_s=6.0, retry_after="1") as server:
        mp.setenv(KEY_ENV, KEY)
        server.schedule = dict(SCHEDULE)
        toml = config(root / "record.toml", server.url, "record")
        rc = run(RUN_ARGS + ["--vlm-config", str(toml), "--out", str(root / "rec")])
    return root, rc, server


def test_an_episode_through_every_fault_finishes_with_the_faults_counted(recorded):
    root, rc, server = recorded
    out = root / "rec"
    assert rc == 0 and server.problems == []
    assert {server.requests[i].fault for i in SCHEDULE} == set(SCHEDULE.values())  # every fault was served
    meta = json.loads((out / "meta.json").read_text())["metrics"]
    usage = json.loads((out / "usage.json").read_text())
    assert meta["error"] == "" and meta["steps"] == 4
    total = usage["total"]
    assert total["retry_causes"] == RETRIED and total["error_causes"] == FAILED
    assert (meta["vlm_retries"], meta["vlm_errors"]) == (sum(RETRIED.values()), 2)
    assert total["attempts"] == usage["attempts_used"] == server.count()
    recs = steps(out)
    calls = [c for r in recs for c in r["vlm_calls"]]
    assert meta["vlm_calls"] == len(calls) == total["calls"] >= 10
    assert [c["status"] for c in calls[:9]] == ["strict"] * 6 + ["error", "fallback", "error"]
    assert "HTTP 500" in calls[6]["error"] and "HTTP 401" in calls[8]["error"] and "***" in calls[8]["error"]
    assert meta["parse_failures"] == 3  # two calls without a reply + one prose reply
    # tokens: the server's usage fields, summed per call, step and episode
    assert (meta["tokens_in"], meta["tokens_out"]) == tuple(server.served_tokens)
    assert sum(s["tokens_in"] for s in usage["steps"]) == meta["tokens_in"] and len(usage["steps"]) == 4
    assert meta["vlm_cost_usd"] == pytest.approx((meta["tokens_in"] * 0.5 + meta["tokens_out"] * 1.5) / 1e6)
    assert usage["cache"]["stored"] == len(calls) - 2  # failed calls are not recorded


def test_no_key_in_any_output_file_log_or_console(tmp_path, monkeypatch, capsys, caplog):
    caplog.set_level(logging.DEBUG)
    monkeypatch.setenv(KEY_ENV, KEY)
    with FakeVLMServer(key=KEY) as server:
        server.fail_next("echo_key", "429", "echo_key")
        toml = config(tmp_path / "k.toml", server.url, "read-through")
        assert run(["--size", "160x120", "--steps", "1", "--rooms", "3", "--vlm", "openai",
                    "--vlm-config", str(toml), "--out", str(tmp_path / "out")]) == 0
    captured = capsys.readouterr()
    assert "***" in (tmp_path / "out" / "steps.jsonl").read_text()  # the echoed key was there, redacted
    assert set(p.name for p in (tmp_path / "out").iterdir()) >= {"config.toml", "vlm.toml", "usage.json"}
    assert no_key_anywhere(tmp_path, captured.out, captured.err, caplog.text) == []


def _without_wall_time(rec: dict) -> dict:
    rec = dict(rec, timing={})
    rec["vlm_calls"] = [{k: v for k, v in c.items() if k not in ("latency_s", "error")} for c in rec["vlm_calls"]]
    if rec.get("execution"):
        rec["execution"] = {k: v for k, v in rec["execution"].items()
                            if k not in ("wall_s", "ompl_ms", "traj_ms", "mpc_ms")}
    return rec


def test_the_replayed_episode_has_the_identical_trajectory_and_metrics(recorded):
    root, _, server = recorded
    toml = config(root / "replay.toml", server.url, "replay")  # the server is shut down by now
    assert run(RUN_ARGS + ["--vlm-config", str(toml), "--out", str(root / "rep")]) == 0
    rec, rep = steps(root / "rec"), steps(root / "rep")
    assert [_without_wall_time(r) for r in rep] == [_without_wall_time(r) for r in rec]
    m_rec = json.loads((root / "rec" / "meta.json").read_text())["metrics"]
    m_rep = json.loads((root / "rep" / "meta.json").read_text())["metrics"]
    same = {k for k in m_rec if k != "wall_s" and not k.startswith("vlm_")} | {"vlm_calls"}
    assert {k: m_rep[k] for k in same} == {k: m_rec[k] for k in same}
    usage = json.loads((root / "rep" / "usage.json").read_text())
    assert usage["attempts_used"] == 0 and usage["total"]["cost_usd"] == 0.0
    assert usage["cache"]["hits"] == m_rec["vlm_calls"] - 2 and usage["total"]["error_causes"] == {"cache_miss": 2}


def test_a_gemini_episode_runs_on_the_rest_shape(tmp_path, monkeypatch):
    from dataclasses import replace

    from wmnav_plan.experiment.sim_episode import EpisodeSpec, run_sim_episode
    from wmnav_plan.interfaces import CameraSpec
    from wmnav_plan.policy.presets import build_agent
    from wmnav_plan.vlm.backends.factory import build_vlm
    from wmnav_sim.env import SIM_PRESETS, SimEnv
    from wmnav_sim.house.generator import GeneratorConfig, generate_house

    monkeypatch.setenv(KEY_ENV, KEY)
    with FakeVLMServer(key=KEY, model="gemini-2.0-flash") as server:
        server.schedule = {1: "503", 3: "truncated"}
        toml = tmp_path / "g.toml"
        toml.write_text(f'[gemini]\nbase_url = "{server.url}/v1beta"\napi_key_env = "{KEY_ENV}"\ntimeout_s = 10.0\n'
                        '[retry]\nbase_delay_s = 0.01\n[prices."gemini-2.0-flash"]\nusd_per_mtok_in = 0.1\n'
                        'usd_per_mtok_out = 0.4\n')
        vlm = build_vlm("gemini", toml)
        house = generate_house(2, GeneratorConfig(n_rooms=3))
        with SimEnv(replace(SIM_PRESETS["realistic"], camera=CameraSpec(width=160, height=120))) as env:
            res = run_sim_episode(EpisodeSpec(house, house.start, house.goal_categories()[0]),
                                  build_agent("wmnav", vlm), env, seed=1, max_steps=2)
    assert server.problems == [] and {s.protocol for s in server.requests} == {"gemini"}
    assert not res.trace.error and res.metrics["vlm_calls"] >= 3 and res.metrics["parse_failures"] == 0
    t = vlm.meter.totals()
    assert t.retry_causes == {"connection": 1, "http_503": 1} and t.attempts == server.count()
    assert res.metrics["tokens_in"] == t.tokens_in == server.served_tokens[0] and t.cost_usd > 0
