"""The offline VLM: the embedded default backend. It answers every task from the request
alone — the images' semantic labels and markers and the prompt's text — with commonsense
priors computed from the shared ProcTHOR houses (vlm.priors, bench/make_priors.py). It never
sees a map object, a pose, the house or the goal's position (a map picture sent as an image,
the text-image memory's, is read from its pixels like any image).

Replies are text in each task's JSON shape (they go through the same parser as a real VLM's):
  predict        {"directions": [{"angle", "score", "explanation"} x 6]}   (vlm.offline_world;
                 a trajectory map as a later image: vlm.offline_memory)
  plan           {"subtask", "goal_flag"}                                   (vlm.offline_world)
  explore_action {"action", "reason"}, 0 = turn around                      (vlm.offline_actions)
  goal_action    {"action", "reason", "box"}, 0 = the goal is not really there (vlm.offline_actions;
                 an image without markers, the goal_look prompt: 1 = it is there, with its box)
  stop           {"stop", "reason"}                                         (vlm.offline_actions)

Token counts are estimates: tokens_in = ceil(len(prompt) / 4) + 258 per image (Gemini's
count for an image), tokens_out = ceil(len(text) / 4); a reply longer than the request's
max_tokens is cut there, as a real model's would be. Noise (OfflineVLMConfig) is off by
default: the clean backend is the reference that ablations add errors to. All noise comes
from one numpy Generator per instance, seeded from the config.
"""

from __future__ import annotations

import json
import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from wmnav_plan.interfaces import VLMImage, VLMReply, VLMRequest
from wmnav_plan.vlm import prompt_reading as pr
from wmnav_plan.vlm.errors import VLMUnreadableRequest
from wmnav_plan.vlm.offline_actions import ActionConfig, explore_choice, goal_choice, stop_decision
from wmnav_plan.vlm.offline_memory import MapReading, MemoryMapConfig, adjust_direction, read_map
from wmnav_plan.vlm.offline_world import (
    Direction, WorldConfig, object_name, plan_subtask, predict_direction, recent_room_counts, with_current_room,
)
from wmnav_plan.vlm.priors import Priors, load_priors
from wmnav_plan.vlm.prompts import BOX_SCALE
from wmnav_plan.vlm.scene_reading import ReadingConfig, SceneReading, goal_box, read_scene, split_tiles

log = logging.getLogger(__name__)

TASKS: tuple[str, ...] = ("predict", "plan", "explore_action", "goal_action", "stop")
"""The tasks the offline VLM answers."""

MALFORMED_KINDS: tuple[str, ...] = ("prose_around", "single_quotes", "truncated", "prose_only")
"""How a malformed reply breaks the strict parser: chatty text around the JSON (in a code
fence), a Python-style dict (single quotes, True/False), JSON cut short, or prose only."""

CHARS_PER_TOKEN = 4.0
"""Characters per text token in the estimates."""
IMAGE_TOKENS = 258
"""Tokens per image in the estimates (Gemini's per-image count)."""


@dataclass(frozen=True)
class OfflineVLMConfig:
    """Settings of the offline VLM: its judgement and its (seeded) errors."""

    score_noise_std: float = 0.0
    """Std of Gaussian noise added to every predict score (then rounded, clipped to 0..10)."""
    false_detection_prob: float = 0.0
    """Per judgement of a view without the goal: reports the goal anyway (predict: 10 for that
    direction; plan: goal_flag true; goal_action: a random marker instead of 0; stop: true)."""
    missed_detection_prob: float = 0.0
    """Per judgement of a view with the goal: misses it (predict: a commonsense score; plan:
    goal_flag false; goal_action: 0; stop: false)."""
    wrong_marker_prob: float = 0.0
    """Per explore/goal action with a marker chosen: a uniformly random other marker instead
    (with no marker chosen and markers given, a random marker)."""
    malformed_prob: float = 0.0
    """Per reply: the text is broken in one of MALFORMED_KINDS (chosen uniformly)."""
    seed: int = 0
    """Seed of the instance's noise generator."""
    reading: ReadingConfig = field(default_factory=ReadingConfig)
    """Thresholds of reading the semantic images."""
    world: WorldConfig = field(default_factory=WorldConfig)
    """Weights of the direction scores and subtasks."""
    actions: ActionConfig = field(default_factory=ActionConfig)
    """Weights of the marker choices and the stop decision."""
    memory_map: MemoryMapConfig = field(default_factory=MemoryMapConfig)
    """How a trajectory map given as a later predict image is read and weighed."""

    def __post_init__(self) -> None:
        for name in ("false_detection_prob", "missed_detection_prob", "wrong_marker_prob", "malformed_prob"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"OfflineVLMConfig.{name} must be in [0, 1], got {p}")
        if self.score_noise_std < 0:
            raise ValueError(f"OfflineVLMConfig.score_noise_std must be >= 0, got {self.score_noise_std}")


