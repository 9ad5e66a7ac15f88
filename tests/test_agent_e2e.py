"""End to end: agents on the pybullet robot with the EKF pose and the optimising executor,
the offline VLM as the VLM. Slow (tens of seconds), run in CI too."""

from __future__ import annotations

from dataclasses import replace

import pytest

from wmnav_plan.experiment.sim_episode import EpisodeSpec, run_sim_episode
from wmnav_plan.interfaces import CameraSpec
from wmnav_plan.policy.presets import WMNAV_PRESETS, build_agent
from wmnav_plan.vlm.offline import OfflineVLM

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def env():
    from wmnav_sim.env import SIM_PRESETS, SimEnv

    with SimEnv(replace(SIM_PRESETS["realistic"], camera=CameraSpec(width=320, height=240))) as e:
        yield e


def _run(env, house, goal, agent="wmnav", preset="f", steps=40, detector="vlm"):
    a = build_agent(agent, OfflineVLM(), preset=preset, detector=detector)
    return run_sim_episode(EpisodeSpec(house, house.start, goal), a, env, seed=1, max_steps=steps)


def test_wmnav_finds_the_goal_in_a_small_generated_house(env):
    from wmnav_sim.house.generator import GeneratorConfig, generate_house

    house = generate_house(5, GeneratorConfig(n_rooms=4))
    res = _run(env, house, "toilet")
    m = res.metrics
    assert m["success"], m
    # one contact happens here during a recovery's blind back-off after a blocked move (the
    # executor's, open in issue 13); more than that is a regression
    assert m["collisions"] <= 1
    assert m["steps"] > 1 and m["vlm_calls"] >= 3 * (m["steps"] - 1)
    assert m["ekf_pos_rmse_m"] < 0.15
    # the stop came from the located goal, after a goal stage
    assert res.trace.records[-1].stop and any(r.stage == "goal" for r in res.trace.records)


def test_wmnav_finds_the_goal_in_a_procthor_house(env):
    from wmnav_sim.house.io import load_house

    house = load_house("procthor:h0000")  # shipped with wmnav_sim
    res = _run(env, house, "bed")
    m = res.metrics
    assert m["success"], m
    assert m["collisions"] == 0


@pytest.mark.parametrize("preset", sorted(WMNAV_PRESETS))
def test_every_preset_runs_a_few_steps(env, preset):
    from wmnav_sim.house.generator import GeneratorConfig, generate_house

    house = generate_house(2, GeneratorConfig(n_rooms=3))
    res = _run(env, house, house.goal_categories()[0], preset=preset, steps=3)
    assert not res.trace.error
    assert 1 <= res.trace.steps <= 3
    tasks = {c.task for r in res.trace.records for c in r.vlm_calls}
    cfg = WMNAV_PRESETS[preset]
    if res.trace.steps > 1 or not res.trace.stopped:
        assert "predict" in tasks
        assert ("plan" in tasks) == cfg.subtask
        assert ("stop" in tasks) == (not cfg.two_stage)


@pytest.mark.parametrize("detector", ["vlm", "semantic"])
@pytest.mark.parametrize("agent", ["frontier", "random", "vlmnav"])
def test_baselines_run_on_the_same_stack(env, agent, detector):
    from wmnav_sim.house.generator import GeneratorConfig, generate_house

    house = generate_house(5, GeneratorConfig(n_rooms=4))
    res = _run(env, house, "toilet", agent=agent, steps=6, detector=detector)
    assert not res.trace.error
    assert res.metrics["collisions"] == 0
    # the shared VLM detector asks PredictVLM every step (VLMnav, with one view: GoalVLM on
    # it); the semantic camera asks nothing (VLMnav's VLM still picks its moves); no agent
    # votes to stop
    tasks = {c.task for r in res.trace.records for c in r.vlm_calls}
    assert "stop" not in tasks
    if agent == "vlmnav":
        assert "explore_action" in tasks and ("goal_action" in tasks) == (detector == "vlm")
    elif detector == "vlm":
        assert "predict" in tasks and len(res.trace.records[0].vlm_calls) >= 1
    else:
        assert res.metrics["vlm_calls"] == 0


class _Recording:
    """An offline VLM that keeps every predict request it answers."""

    name = "offline"

    def __init__(self) -> None:
        self.vlm = OfflineVLM()
        self.predicts = []

    def complete(self, request):
        if request.task == "predict":
            self.predicts.append(request)
        return self.vlm.complete(request)


def test_text_image_memory_sends_the_trajectory_map_and_the_offline_vlm_reads_it(env):
    import json
    import math

    from wmnav_sim.house.generator import GeneratorConfig, generate_house

    from wmnav_plan.vlm.offline_memory import MemoryMapConfig, read_map
    from wmnav_plan.vlm.prompt_reading import map_span
    from wmnav_plan.vocabulary import PANORAMA_ANGLES

    house = generate_house(5, GeneratorConfig(n_rooms=4))
    backend = _Recording()
    a = build_agent("wmnav", backend, preset="c")
    res = run_sim_episode(EpisodeSpec(house, house.start, "toilet"), a, env, seed=1, max_steps=10)
    assert not res.trace.error
    assert len(backend.predicts) >= 2
    moved = 0
    for k, req in enumerate(backend.predicts):
        assert len(req.images) == 2
        mos, tmap = req.images
        assert mos.caption == "mosaic" and tmap.caption == "trajectory map" and tmap.semantic is None
        reading = read_map(tmap.rgb, list(PANORAMA_ANGLES), map_span(req.prompt))
        assert reading is not None
        if k == 0:
            assert reading.came_from is None  # nothing travelled yet
            continue
        action = res.trace.records[k - 1].action
        if action is None or action[0] < 0.5:
            continue
        # the robot drove forward at the previous step: the map shows the path behind it
        # the previous step's position, seen from here, lies in a direction the map shows the path in
        (x0, y0, _), (x1, y1, yaw1) = res.trace.records[k - 1].pose_est, res.trace.records[k].pose_est
        if math.hypot(x1 - x0, y1 - y0) >= 1.0:
            back = math.degrees(math.atan2(y0 - y1, x0 - x1) - yaw1) % 360
            # the sector holding that direction, or both when it lies within 10 degrees of
            # their border (the path then splits between them)
            near = [a for a in PANORAMA_ANGLES if abs((a - back + 180) % 360 - 180) <= 40.0]
            assert max(reading.sectors[a].path_share for a in near) > 0.1, (back, reading)
        assert math.isfinite(reading.heading_deg)
        with_map = json.loads(backend.vlm.complete(req).text)
        without = json.loads(backend.vlm.complete(replace(req, images=[mos])).text)
        base = {d["angle"]: d["score"] for d in without["directions"]}[reading.came_from]
        if 0 < base < 10:  # a goal in view (10) or no way on (0) is not the map's to change
            moved += 1
            assert with_map != without
            expl = {d["angle"]: d["explanation"] for d in with_map["directions"]}
            # named as the way it came exactly when the path fills enough of that direction
            share = reading.sectors[reading.came_from].path_share
            assert ("came from this way" in expl[reading.came_from]) == (share >= MemoryMapConfig().came_from_share)
    assert moved >= 1
