"""The 2x3 panorama mosaic (PredictVLM's image): the six views in heading order, each
labelled with its angle, optionally with a score under the label; and its semantic twin
(the label ids tiled with the same geometry)."""

from __future__ import annotations

import math

import cv2
import numpy as np

from wmnav_plan.interfaces import Panorama
from wmnav_plan.vocabulary import MOSAIC_SHAPE


def _tile_size(pano: Panorama, width: int) -> tuple[int, int]:
    """(tile height, tile width) in pixels of a mosaic `width` pixels wide."""
    rows, cols = MOSAIC_SHAPE
    if len(pano.views) != rows * cols:
        raise ValueError(f"a panorama mosaic needs {rows * cols} views, got {len(pano.views)}")
    tw = width // cols
    h0, w0 = pano.views[0].rgb.shape[:2]
    return int(round(tw * h0 / w0)), tw


def _tiled(tiles: list[np.ndarray]) -> np.ndarray:
    cols = MOSAIC_SHAPE[1]
    return np.vstack([np.hstack(tiles[r * cols:(r + 1) * cols]) for r in range(MOSAIC_SHAPE[0])])


def panorama_mosaic(pano: Panorama, scores: list[float] | None = None, width: int = 960) -> np.ndarray:
    """uint8 RGB mosaic of the six views (2 rows x 3 columns, row-major in heading order),
    `width` pixels wide, each tile labelled with its heading in degrees (and a score)."""
    th, tw = _tile_size(pano, width)
    tiles = []
    for k, view in enumerate(pano.views):
        tile = cv2.resize(view.rgb, (tw, th), interpolation=cv2.INTER_AREA).copy()
        label = f"{round(math.degrees(view.yaw_offset)) % 360}"
        if scores is not None:
            label += f"  score {scores[k]:g}"
        scale = max(0.5, tw / 400)
        (lw, lh), base = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, scale, 2)
        cv2.rectangle(tile, (0, 0), (lw + 12, lh + base + 10), (255, 255, 255), -1)
        cv2.putText(tile, label, (6, lh + 5), cv2.FONT_HERSHEY_SIMPLEX, scale, (200, 0, 0), 2, cv2.LINE_AA)
        cv2.rectangle(tile, (0, 0), (tw - 1, th - 1), (255, 255, 255), 2)
        tiles.append(tile)
    return _tiled(tiles)


def semantic_mosaic(pano: Panorama, width: int = 960) -> np.ndarray:
    """int32 label-id mosaic of the six views' semantic images with exactly the geometry of
    `panorama_mosaic(pano, width=width)` (2 x 3 tiles of width // 3 columns, row-major in
    heading order), resampled nearest-neighbour at pixel centres (ids are never blended).
    Raises ValueError when a view has no semantic image."""
    th, tw = _tile_size(pano, width)
    tiles = []
    for k, view in enumerate(pano.views):
        if view.semantic is None:
            raise ValueError(f"view {k} has no semantic image")
        sem = np.asarray(view.semantic)
        h, w = sem.shape[:2]
        rows = np.minimum(((np.arange(th) + 0.5) * h / th).astype(int), h - 1)
        cols = np.minimum(((np.arange(tw) + 0.5) * w / tw).astype(int), w - 1)
        tiles.append(sem[rows[:, None], cols[None, :]].astype(np.int32))
    return _tiled(tiles)
