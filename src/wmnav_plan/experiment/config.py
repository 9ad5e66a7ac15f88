"""The one experiment configuration: what `wmnav-plan run` and `wmnav-plan eval` (and a future
`deploy`) need to run an episode, nested and frozen, saved whole as `config.toml` beside every
run and eval, and read back to an equal object.

Sections: `robot` (interfaces.RobotSpec: footprint, limits, control period), `camera`
(interfaces.CameraSpec), `simulator` (wmnav_sim.env.SimConfig without its camera and robot,
which are the two sections above), `stack` (policy.stack.StackConfig: estimation, mapping,
executor with planning, trajectory and MPC), `agent` (name, preset, detector and overrides of
any preset field), `vlm` (backend, settings file, the offline VLM's settings and noise) and
`episodes` (which episode or episodes).

`RobotSpec` is the one source of the robot's size and limits: the fields that copy it
(`DERIVED`) are set from it when the config is built, are not written to the file, and a
file that sets one is an error naming the key. Command-line flags are overrides of the
config (`override`, by the flat names in `FLAT`). An unknown key in a file, or a value of the
wrong type, is a ConfigError naming the key.
"""

from __future__ import annotations

import dataclasses
import functools
import types
import typing
from dataclasses import dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from typing import Any

import tomli_w

from wmnav_plan.errors import UserError
from wmnav_plan.files import read_toml
from wmnav_plan.interfaces import CameraSpec, RobotSpec
from wmnav_plan.policy.presets import AGENTS, DETECTORS, WMNAV_PRESETS
from wmnav_plan.policy.stack import EXECUTORS, StackConfig
from wmnav_plan.policy.wmnav import WMNavConfig
from wmnav_plan.vlm.backends.factory import BACKENDS
from wmnav_plan.vlm.offline import OfflineVLMConfig
from wmnav_plan.vocabulary import GOAL_CATEGORIES
from wmnav_sim.config import SIM_PRESETS, SimConfig


class ConfigError(UserError):
    """A configuration that cannot be used; the message names the key and says why."""


@dataclass(frozen=True)
class AgentSettings:
    name: str = "wmnav"
    """The agent: one of policy.presets.AGENTS ("wmnav", "vlmnav", "frontier", "random")."""
    preset: str = "f"
    """WMNav preset: any name of policy.presets.WMNAV_PRESETS (the paper's Table 2 rows and
    this project's additions)."""
    detector: str = "vlm"
    """How every agent notices the goal: one of policy.presets.DETECTORS."""
    overrides: dict[str, Any] = field(default_factory=dict)
    """WMNav only: fields of the preset's WMNavConfig to change (units as there), nested
    tables for its nested configs; {} = the preset as it is."""


@dataclass(frozen=True)
class VLMSettings:
    backend: str = "offline"
    """The VLM backend: one of vlm.backends.factory.BACKENDS."""
    settings: str = ""
    """TOML file of the backend's settings (docs/vlm_backends.md), an absolute path; "" = the
    defaults. It names the environment variable of an API key, never the key."""
    offline: OfflineVLMConfig = field(default_factory=OfflineVLMConfig)
    """The offline VLM's judgement and noise (false_detection_prob is eval's
    --hallucination); its seed is each episode's. Only with the offline backend and no
    settings file may it differ from the defaults."""


@dataclass(frozen=True)
class EpisodeSelection:
    house: str = ""
    """One episode in this house file (our JSON or ProcTHOR JSON); "" = the generator with
    house_seed (when no dataset is given)."""
    house_seed: int = 0
    """Generator seed of the built-in house."""
    rooms: int = 0
    """Rooms of the generated house (1-12); 0 = drawn from the seed."""
    goal: str = ""
    """Goal category of the one episode; "" = drawn from those the house has (with seed)."""
    seed: int = 0
    """Seed of the one episode (sensor noise, goal choice, random agents); episodes of a
    dataset use a seed derived from their episode_id instead."""
    dataset: str = ""
    """An episodes file (Habitat json.gz), an absolute path: eval runs its episodes, run the
    one named by episode_id; "" = none."""
    episode_id: str = ""
    """run with a dataset: the episode to run ("" = the first selected)."""
    categories: tuple[str, ...] = ()
    """Only episodes of these goal categories (() = all)."""
    limit: int = 0
    """At most this many episodes, in file order after the category filter (0 = all)."""
    max_steps: int = 40
    """Decision steps per episode."""


