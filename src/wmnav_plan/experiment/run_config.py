"""The resolved configuration of a run: what `wmnav-plan run` needs to run an episode again.
Saved as `config.toml` next to the run's outputs; `--config FILE` reads it back (command-line
flags given explicitly override it)."""

from __future__ import annotations

import tomllib
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import tomli_w

from wmnav_plan.errors import UserError
from wmnav_plan.policy.presets import AGENTS, DETECTORS, WMNAV_PRESETS, wmnav_config
from wmnav_plan.policy.stack import EXECUTORS
from wmnav_plan.vlm.backends.factory import BACKENDS as VLMS

SIM_CONFIGS = ("realistic", "odometry_only", "ideal")


class ConfigError(UserError):
    """A configuration that cannot be used; the message says which field and why."""


@dataclass
class RunConfig:
    house: str = ""
    """A house file (our JSON or ProcTHOR JSON) or a shipped house ("procthor:h0000"); "" = the
    generator with `house_seed`."""
    house_seed: int = 0
    """Generator seed of the built-in house."""
    rooms: int = 0
    """Rooms of the generated house (1-12); 0 = drawn from the seed."""
    goal: str = ""
    """Goal category; "" = drawn from the categories the house has (with `seed`)."""
    agent: str = "wmnav"
    """"wmnav", "vlmnav", "frontier" or "random"."""
    preset: str = "f"
    """WMNav preset (paper Table 2 rows a-f; f = WMNav)."""
    detector: str = "vlm"
    """Goal detector shared by every agent: "vlm" (the VLM's goal reading) or "semantic"
    (the simulator's perfect camera detector)."""
    vlm: str = "offline"
    """VLM backend: "offline", "openai" (OpenAI-compatible) or "gemini"."""
    vlm_config: str = ""
    """TOML file of the VLM backend's settings (docs/vlm_backends.md); "" = defaults. It names
    the environment variable of an API key, never the key."""
    executor: str = "optimising"
    """"optimising" (OMPL -> CasADi -> MPC) or "naive"."""
    sim: str = "realistic"
    """Simulator preset: "realistic" (noisy odometry + 1 Hz pose fixes), "odometry_only", "ideal"."""
    width: int = 640
    """Camera width, pixels."""
    height: int = 480
    """Camera height, pixels."""
    max_steps: int = 40
    """Decision steps."""
    seed: int = 0
    """Seed of the episode (sensor noise, goal choice, random agents)."""

    def validate(self) -> None:
        checks = [
            (self.agent in AGENTS, f"agent must be one of {', '.join(AGENTS)}, got {self.agent!r}"),
            (self.preset in WMNAV_PRESETS, f"preset must be one of {', '.join(WMNAV_PRESETS)}, got {self.preset!r}"),
            (self.detector in DETECTORS, f"detector must be one of {', '.join(DETECTORS)}, got {self.detector!r}"),
            (self.vlm in VLMS, f"vlm must be one of {', '.join(VLMS)}, got {self.vlm!r}"),
            (self.executor in EXECUTORS, f"executor must be one of {', '.join(EXECUTORS)}, got {self.executor!r}"),
            (self.sim in SIM_CONFIGS, f"sim must be one of {', '.join(SIM_CONFIGS)}, got {self.sim!r}"),
            (0 <= self.rooms <= 12, f"rooms must be 1-12 (0 = from the seed), got {self.rooms}"),
            (16 <= self.width <= 4096 and 16 <= self.height <= 4096, f"bad camera size {self.width}x{self.height}"),
            (self.max_steps >= 1, f"max_steps must be >= 1, got {self.max_steps}"),
        ]
        for ok, msg in checks:
            if not ok:
                raise ConfigError(msg)

    def to_toml(self) -> str:
        d: dict[str, Any] = {"run": asdict(self)}
        if self.agent == "wmnav":
            d["wmnav"] = _plain(asdict(wmnav_config(self.preset)))
        return tomli_w.dumps(d)

    def save(self, path: Path) -> None:
        path.write_text(self.to_toml())

    @classmethod
    def load(cls, path: Path) -> RunConfig:
        try:
            data = tomllib.loads(Path(path).read_text())
        except FileNotFoundError:
            raise ConfigError(f"{path}: no such file") from None
        except (OSError, UnicodeDecodeError) as e:
            raise ConfigError(f"{path}: cannot read ({e})") from None
        except tomllib.TOMLDecodeError as e:
            raise ConfigError(f"{path}: not valid TOML ({e})") from None
        run = data.get("run", {})
        if not isinstance(run, dict):
            raise ConfigError(f"{path}: [run] must be a table")
        known = {f.name: f for f in fields(cls)}
        unknown = sorted(set(run) - set(known))
        if unknown:
            raise ConfigError(f"{path}: unknown [run] keys {', '.join(unknown)}")
        cfg = cls()
        for k, v in run.items():
            want = type(getattr(cfg, k))
            if not isinstance(v, want) or isinstance(v, bool) != (want is bool):
                raise ConfigError(f"{path}: [run] {k} must be a {want.__name__}, got {v!r}")
            setattr(cfg, k, v)
        cfg.validate()
        return cfg


def _plain(d: Any) -> Any:
    """TOML has no null: drop None values (recursively); tuples become lists."""
    if isinstance(d, dict):
        return {k: _plain(v) for k, v in d.items() if v is not None}
    if isinstance(d, (list, tuple)):
        return [_plain(v) for v in d]
    return d
