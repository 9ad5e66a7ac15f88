"""The one experiment config: saved whole, read back equal (every field), unknown and derived
keys refused by name, flags as overrides, `--config` reruns, and the same episode giving the
same result under `run` and under `eval`."""

from __future__ import annotations

import json
import tomllib
import typing
from dataclasses import FrozenInstanceError, fields, is_dataclass, replace
from pathlib import Path

import pytest

from wmnav_plan.cli.main import main
from wmnav_plan.experiment.config import (
    DERIVED, ConfigError, ExperimentConfig, _hints, from_plain, override, to_plain, wmnav_config,
)
from wmnav_plan.experiment.eval_store import read_rows

VALID = {
    "agent.name": "vlmnav", "agent.preset": "a", "agent.detector": "semantic", "vlm.backend": "gemini",
    "stack.executor": "naive", "episodes.goal": "bed", "episodes.categories": ("bed", "sofa"),
    "simulator.renderer": "egl", "agent.overrides": {"fallback_move": 0.3, "memory": "none", "cvm": {"ray_width": 0.5}},
    "stack.execution.planner.planner": "rrtstar", "stack.execution.planner.ompl_log_level": "error",
    "stack.execution.mpc.solver": "ipopt", "stack.execution.mpc.backend": "c",
    "stack.execution.mpc.velocity_state": "command",
}
"""Other valid values of the fields the config validates."""


def leaves(obj, path=""):
    """(key, value, type hint) of every non-derived leaf of a config object."""
    for f in fields(obj):
        key = f"{path}.{f.name}" if path else f.name
        if key in DERIVED:
            continue
        v = getattr(obj, f.name)
        if is_dataclass(v):
            yield from leaves(v, key)
        else:
            yield key, v, _hints(type(obj))[f.name]


def changed(key, v, hint):
    if key in VALID:
        return VALID[key]
    if v is None:
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        return args[0](1) if args[0] in (int, float) else "x"
    if isinstance(v, bool):
        return not v
    if isinstance(v, int):
        return v + 1
    if isinstance(v, float):
        return 0.5 * v + 0.0625
    if isinstance(v, str):
        return v + "x" if v else "/tmp/x"
    if isinstance(v, tuple):
        return tuple(changed(key, x, type(x)) for x in v)
    raise AssertionError(f"{key}: no change for {v!r}")


def with_leaf(cfg, key, value):
    *parents, leaf = key.split(".")
    objs = [cfg]
    for p in parents:
        objs.append(getattr(objs[-1], p))
    new = value
    for obj, name in zip(reversed(objs), reversed([*parents, leaf])):
        new = replace(obj, **{name: new})
    return new


def test_every_field_round_trips_through_the_file(tmp_path):
    base = ExperimentConfig()
    keys = list(leaves(base))
    assert len(keys) > 150  # robot, camera, simulator, stack, agent, vlm and episodes, all of them
    saved = tomllib.loads(base.to_toml())
    flat = set()

    def walk(d, p=""):
        for k, v in d.items():
            if isinstance(v, dict) and k != "overrides":
                walk(v, f"{p}{k}.")
            else:
                flat.add(f"{p}{k}")
    walk(saved)
    assert flat == {k for k, _, _ in keys}  # saved whole, derived keys left out
    for key, v, hint in keys:
        cfg = with_leaf(base, key, changed(key, v, hint))
        if key == "agent.name":
            cfg = with_leaf(cfg, "agent.overrides", {})
        path = tmp_path / "config.toml"
        cfg.save(path)
        back = ExperimentConfig.load(path)
        assert back == cfg, key
        assert back != base, key
    # a None (TOML has no null) and a value set back to None
    cfg = with_leaf(base, "stack.ekf.gate_chi2", None)
    assert ExperimentConfig.from_toml(cfg.to_toml()) == cfg


def test_unknown_and_derived_keys_and_wrong_types_are_named(tmp_path):
    text = ExperimentConfig().to_toml()
    for bad, match in [
        (text + "\n[stack.ekf2]\nx = 1\n", "unknown key 'stack.ekf2'"),
        (text.replace("[stack.ekf]\n", "[stack.ekf]\nnoise = 1.0\n"), "unknown key 'stack.ekf.noise'"),
        ("[stack.occupancy]\nrobot_radius = 0.3\n", "stack.occupancy.robot_radius is derived from robot.radius"),
        ("[stack.execution.mpc]\nv_max = 2.0\n", "derived from robot.v_max"),
        ("[episodes]\nmax_steps = 'many'\n", "episodes.max_steps must be a int"),
        ("[agent]\npreset = 'zz'\n", "agent.preset must be one of"),
        ("[agent.overrides]\nfallback = 1.0\n", "unknown key 'agent.overrides.fallback'"),
        ("[run]\nagent = 'wmnav'\n", "unknown key 'run'"),
    ]:
        p = tmp_path / "c.toml"
        p.write_text(bad)
        with pytest.raises(ConfigError, match=match):
            ExperimentConfig.load(p)
    with pytest.raises(ConfigError, match="no such file"):
        ExperimentConfig.load(tmp_path / "none.toml")