def _sim_defaults() -> SimConfig:
    return SIM_PRESETS["realistic"]


@dataclass(frozen=True)
class ExperimentConfig:
    robot: RobotSpec = field(default_factory=RobotSpec)
    """The robot's footprint, limits and control period (the one source of them)."""
    camera: CameraSpec = field(default_factory=CameraSpec)
    """The camera's intrinsics, mounting and depth range."""
    simulator: SimConfig = field(default_factory=_sim_defaults)
    """The simulated world (odometry noise, pose fixes, physics, rendering, build seed);
    its camera and robot are the sections above."""
    stack: StackConfig = field(default_factory=StackConfig)
    """The robot-side stack: EKF, occupancy map, executor (OMPL, trajectory, MPC)."""
    agent: AgentSettings = field(default_factory=AgentSettings)
    """Which agent, with which preset and overrides."""
    vlm: VLMSettings = field(default_factory=VLMSettings)
    """Which VLM."""
    episodes: EpisodeSelection = field(default_factory=EpisodeSelection)
    """Which episode or episodes."""

    def __post_init__(self) -> None:
        r = self.robot
        lim = dict(v_max=r.v_max, omega_max=r.omega_max, accel_max=r.accel_max, alpha_max=r.alpha_max)
        ex = self.stack.execution
        stack = replace(self.stack, occupancy=replace(self.stack.occupancy, robot_radius=r.radius),
                        execution=replace(ex, trajopt=replace(ex.trajopt, **lim),
                                          mpc=replace(ex.mpc, dt=r.control_dt, **lim)))
        object.__setattr__(self, "stack", stack)
        object.__setattr__(self, "simulator", replace(self.simulator, camera=self.camera, robot=self.robot))
        self.validate()

    def validate(self) -> None:
        """Raise ConfigError for a value no run can use (naming its key)."""
        a, v, e, c = self.agent, self.vlm, self.episodes, self.camera
        bad = [x for x in e.categories if x not in GOAL_CATEGORIES]
        checks = [
            (a.name in AGENTS, "agent.name", f"one of {', '.join(AGENTS)}", a.name),
            (a.preset in WMNAV_PRESETS, "agent.preset", f"one of {', '.join(WMNAV_PRESETS)}", a.preset),
            (a.detector in DETECTORS, "agent.detector", f"one of {', '.join(DETECTORS)}", a.detector),
            (not a.overrides or a.name == "wmnav", "agent.overrides", "empty for an agent other than wmnav",
             a.overrides),
            (v.backend in BACKENDS, "vlm.backend", f"one of {', '.join(BACKENDS)}", v.backend),
            (v.offline == OfflineVLMConfig() or (v.backend == "offline" and not v.settings), "vlm.offline",
             "the defaults unless the backend is offline without a settings file", "other settings"),
            (self.stack.executor in EXECUTORS, "stack.executor", f"one of {', '.join(EXECUTORS)}",
             self.stack.executor),
            (0 <= e.rooms <= 12, "episodes.rooms", "1-12 (0 = from the seed)", e.rooms),
            (not e.goal or e.goal in GOAL_CATEGORIES, "episodes.goal", f"one of {', '.join(GOAL_CATEGORIES)}",
             e.goal),
            (not bad, "episodes.categories", f"goal categories ({', '.join(GOAL_CATEGORIES)})", bad),
            (e.limit >= 0, "episodes.limit", ">= 0", e.limit),
            (e.max_steps >= 1, "episodes.max_steps", ">= 1", e.max_steps),
            (16 <= c.width <= 4096 and 16 <= c.height <= 4096, "camera.width/height", "16-4096 pixels",
             f"{c.width}x{c.height}"),
        ]
        for ok, key, want, got in checks:
            if not ok:
                raise ConfigError(f"{key} must be {want}, got {got!r}")
        wmnav_config(self)  # the overrides name WMNavConfig fields with values of their types

    # -- the file ---------------------------------------------------------------------------
    def to_toml(self) -> str:
        return tomli_w.dumps(to_plain(self))

    def save(self, path: Path) -> None:
        Path(path).write_text(self.to_toml())

    @classmethod
    def from_toml(cls, text: str, where: str = "config") -> ExperimentConfig:
        import tomllib

        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise ConfigError(f"{where}: not valid TOML ({e})") from None
        return from_plain(data, where)

    @classmethod
    def load(cls, path: Path) -> ExperimentConfig:
        return from_plain(read_toml(path, ConfigError), str(path))