class OfflineVLM:
    """A VLM (interfaces.VLM) that reads the request's semantic labels; see the module doc."""

    name = "offline"

    def __init__(self, config: OfflineVLMConfig | None = None, priors: Priors | None = None) -> None:
        """`priors`: the packaged table (vlm/data/priors.json) when None."""
        self.config = config or OfflineVLMConfig()
        self.priors = priors or load_priors()
        self._rng = np.random.default_rng(self.config.seed)

    # -- the protocol ------------------------------------------------------------------------
    def complete(self, request: VLMRequest) -> VLMReply:
        """Answer one request. Raises VLMUnreadableRequest (a VLMError: the client's counted
        fallback) for an unknown task or a request the offline VLM cannot read (no goal line,
        no mosaic layout, no semantic image)."""
        t0 = time.perf_counter()
        if request.task not in TASKS:
            raise VLMUnreadableRequest(f"unknown VLM task {request.task!r}; the offline VLM answers {list(TASKS)}")
        goal = pr.goal_category(request.prompt)
        answer = getattr(self, f"_{request.task}")(request, goal)
        text = json.dumps(answer)
        if self._chance(self.config.malformed_prob):
            text = self._malform(request.task, answer, text)
        limit = int(request.max_tokens * CHARS_PER_TOKEN)
        if request.max_tokens > 0 and len(text) > limit:
            log.debug("offline VLM reply cut at max_tokens=%d", request.max_tokens)
            text = text[:limit]
        return VLMReply(text=text, tokens_in=estimate_tokens_in(request),
                        tokens_out=math.ceil(len(text) / CHARS_PER_TOKEN),
                        latency_s=time.perf_counter() - t0, model=self.name)

    # -- tasks -------------------------------------------------------------------------------
    def _predict(self, request: VLMRequest, goal: str) -> dict:
        rows, cols, angles = pr.mosaic_layout(request.prompt)
        image = self._image(request, "predict")
        tiles = split_tiles(image.semantic, rows, cols)
        recent = recent_room_counts(pr.history_entries(request.prompt), self.config.world.history_recent)
        memory = self._memory_map(request, angles)
        out = []
        readings = with_current_room([self._read(tile, image, goal) for tile in tiles])
        for angle, reading in zip(angles, readings):
            reading = self._detect(reading)
            d: Direction = predict_direction(angle, reading, self.priors, self.config.world, recent)
            score, explanation = d.score, d.explanation
            if memory is not None and int(angle) in memory.sectors:
                score, explanation = adjust_direction(score, explanation, memory.sectors[int(angle)],
                                                      self.config.memory_map, memory.least_seen)
            if self.config.score_noise_std > 0:
                score = int(np.clip(round(score + self._rng.normal(0.0, self.config.score_noise_std)), 0, 10))
            out.append({"angle": int(angle), "score": int(score), "explanation": explanation})
        return {"directions": out}

    def _memory_map(self, request: VLMRequest, angles: list[int]) -> MapReading | None:
        """The first later image that reads as a trajectory map (vlm.offline_memory: from its
        pixels and the prompt's scale only), or None."""
        for img in request.images[1:]:
            if img.semantic is not None:  # a camera view, not a map
                continue
            reading = read_map(img.rgb, angles, pr.map_span(request.prompt), self.config.memory_map)
            if reading is not None:
                return reading
            log.debug("predict image %r does not read as a trajectory map; ignored", img.caption)
        return None

    def _plan(self, request: VLMRequest, goal: str) -> dict:
        image = self._image(request, "plan")
        reading = self._detect(self._read(image.semantic, image, goal))
        subtask, flag = plan_subtask(reading, self.priors, self.config.world, pr.previous_subtask(request.prompt))
        return {"subtask": subtask, "goal_flag": bool(flag)}

    def _explore_action(self, request: VLMRequest, goal: str) -> dict:
        image = self._image(request, "explore_action")
        whole = self._read(image.semantic, image, goal)
        subtask = pr.current_subtask(request.prompt)
        rooms = pr.rooms_mentioned(subtask) if subtask else []
        action, reason = explore_choice(image.semantic, image.labels, image.markers, whole, self.priors,
                                        self.config.actions, rooms[-1] if rooms else None, self.config.reading)
        action, reason = self._maybe_wrong_marker(action, reason, _numbers(image))
        return {"action": int(action), "reason": reason}

    def _goal_action(self, request: VLMRequest, goal: str) -> dict:
        image = self._image(request, "goal_action")
        whole = self._read(image.semantic, image, goal)
        numbers = _numbers(image)
        if not numbers:
            return self._goal_look(image, whole, goal)
        action, reason = goal_choice(image.semantic, image.labels, image.markers, whole, self.config.actions)
        if action == 0 and self._chance(self.config.false_detection_prob):
            action = numbers[int(self._rng.integers(len(numbers)))]
            reason = f"Marker {action} ends at the {object_name(goal)}."
        elif action > 0 and self._chance(self.config.missed_detection_prob):
            action, reason = 0, f"There is no {object_name(goal)} in this view after all."
        elif action > 0:
            action, reason = self._maybe_wrong_marker(action, reason, numbers)
        box = None
        at = next((m for m in image.markers if m.number == action), None) if action > 0 else None
        if at is not None:
            box = goal_box(image.semantic, image.labels, goal, (at.u, at.v), BOX_SCALE)
        return {"action": int(action), "reason": reason, "box": list(box) if box else [0, 0, 0, 0]}

    def _goal_look(self, image: VLMImage, whole: SceneReading, goal: str) -> dict:
        """goal_action on an image without markers (the goal_look prompt): 1 with the box of
        the goal instance nearest the bottom centre of the image (the one in front of the
        robot) when the goal is visible, else 0; the detection noise flips the answer (a
        false 1 comes without a box: nothing in the image to box)."""
        name = object_name(goal)
        seen = whole.goal_visible
        if seen and self._chance(self.config.missed_detection_prob):
            seen = False
        elif not seen and self._chance(self.config.false_detection_prob):
            return {"action": 1, "reason": f"A {name} is right in front of the robot.", "box": [0, 0, 0, 0]}
        if not seen:
            return {"action": 0, "reason": f"There is no {name} in this view after all.", "box": [0, 0, 0, 0]}
        h, w = image.semantic.shape[:2]
        box = goal_box(image.semantic, image.labels, goal, (0.5 * w, h - 1.0), BOX_SCALE)
        return {"action": 1, "reason": f"A {name} is in view in front of the robot.",
                "box": list(box) if box else [0, 0, 0, 0]}

    def _stop(self, request: VLMRequest, goal: str) -> dict:
        image = self._image(request, "stop")
        stop, reason = stop_decision(self._read(image.semantic, image, goal), self.config.actions)
        if not stop and self._chance(self.config.false_detection_prob):
            stop, reason = True, f"The {object_name(goal)} is right in front of the robot."
        elif stop and self._chance(self.config.missed_detection_prob):
            stop, reason = False, f"No {object_name(goal)} is close enough yet."
        return {"stop": bool(stop), "reason": reason}

    # -- helpers -----------------------------------------------------------------------------
    @staticmethod
    def _image(request: VLMRequest, task: str) -> VLMImage:
        if not request.images:
            raise VLMUnreadableRequest(f"a {task} request needs an image; got none")
        image = request.images[0]
        if image.semantic is None:
            raise VLMUnreadableRequest(f"the offline VLM reads semantic labels: the {task} request's first image "
                             f"({image.caption or 'no caption'}) has no semantic image")
        if image.semantic.shape[:2] != image.rgb.shape[:2]:
            raise VLMUnreadableRequest(f"semantic image {image.semantic.shape[:2]} does not match rgb {image.rgb.shape[:2]}")
        return image

    def _read(self, semantic: np.ndarray, image: VLMImage, goal: str) -> SceneReading:
        return read_scene(semantic, image.labels, goal, self.config.reading)

    def _chance(self, p: float) -> bool:
        return p > 0.0 and bool(self._rng.random() < p)

    def _detect(self, reading: SceneReading) -> SceneReading:
        """The reading after detection noise (a false sighting or a miss)."""
        if reading.goal_visible:
            return reading.with_goal_visible(False) if self._chance(self.config.missed_detection_prob) else reading
        return reading.with_goal_visible(True) if self._chance(self.config.false_detection_prob) else reading

    def _maybe_wrong_marker(self, action: int, reason: str, numbers: list[int]) -> tuple[int, str]:
        others = [k for k in numbers if k != action]
        if not others or not self._chance(self.config.wrong_marker_prob):
            return action, reason
        other = others[int(self._rng.integers(len(others)))]
        return other, f"Marker {other} looks like the best move."

    def _malform(self, task: str, answer: dict, text: str) -> str:
        kind = MALFORMED_KINDS[int(self._rng.integers(len(MALFORMED_KINDS)))]
        if kind == "prose_around":
            return f"Sure! Here is my answer:\n```json\n{text}\n```\nI hope this helps the robot."
        if kind == "single_quotes":
            return repr(answer)
        if kind == "truncated":
            return text[: int(self._rng.integers(1, len(text)))]
        return prose_reply(task, answer)


def _numbers(image: VLMImage) -> list[int]:
    """The numbers of the image's markers (1..n; a drawn turn-around "0" excluded)."""
    return sorted(m.number for m in image.markers if m.number >= 1)


def prose_reply(task: str, answer: dict) -> str:
    """The answer said in words, without JSON (a model ignoring the format)."""
    if task == "predict":
        best = max(answer["directions"], key=lambda d: d["score"])
        return f"The most promising direction is {best['angle']} degrees. {best['explanation']}"
    if task == "plan":
        return f"The robot should {answer['subtask']}" + (", the goal is in sight." if answer["goal_flag"] else ".")
    if task == "stop":
        return ("Yes, stop here. " if answer["stop"] else "No, keep going. ") + answer["reason"]
    return f"I would take action {answer['action']}. {answer['reason']}"


def estimate_tokens_in(request: VLMRequest) -> int:
    """ceil(len(prompt) / 4) + 258 per image."""
    return math.ceil(len(request.prompt) / CHARS_PER_TOKEN) + IMAGE_TOKENS * len(request.images)
