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

from dataclasses import replace

from wmnav_plan.interfaces import VLM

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

DETECTORS = ("vlm", "semantic")
"""How every agent notices and locates the goal (one setting for all, so comparisons isolate
exploration): "vlm" = the VLM's own goal reading (PredictVLM's 10 and GoalVLM's marker, as
WMNav uses); "semantic" = the simulator's perfect camera detector (goal pixels + depth)."""


def needs_vlm(agent: str, detector: str = "vlm") -> bool:
    """Whether `agent` with `detector` calls a VLM."""
    return agent in ("wmnav", "vlmnav") or detector == "vlm"


def wmnav_config(preset: str = "f") -> WMNavConfig:
    if preset not in WMNAV_PRESETS:
        raise ValueError(f"unknown preset {preset!r}; known: {', '.join(WMNAV_PRESETS)}")
    return replace(WMNAV_PRESETS[preset])


def build_agent(agent: str, vlm: VLM | None, preset: str = "f", seed: int = 0):
    """An agent by name: "wmnav" (with a preset), "vlmnav", "frontier" or "random". VLM
    agents get a VLMClient around `vlm`; the others need none."""
    from wmnav_plan.vlm.client import VLMClient

    if agent == "wmnav":
        if vlm is None:
            raise ValueError("the wmnav agent needs a VLM")
        return WMNavAgent(wmnav_config(preset), VLMClient(vlm))
    if agent == "vlmnav":
        from .baselines import VLMnavAgent, VLMnavConfig

        if vlm is None:
            raise ValueError("the vlmnav agent needs a VLM")
        return VLMnavAgent(VLMnavConfig(), VLMClient(vlm))
    if agent == "frontier":
        from .baselines import FrontierAgent, FrontierConfig

        return FrontierAgent(FrontierConfig())
    if agent == "random":
        from .baselines import RandomAgent, RandomConfig

        return RandomAgent(RandomConfig(seed=seed))
    raise ValueError(f"unknown agent {agent!r}; known: {', '.join(AGENTS)}")