DERIVED: dict[str, str] = {
    "simulator.camera": "camera",
    "simulator.robot": "robot",
    "stack.occupancy.robot_radius": "robot.radius",
    **{f"stack.execution.trajopt.{k}": f"robot.{k}" for k in ("v_max", "omega_max", "accel_max", "alpha_max")},
    **{f"stack.execution.mpc.{k}": f"robot.{k}" for k in ("v_max", "omega_max", "accel_max", "alpha_max")},
    "stack.execution.mpc.dt": "robot.control_dt",
    "vlm.offline.seed": "the episode's seed",
}
"""Keys set from another part of the config when it is built (key -> its source); never in
the file."""


# -- plain data <-> dataclasses -------------------------------------------------------------
NONE = "none"
"""How a None value is written (TOML has no null)."""


def to_plain(obj: Any, path: str = "") -> Any:
    """TOML-ready data of a config object: dataclasses become tables (DERIVED keys left
    out), tuples lists, None "none"."""
    if is_dataclass(obj):
        out = {}
        for f in fields(obj):
            key = f"{path}.{f.name}" if path else f.name
            if key not in DERIVED:
                out[f.name] = to_plain(getattr(obj, f.name), key)
        return out
    if isinstance(obj, dict):
        return {str(k): to_plain(v, f"{path}.{k}") for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_plain(v, path) for v in obj]
    if obj is None:
        return NONE
    return obj


def from_plain(data: dict[str, Any], where: str = "config") -> ExperimentConfig:
    """The ExperimentConfig of plain data (a parsed config.toml): missing keys keep their
    defaults; an unknown or derived key, or a value of the wrong type, is a ConfigError."""
    return _build(ExperimentConfig, data, ExperimentConfig(), "", where)


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _build(cls: type, data: Any, base: Any, path: str, where: str) -> Any:
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: {path or 'the file'} must be a table, got {data!r}")
    names = {f.name for f in fields(cls)}
    changes = {}
    for key, value in data.items():
        full = f"{path}.{key}" if path else key
        if key not in names:
            raise ConfigError(f"{where}: unknown key {full!r}")
        if full in DERIVED:
            raise ConfigError(f"{where}: {full} is derived from {DERIVED[full]}; set that instead")
        changes[key] = _value(_hints(cls)[key], value, getattr(base, key), full, where)
    try:
        return replace(base, **changes)
    except (ValueError, TypeError) as e:
        if isinstance(e, ConfigError):
            raise
        raise ConfigError(f"{where}: {path or 'the config'}: {e}") from None


def _value(hint: Any, value: Any, current: Any, path: str, where: str) -> Any:
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if type(None) in args and value == NONE:
            return None
        inner = [a for a in args if a is not type(None)]
        hint = inner[0] if len(inner) == 1 else hint
        origin, args = typing.get_origin(hint), typing.get_args(hint)
    if isinstance(hint, type) and is_dataclass(hint):
        return _build(hint, value, current if current is not None else hint(), path, where)
    if origin is tuple:
        if not isinstance(value, list):
            raise ConfigError(f"{where}: {path} must be a list, got {value!r}")
        elems = args[:1] * len(value) if len(args) == 2 and args[1] is Ellipsis else args
        if len(elems) != len(value):
            raise ConfigError(f"{where}: {path} must have {len(elems)} entries, got {len(value)}")
        return tuple(_value(h, v, None, f"{path}[{i}]", where) for i, (h, v) in enumerate(zip(elems, value)))
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: {path} must be a table, got {value!r}")
        return dict(value)
    if hint is Any:
        return value
    if hint is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if hint in (int, float, str, bool):
        if not isinstance(value, hint) or (isinstance(value, bool) and hint is not bool):
            raise ConfigError(f"{where}: {path} must be a {hint.__name__}, got {value!r}")
        return value
    raise ConfigError(f"{where}: {path} has a type the file cannot hold ({hint})")


