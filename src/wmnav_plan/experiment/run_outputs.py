"""What a run writes while it goes and at its end (see cli.run_cmd for the file list):
per step a panorama_NN.jpg (the scored mosaic over the annotated chosen-direction image),
a cvm_NN.png heatmap (agents with a CVM) and a frame of episode.mp4.

The step's record line and the copies of what changes later (maps, CVM, path) are taken on
the decision path; drawing and encoding the pictures and the video frame run on one
background thread, in step order, so the robot does not wait for them. `finish` waits for
them and raises what any of them raised."""

from __future__ import annotations

import json
import math
import platform
from concurrent.futures import Future, ThreadPoolExecutor
from importlib import metadata
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np

from wmnav_plan.interfaces import Panorama
from wmnav_plan.policy.records import StepRecord
from wmnav_plan.policy.stack import NavStack
from wmnav_plan.viz.heatmap import crop_known, map_picture, save_picture
from wmnav_plan.policy.markers import draw_markers
from wmnav_plan.viz.mosaic import panorama_mosaic
from wmnav_plan.viz.video import EpisodeVideo, caption, fit


def versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for pkg in ("wmnav-plan", "numpy", "pybullet", "casadi", "ompl", "filterpy", "opencv-python-headless"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


class RunRecorder:
    def __init__(self, out: Path, agent, meter=None) -> None:
        """`meter`: the VLM's UsageMeter (vlm.backends.factory.usage_meter), told where each
        step ends, or None."""
        self.out = out
        self.agent = agent
        self.meter = meter
        self.stack: NavStack | None = None
        self.pano: Panorama | None = None
        self.steps = (out / "steps.jsonl").open("w")
        self.maps: dict[str, np.ndarray] = {}
        self.travelled = 0.0
        self.video: EpisodeVideo | None = None
        self._pictures = ThreadPoolExecutor(max_workers=1, thread_name_prefix="run-pictures")
        self._pending: list[Future] = []

    def attach(self, stack: NavStack) -> None:
        self.stack = stack
        stack.on_observe = self._observed

    def _observed(self, pano: Panorama) -> None:
        self.pano = pano

    def on_step(self, rec: StepRecord) -> None:
        k = rec.step
        self.steps.write(json.dumps(rec.to_dict(), default=_json_default) + "\n")
        self.steps.flush()
        assert self.stack is not None
        snap = self.stack.occupancy.snapshot()
        self.maps[f"occupancy_{k:02d}"] = snap.state
        self.maps[f"explored_{k:02d}"] = snap.explored
        self.maps[f"occupancy_origin_{k:02d}"] = np.array(snap.origin)
        self.maps["occupancy_resolution"] = np.array(snap.resolution)
        cvm = getattr(self.agent, "cvm", None)
        values = None
        if cvm is not None:
            values = self.maps[f"cvm_{k:02d}"] = _crop_cvm(cvm, snap)
        path = np.array([e[1:3] for r in self.stack.reports for e in r.executed]).reshape(-1, 2)
        untouched = cvm.config.initial_value if cvm is not None else None
        self._pending = [f for f in self._pending if not f.done() or f.exception() is not None]
        self._pending.append(self._pictures.submit(self._pictures_of_step, rec, self.pano, snap, values, path,
                                                   untouched))
        if rec.execution:
            self.travelled += rec.execution["path_length_m"]
        calls = sum(1 for _ in rec.vlm_calls)
        what = "stop" if rec.stop else (f"move r={rec.action[0]:.2f} m th={math.degrees(rec.action[1]):.0f} deg"
                                         if rec.action else "")
        print(f"step {k + 1:2d} [{rec.stage}] subtask: {rec.subtask or '-'} | {what} | "
              f"travelled {self.travelled:.1f} m | VLM calls {calls}", flush=True)
        if self.meter is not None:
            self.meter.end_step(k)

    def _pictures_of_step(self, rec: StepRecord, pano: Panorama | None, snap, values, path, untouched) -> None:
        """panorama_NN.jpg, cvm_NN.png and the video frame of one step (background thread)."""
        k = rec.step
        mosaic = chosen = None
        if pano is not None:
            mosaic = panorama_mosaic(pano, scores=rec.scores)
            chosen = annotated_choice(pano, rec)
            pano_img = mosaic if chosen is None else np.vstack([mosaic, fit(chosen, mosaic.shape[1], 360)])
            save_picture(self.out / f"panorama_{k:02d}.jpg", pano_img)
        occ, origin, crop = crop_known(snap.state, snap.origin, snap.resolution, 10,
                                       *([values] if values is not None else []))
        pic = map_picture(occ, origin, snap.resolution, values=crop[0] if crop else None, path=path, pose=rec.pose_est,
                          title=f"step {k + 1}" + (" CVM" if values is not None else ""), untouched=untouched)
        if values is not None:
            save_picture(self.out / f"cvm_{k:02d}.png", pic)
        self._frame(rec, mosaic, chosen, pic)

    def wait(self) -> None:
        """Wait for the pictures of every step so far; raises what drawing one raised."""
        pending, self._pending = self._pending, []
        for f in pending:
            f.result()

    def _frame(self, rec: StepRecord, mosaic, chosen, pic) -> None:
        """One frame of episode.mp4: the chosen view and the map over the scored mosaic."""
        w = 960
        top = fit(np.hstack([fit(chosen, 480, 360) if chosen is not None else np.full((360, 480, 3), 255, np.uint8),
                             fit(pic, 480, 360)]), w, 360)
        parts = [top] + ([fit(mosaic, w, round(w * mosaic.shape[0] / mosaic.shape[1]))] if mosaic is not None else [])
        frame = caption(np.vstack(parts), f"step {rec.step + 1} [{rec.stage}] {rec.subtask or ''}"
                        + (" - STOP" if rec.stop else ""))
        if self.video is None:
            self.video = EpisodeVideo(self.out / "episode.mp4", frame.shape[1], frame.shape[0], fps=2.0)
        self.video.add(frame)

    def finish(self, cfg, result) -> None:
        from wmnav_sim.house.topdown import save_topdown

        self.steps.close()
        try:
            self.wait()
        finally:
            self._pictures.shutdown(wait=True)
        if self.video is not None:
            self.video.close()
        house = result.spec.house
        meta = {
            "episode": {"episode_id": result.spec.episode_id, "scene_id": result.spec.scene_id,
                        "house": house.id if house is not None else None, "object_category": result.spec.goal_category,
                        "start": list(result.spec.start)},
            "metrics": result.metrics,
            "success_rule": "Habitat: stop called and distance_to_goal <= 0.1 m to the view points "
                            "(navigable cells within 1.0 m of a goal object); success_lenient: WMNav's "
                            "rule, within range at the end, stopped or not",
            "versions": versions(),
            "robot": {"v_max": result.stack.robot.spec.v_max, "omega_max": result.stack.robot.spec.omega_max,
                      "control_dt": result.stack.robot.spec.control_dt},
        }
        (self.out / "meta.json").write_text(json.dumps(meta, indent=1, default=_json_default))
        planned = [p for r in result.stack.reports for p in getattr(r, "planned_paths", [])]
        self.maps["true_path"] = result.true_path
        self.maps["est_path"] = result.est_path
        for i, p in enumerate(planned):
            self.maps[f"planned_{i:03d}"] = p
        np.savez_compressed(self.out / "maps.npz", **self.maps)
        if house is None:  # a real base: no house to draw on
            return
        paths = [(p, (120, 120, 255)) for p in planned]
        paths += [(result.est_path[:, :2], (255, 160, 0)), (result.true_path[:, :2], (220, 30, 30))]
        points = []
        for o in house.objects_of(result.spec.goal_category):
            points.append(((o.center[0], o.center[1]), (200, 0, 200), "goal"))
        for rec in result.trace.records:
            if rec.goal_point is not None:
                points.append((rec.goal_point, (0, 0, 0), "located"))
                break
        save_topdown(house, self.out / "topdown.png", paths=paths, points=points, start=tuple(result.spec.start))


def annotated_choice(pano: Panorama, rec: StepRecord) -> np.ndarray | None:
    """The chosen direction's view with the step's numbered action markers (as the VLM saw
    them), the chosen marker ringed in green, and a caption; None without a direction."""
    if rec.direction is None or not 0 <= rec.direction < len(pano.views):
        return None
    view = pano.views[rec.direction]
    cands = [SimpleNamespace(**c) for c in rec.candidates if np.isfinite([c.get("u", np.nan), c.get("v", np.nan)]).all()]
    img, markers = draw_markers(view.rgb, cands) if cands else (view.rgb.copy(), ())
    img = np.ascontiguousarray(img)
    for m in markers:
        if m.number == rec.choice:
            r = max(10, int(0.06 * min(img.shape[:2])))
            cv2.circle(img, (int(round(m.u)), int(round(m.v))), r, (0, 200, 0), 3, cv2.LINE_AA)
    if img.shape[1] < 480:  # big enough for a legible caption
        img = cv2.resize(img, (480, round(480 * img.shape[0] / img.shape[1])), interpolation=cv2.INTER_LINEAR)
    heading = round(math.degrees(view.yaw_offset)) % 360
    what = {None: "no choice", -1: "fallback move", 0: "turn around / none"}.get(rec.choice, f"marker {rec.choice}")
    return caption(img, f"direction {heading} deg, {rec.stage}: {what}")


def _crop_cvm(cvm, snap) -> np.ndarray:
    """The CVM over the occupancy map's extent (float16), to keep maps.npz small."""
    h, w = snap.state.shape
    i0, j0 = cvm.to_cell(snap.origin[0], snap.origin[1])
    n = cvm.shape[0]
    out = np.full((h, w), np.nan, dtype=np.float16)
    ii0, jj0 = max(i0, 0), max(j0, 0)
    ii1, jj1 = min(i0 + h, n), min(j0 + w, n)
    if ii1 > ii0 and jj1 > jj0 and abs(cvm.resolution - snap.resolution) < 1e-9:
        out[ii0 - i0:ii1 - i0, jj0 - j0:jj1 - j0] = cvm.array[ii0:ii1, jj0:jj1]
    return out


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.bool_):
        return bool(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
