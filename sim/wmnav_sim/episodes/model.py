"""ObjectNav episodes and goals, in our world frame.

Frame: world x-y horizontal, z up, metres; yaw in radians CCW from +x (as in
`wmnav_sim.house.model`). The Habitat frame appears only in the json.gz files
(`habitat_format`, `frames`); everything in memory is in the world frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from wmnav_plan.errors import UserError


class EpisodeError(UserError):
    """Bad episode input or a malformed episodes file; the message names what is wrong."""


@dataclass(frozen=True)
class ViewPoint:
    """A navigable place from which a goal instance counts as reached and seen."""

    x: float
    """World x of the robot centre, metres."""
    y: float
    """World y of the robot centre, metres."""
    yaw: float
    """Heading facing the object's centre, radians CCW from +x."""
    iou: float
    """Fraction (0-1] of sample points on the object's footprint outline in clear 2-D line
    of sight from here (the far side of a box is self-occluded, so this is at most ~0.5)."""


@dataclass(frozen=True)
class Goal:
    """One goal object instance."""

    object_id: str
    """House object id (`HouseObject.id`)."""
    object_category: str
    """One of `GOAL_CATEGORIES`."""
    object_name: str
    """Human-readable name: the source type (e.g. ProcTHOR's "ArmChair") or the id."""
    position: tuple[float, float, float]
    """Centre of the object's bounding box, world metres (z up)."""
    view_points: tuple[ViewPoint, ...]
    """Subsampled view points (the full goal region is recomputed by `measures`)."""


@dataclass(frozen=True)
class Episode:
    episode_id: str
    """Unique within the dataset."""
    scene_id: str
    """House reference: a house file path relative to the dataset file, or "gen:<seed>"."""
    start: tuple[float, float, float]
    """Start pose (x, y, yaw): world metres, radians CCW from +x. On the floor (z = 0)."""
    object_category: str
    """Goal category, one of `GOAL_CATEGORIES`."""
    geodesic_distance: float
    """Ground-truth geodesic from the start to the nearest goal view region, metres."""
    euclidean_distance: float
    """Straight-line distance from the start to the nearest goal view-region cell, metres."""
    closest_goal_object_id: str
    """Object id of the instance with the smallest geodesic from the start."""


def goals_key(scene_id: str, category: str) -> str:
    """Key of `goals_by_category`: f"{scene_id}_{category}".

    Habitat keys by the scene file's base name; we key by the whole scene_id, which is
    unique within a dataset, so two house files with the same name in different folders
    cannot collide."""
    return f"{scene_id}_{category}"


@dataclass
class Dataset:
    episodes: list[Episode]
    """In file order."""
    goals: dict[str, tuple[Goal, ...]]
    """Goal instances keyed by `goals_key(scene_id, category)`."""
    meta: dict[str, Any] = field(default_factory=dict)
    """Generator arguments and grid settings (written under the file's "wmnav" key)."""
    skipped: dict[str, str] = field(default_factory=dict)
    """scene_id -> why the house produced no episodes."""
    notes: list[str] = field(default_factory=list)
    """Other warnings from generation (e.g. an episode slot that found no valid start)."""

    def goals_for(self, episode: Episode) -> tuple[Goal, ...]:
        """The goal instances of an episode; raises EpisodeError if the dataset has none."""
        key = goals_key(episode.scene_id, episode.object_category)
        try:
            return self.goals[key]
        except KeyError:
            raise EpisodeError(f"episode {episode.episode_id}: no goals under {key!r}") from None

    def scene_ids(self) -> list[str]:
        """Distinct scene ids in episode order."""
        return list(dict.fromkeys(e.scene_id for e in self.episodes))