# -- what the config builds ------------------------------------------------------------------
def wmnav_config(cfg: ExperimentConfig) -> WMNavConfig:
    """The WMNav agent's config: the preset with the agent's overrides applied."""
    base = WMNAV_PRESETS[cfg.agent.preset]
    return _build(WMNavConfig, cfg.agent.overrides, base, "agent.overrides", "config")


# -- command-line overrides ------------------------------------------------------------------
FLAT: dict[str, str] = {
    "house": "episodes.house", "house_seed": "episodes.house_seed", "rooms": "episodes.rooms",
    "goal": "episodes.goal", "seed": "episodes.seed", "episodes": "episodes.dataset",
    "episode_id": "episodes.episode_id", "categories": "episodes.categories", "limit": "episodes.limit",
    "max_steps": "episodes.max_steps", "agent": "agent.name", "preset": "agent.preset",
    "detector": "agent.detector", "vlm": "vlm.backend", "vlm_config": "vlm.settings",
    "hallucination": "vlm.offline.false_detection_prob", "executor": "stack.executor",
    "width": "camera.width", "height": "camera.height",
}
"""The flat names of the command line (and of scripts) -> the config key they set. `sim`
(a name of wmnav_sim.env.SIM_PRESETS) replaces the simulator section's settings instead."""


def override(cfg: ExperimentConfig, **flat: Any) -> ExperimentConfig:
    """`cfg` with flat overrides applied (names of FLAT, and `sim`); None values are ignored.
    Raises ConfigError for an unknown name or a value the config cannot take."""
    nested: dict[str, Any] = {}
    for name, value in flat.items():
        if value is None:
            continue
        if name == "sim":
            if value not in SIM_PRESETS:
                raise ConfigError(f"simulator preset must be one of {', '.join(SIM_PRESETS)}, got {value!r}")
            preset = dataclasses.asdict(SIM_PRESETS[value])
            nested["simulator"] = {k: v for k, v in _plainish(preset).items() if k not in ("camera", "robot")}
            continue
        if name not in FLAT:
            raise ConfigError(f"unknown setting {name!r}; known: {', '.join([*FLAT, 'sim'])}")
        if name in ("episodes", "vlm_config") and value:
            value = str(Path(value).resolve())
        if name == "categories":
            value = list(dict.fromkeys(value))
        node = nested
        *parents, leaf = FLAT[name].split(".")
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = value
    merged = _merge(to_plain(cfg), nested)
    return from_plain(merged, "settings")


def _plainish(d: Any) -> Any:
    if isinstance(d, dict):
        return {k: _plainish(v) for k, v in d.items()}
    if isinstance(d, (list, tuple)):
        return [_plainish(v) for v in d]
    return NONE if d is None else d


def _merge(a: dict, b: dict) -> dict:
    out = dict(a)
    for k, v in b.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) and k != "overrides" \
            else v
    return out


def make_vlm(cfg: ExperimentConfig, seed: int = 0):
    """A fresh VLM backend of the config: the offline VLM (its noise seeded with `seed`)
    when the backend is offline without a settings file, else the backend factory's.
    Raises BackendConfigError (a UserError) for a bad settings file."""
    from wmnav_plan.vlm.backends.factory import build_vlm
    from wmnav_plan.vlm.offline import OfflineVLM

    v = cfg.vlm
    if v.backend == "offline" and not v.settings:
        return OfflineVLM(replace(v.offline, seed=seed))
    return build_vlm(v.backend, Path(v.settings) if v.settings else None)


def needs_vlm(cfg: ExperimentConfig) -> bool:
    """Whether the config's agent calls a VLM."""
    from wmnav_plan.policy.presets import needs_vlm as agent_needs_vlm

    return agent_needs_vlm(cfg.agent.name, cfg.agent.detector)


def make_agent(cfg: ExperimentConfig, vlm, seed: int = 0):
    """A fresh agent of the config (the WMNav agent with its preset and overrides)."""
    from wmnav_plan.policy.presets import build_agent

    return build_agent(cfg.agent.name, vlm, cfg.agent.preset, seed=seed, detector=cfg.agent.detector,
                       wmnav=wmnav_config(cfg) if cfg.agent.name == "wmnav" else None)