def test_robot_spec_is_the_one_source_of_size_and_limits():
    cfg = from_plain({"robot": {"radius": 0.25, "v_max": 0.7, "control_dt": 0.05}})
    assert cfg.stack.occupancy.robot_radius == 0.25 and cfg.simulator.robot == cfg.robot
    assert cfg.stack.execution.trajopt.v_max == 0.7 and cfg.stack.execution.mpc.v_max == 0.7
    assert cfg.stack.execution.mpc.dt == 0.05
    assert from_plain({"camera": {"width": 320}}).simulator.camera.width == 320


def test_flags_are_overrides_and_presets_take_overrides():
    cfg = override(ExperimentConfig(), agent="wmnav", preset="d", sim="ideal", width=320, height=240,
                   hallucination=0.1, categories=["bed", "bed"], max_steps=7)
    assert (cfg.agent.preset, cfg.camera.width, cfg.vlm.offline.false_detection_prob) == ("d", 320, 0.1)
    assert cfg.episodes.categories == ("bed",) and cfg.episodes.max_steps == 7
    assert cfg.simulator.pose_fix.rate_hz == 0.0  # the ideal simulator: no pose fixes
    with pytest.raises(ConfigError, match="unknown setting 'colour'"):
        override(cfg, colour="red")
    tuned = from_plain({"agent": {"preset": "d", "overrides": {"fallback_move": 0.3}}})
    assert wmnav_config(tuned).fallback_move == 0.3 and wmnav_config(tuned).memory == "cvm"


def test_plan_side_configs_are_frozen_and_not_shared_with_the_presets():
    from wmnav_plan.policy.presets import WMNAV_PRESETS
    from wmnav_plan.policy.presets import wmnav_config as preset_config

    cfg = ExperimentConfig()
    with pytest.raises(FrozenInstanceError):
        cfg.stack.execution.trajopt.v_max = 3.0  # type: ignore[misc]
    a = preset_config("f")
    assert a == WMNAV_PRESETS["f"]
    assert all(getattr(a, f.name) is not getattr(WMNAV_PRESETS["f"], f.name)
               for f in fields(a) if is_dataclass(getattr(a, f.name)))


def test_the_executor_leaves_its_config_alone():
    from wmnav_plan.control.executor import ExecutorConfig, OptimisingExecutor
    from wmnav_plan.interfaces import RobotSpec

    class Robot:
        spec = RobotSpec(v_max=0.3)

    class Driver:
        robot = Robot()

    given = ExecutorConfig()
    ex = OptimisingExecutor(Driver(), None, given)
    assert ex.config.trajopt.v_max == 0.3 and ex.config.mpc.v_max == 0.3
    assert given == ExecutorConfig() and given.trajopt.v_max != 0.3


SMALL = ["--size", "128x96", "--steps", "3"]


def test_config_reruns_and_the_same_episode_under_run_and_eval(tmp_path):
    import sys

    sys.path.insert(0, str(Path(__file__).parent))
    from test_eval import make_dataset

    ds = make_dataset(tmp_path / "eps.json.gz", seeds=(1,), per_house=1)
    assert main(["eval", "--episodes", str(ds), "--out", str(tmp_path / "ev"), *SMALL]) == 0
    row = read_rows(tmp_path / "ev" / "episodes.jsonl")[0]
    assert main(["run", "--episodes", str(ds), "--episode-id", row["episode_id"], *SMALL,
                 "--out", str(tmp_path / "run")]) == 0
    m = json.loads((tmp_path / "run" / "meta.json").read_text())["metrics"]
    keys = ("success", "spl", "soft_spl", "distance_to_goal", "steps", "path_length", "collisions",
            "failure_cause", "vlm_calls", "geodesic_distance")
    assert {k: m[k] for k in keys} == {k: row[k] for k in keys}
    # the eval's config reruns the same episode under run, and the run's config reruns it again
    assert main(["run", "--config", str(tmp_path / "ev" / "config.toml"), "--out", str(tmp_path / "again")]) == 0
    again = json.loads((tmp_path / "again" / "meta.json").read_text())["metrics"]
    assert {k: again[k] for k in keys} == {k: m[k] for k in keys}
    saved, eval_saved = (ExperimentConfig.load(tmp_path / d / "config.toml") for d in ("run", "again"))
    assert saved == replace(eval_saved, episodes=replace(eval_saved.episodes, episode_id=row["episode_id"]))
    assert to_plain(saved)["episodes"]["dataset"] == str(ds.resolve())
