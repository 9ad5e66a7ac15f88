"""`wmnav-plan run` outputs: every file present and readable, one CVM heatmap and one
annotated panorama per step, a video with one frame per step (read back with OpenCV)."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import cv2
import numpy as np
import pytest

from wmnav_plan.cli.main import main
from wmnav_plan.viz.heatmap import crop_known, map_picture
from wmnav_plan.viz.video import EpisodeVideo


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("run") / "r"
    assert main(["run", "--seed", "5", "--rooms", "4", "--goal", "toilet", "--size", "160x120", "--steps", "3",
                 "--out", str(out)]) == 0
    return out


def test_every_output_is_present_and_readable(run_dir):
    meta = json.loads((run_dir / "meta.json").read_text())
    steps = [json.loads(line) for line in (run_dir / "steps.jsonl").read_text().splitlines()]
    n = meta["metrics"]["steps"]
    assert n == len(steps) >= 1
    assert meta["robot"]["v_max"] > 0 and meta["robot"]["control_dt"] > 0
    assert tomllib.loads((run_dir / "config.toml").read_text())["episodes"]["max_steps"] == 3
    maps = np.load(run_dir / "maps.npz")
    assert {"true_path", "est_path", "occupancy_00", "cvm_00"} <= set(maps.files)
    assert maps["true_path"].shape[1] == 3 and len(maps["true_path"]) >= 2
    top = cv2.imread(str(run_dir / "topdown.png"))
    assert top is not None and top.shape[0] > 100
    for k in range(n):
        cvm = cv2.imread(str(run_dir / f"cvm_{k:02d}.png"))
        assert cvm is not None and cvm.shape[0] > 50
        pano = cv2.imread(str(run_dir / f"panorama_{k:02d}.jpg"))
        assert pano is not None
        if steps[k]["direction"] is not None:  # mosaic (960 x 2 tiles of 240) + the annotated chosen view
            assert pano.shape[1] == 960 and pano.shape[0] > 480
    assert not (run_dir / f"cvm_{n:02d}.png").exists()


def test_video_has_one_frame_per_step(run_dir):
    n = json.loads((run_dir / "meta.json").read_text())["metrics"]["steps"]
    cap = cv2.VideoCapture(str(run_dir / "episode.mp4"))
    assert cap.isOpened()
    frames = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(frame)
    cap.release()
    assert len(frames) == n
    assert frames[0].shape[1] == 960 and frames[0].std() > 10  # a picture, not a blank frame


def test_heatmap_colours_only_touched_cells():
    occ = np.full((40, 60), -1, np.int8)
    occ[10:30, 10:50] = 0
    occ[10, 10:50] = 1
    values = np.full(occ.shape, 10.0, np.float32)
    values[15:25, 20:30] = 2.0
    occ_c, origin, (val_c,) = crop_known(occ, (1.0, 2.0), 0.05, 2, values)
    assert occ_c.shape == (24, 44) and origin == pytest.approx((1.0 + 8 * 0.05, 2.0 + 8 * 0.05))
    pic = map_picture(occ_c, origin, 0.05, values=val_c, untouched=10.0, pose=(2.0, 3.0, 0.0))
    plain = map_picture(occ_c, origin, 0.05)
    assert pic.shape[1] > plain.shape[1]  # the colour bar
    diff = np.any(pic[:, :plain.shape[1]] != plain, axis=2)
    assert 0 < diff.mean() < 0.5  # the cold patch (and the robot) only


def test_video_writer_round_trip(tmp_path):
    path = tmp_path / "v.mp4"
    with EpisodeVideo(path, 321, 241, fps=4, repeat=2) as v:
        for k in range(3):
            v.add(np.full((100, 150, 3), 60 * k, np.uint8))
    assert v.frames == 6
    cap = cv2.VideoCapture(str(path))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 6
    ok, frame = cap.read()
    assert ok and frame.shape == (240, 320, 3)
