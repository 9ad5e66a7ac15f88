"""Named agent configurations and the agent factory (plain dicts, no registry).

WMNav's ablation table (paper Table 2) as presets "a".."f", row by row as the paper gives
them (SD = subtask decomposition, TAP = two-stage action proposer), plus "g": WMNav (f) with
this project's additions beyond the paper (see WMNavConfig's fields marked "beyond the paper").

| preset | memory     | SD  | TAP | paper SR / SPL (HM3D v0.2) |
|--------|------------|-----|-----|----------------------------|
| a      | none       | off | off | 65.8 / 25.8                |
| b      | none       | on  | off | 67.4 / 33.1                |
| c      | text_image | on  | off | 62.0 / 29.6                |
| d      | cvm        | off | off | 69.5 / 34.9                |
| e      | cvm        | on  | off | 70.1 / 34.7                |
| f      | cvm        | on  | on  | 72.2 / 33.3  (WMNav)       |
| g      | cvm        | on  | on  | -  (f + frontier-aware read-back, beyond the paper) |
"""

from __future__ import annotations

import copy
from dataclasses import replace

from wmnav_plan.interfaces import VLM

from .detect import DETECTORS
from .wmnav import WMNavAgent, WMNavConfig

WMNAV_PRESETS: dict[str, WMNavConfig] = {
    "a": WMNavConfig(memory="none", subtask=False, two_stage=False),
    "b": WMNavConfig(memory="none", subtask=True, two_stage=False),
    "c": WMNavConfig(memory="text_image", subtask=True, two_stage=False),
    "d": WMNavConfig(memory="cvm", subtask=False, two_stage=False),
    "e": WMNavConfig(memory="cvm", subtask=True, two_stage=False),
    "f": WMNavConfig(memory="cvm", subtask=True, two_stage=True),
    "g": WMNavConfig(memory="cvm", subtask=True, two_stage=True, frontier_weight=0.5),
}

PAPER_TABLE2: dict[str, tuple[float, float]] = {
    "a": (65.8, 25.8), "b": (67.4, 33.1), "c": (62.0, 29.6), "d": (69.5, 34.9), "e": (70.1, 34.7),
    "f": (72.2, 33.3),
}
"""The paper's Table 2 (SR %, SPL %) per preset, HM3D v0.2, for comparison tables."""

AGENTS = ("wmnav", "vlmnav", "frontier", "random")

def needs_vlm(agent: str, detector: str = "vlm") -> bool:
    """Whether `agent` with `detector` calls a VLM."""
    return agent in ("wmnav", "vlmnav") or detector == "vlm"  # vlmnav's VLM also picks its moves


def wmnav_config(preset: str = "f") -> WMNavConfig:
    """A deep copy of the preset's (frozen) config: nothing is shared with WMNAV_PRESETS."""
    if preset not in WMNAV_PRESETS:
        raise ValueError(f"unknown preset {preset!r}; known: {', '.join(WMNAV_PRESETS)}")
    return copy.deepcopy(WMNAV_PRESETS[preset])


def build_agent(agent: str, vlm: VLM | None, preset: str = "f", seed: int = 0, detector: str = "vlm",
                wmnav: WMNavConfig | None = None):
    """An agent by name: "wmnav" (with a preset, or the given `wmnav` config), "vlmnav",
    "frontier" or "random", with the goal detector shared by every agent of a comparison
    (DETECTORS). Agents that call a VLM (needs_vlm) get a VLMClient around `vlm`."""
    from wmnav_plan.vlm.client import VLMClient

    if detector not in DETECTORS:
        raise ValueError(f"unknown detector {detector!r}; known: {', '.join(DETECTORS)}")
    if needs_vlm(agent, detector) and vlm is None:
        raise ValueError(f"the {agent} agent with the {detector} detector needs a VLM")
    client = VLMClient(vlm) if vlm is not None else None
    if agent == "wmnav":
        return WMNavAgent(replace(wmnav if wmnav is not None else wmnav_config(preset), detector=detector), client)
    if agent == "vlmnav":
        from .baselines import VLMnavAgent, VLMnavConfig

        return VLMnavAgent(VLMnavConfig(detector=detector), client)
    if agent == "frontier":
        from .baselines import FrontierAgent, FrontierConfig

        return FrontierAgent(FrontierConfig(detector=detector), client if detector == "vlm" else None)
    if agent == "random":
        from .baselines import RandomAgent, RandomConfig

        return RandomAgent(RandomConfig(seed=seed, detector=detector), client if detector == "vlm" else None)
    raise ValueError(f"unknown agent {agent!r}; known: {', '.join(AGENTS)}")
