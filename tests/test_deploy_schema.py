"""The deployment link's message schema and the base watchdog's rules (no sockets)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from wmnav_plan.deploy import schema
from wmnav_plan.deploy.schema import SchemaError, VersionMismatch, decode, encode
from wmnav_plan.deploy.watchdog import Watchdog, WatchdogConfig
from wmnav_plan.interfaces import CameraSpec, CameraView, Panorama, SemanticLabel


def _cmd(**over):
    f = {"session": "s1", "seq": 1, "base_t": 1.0, "v": 0.2, "omega": 0.0}
    f.update(over)
    return encode("cmd", f)


def test_round_trip_with_buffers():
    rgb = np.random.default_rng(0).integers(0, 255, (6, 8, 3), dtype=np.uint8)
    depth = np.linspace(0.5, 5.0, 48, dtype=np.float32).reshape(6, 8)
    frames = encode("view", {"req": 3, "yaw_offset": 0.5, "stamp": 2.0, "labels": {}}, {"rgb": rgb, "depth": depth})
    assert json.loads(frames[0])["buffers"][0] == {"name": "rgb", "dtype": "uint8", "shape": [6, 8, 3]}
    msg = decode(frames)
    assert msg.type == "view" and msg["req"] == 3
    np.testing.assert_array_equal(msg.buffers["rgb"], rgb)
    np.testing.assert_array_equal(msg.buffers["depth"], depth)


def test_panorama_round_trip():
    spec = CameraSpec(width=8, height=6)
    views = tuple(CameraView(np.full((6, 8, 3), i, np.uint8), np.full((6, 8), 1.0 + i, np.float32), 0.1 * i, spec,
                             np.full((6, 8), 7, np.int32), {7: SemanticLabel("object", "bed", "bed_1", "bedroom")})
                  for i in range(6))
    msg = decode(schema.panorama_message(9, Panorama(views, 4.5)))
    pano = schema.panorama_from(msg, spec, 6)
    assert pano.stamp == 4.5 and len(pano.views) == 6
    assert pano.views[3].yaw_offset == pytest.approx(0.3) and pano.views[3].labels[7].category == "bed"
    np.testing.assert_array_equal(pano.views[5].depth, views[5].depth)
    with pytest.raises(SchemaError, match="images must be"):
        schema.panorama_from(msg, CameraSpec(width=16, height=12), 6)


def test_version_mismatch_is_checked_first():
    with pytest.raises(VersionMismatch) as e:
        decode(encode("cmd", {"session": "s"}, version=1))  # missing fields too: the version wins
    assert e.value.theirs == 1 and "version 1, this side speaks 2" in str(e.value)


@pytest.mark.parametrize("frames, why", [
    ([], "empty"),
    ([b"\xff\xfe"], "not JSON"),
    ([b"[1, 2]"], "not a JSON object"),
    ([b'{"schema": "other", "version": %d, "type": "cmd"}' % schema.SCHEMA_VERSION], "not a wmnav-deploy"),
    ([b'{"schema": "wmnav-deploy", "version": %d, "type": "launch"}' % schema.SCHEMA_VERSION],
     "unknown message type"),
    ([_cmd()[0].replace(b'"v":0.2', b'"v":NaN')], "non-finite"),
    ([_cmd()[0].replace(b'"v":0.2', b'"v":"fast"')], "'v' must be a number"),
    ([_cmd()[0].replace(b'"seq":1', b'"seq":true')], "'seq' must be a int"),
    ([_cmd()[0].replace(b'"session":"s1",', b'')], "missing field 'session'"),
    (_cmd() + [b"extra"], "buffer frames"),
])
def test_malformed_messages_are_rejected(frames, why):
    with pytest.raises(SchemaError, match=why):
        decode(frames)


def test_buffer_descriptions_are_checked():
    good = encode("view", {"req": 1, "yaw_offset": 0.0, "stamp": 0.0, "labels": {}}, {"rgb": np.zeros((2, 2, 3), np.uint8)})
    h = json.loads(good[0])
    for spec, why in [({"name": "rgb", "dtype": "object", "shape": [2, 2, 3]}, "dtype"),
                      ({"name": "rgb", "dtype": "uint8", "shape": [2, 2, 4]}, "holds 12 bytes"),
                      ({"name": "rgb", "dtype": "uint8", "shape": [-1]}, "bad shape")]:
        h["buffers"] = [spec]
        with pytest.raises(SchemaError, match=why):
            decode([json.dumps(h).encode(), good[1]])


def test_state_fix_and_truth_are_checked():
    f = {"base_session": "b", "seq": 1, "t": 0.0, "odom": [0, 0, 0], "odom_seq": 1, "odom_t": 0.0, "v": 0.0,
         "omega": 0.0, "fix": {"seq": 1, "t": 0.0, "pose": [1, 2, 0.1], "odom": [0, 0, 0], "std_xy": 0.05,
                               "std_yaw": 0.05}, "contacts": 0,
         "estopped": False, "brain": "none", "watchdog": {}}
    assert schema.fix_from_dict(decode(encode("state", f))["fix"]).pose.y == 2
    fix = f["fix"]
    for bad in ({"fix": {**fix, "pose": [1, 2]}}, {"odom": [0, 0]}, {"truth": [0, "x", 0]},
                {"fix": {**fix, "std_xy": 0.0}}, {"fix": {k: v for k, v in fix.items() if k != "odom"}},
                {"fix": {**fix, "odom": [0, 0, "x"]}}, {"fix": {k: v for k, v in fix.items() if k != "t"}}):
        with pytest.raises(SchemaError):
            decode(encode("state", {**f, **bad}))


# -- watchdog -------------------------------------------------------------------------------
def _wd() -> Watchdog:
    wd = Watchdog(WatchdogConfig(command_timeout_s=0.15, heartbeat_timeout_s=0.6, stale_command_s=1.0))
    wd.hello("s1", now=0.0)
    return wd


def test_watchdog_command_timeout_stops_and_counts():
    wd = _wd()
    assert wd.command("s1", 1, 0.0, 0.3, 0.1, now=0.0, base_now=0.0) == ""
    assert wd.update(0.1) == (0.3, 0.1)
    assert wd.update(0.2) == (0.0, 0.0)
    assert wd.events["command_timeout"] == 1 and wd.log[-1].moving
    wd.stopped_at(0.21)
    assert wd.log[-1].latency_s == pytest.approx(0.01)
    assert wd.update(0.3) == (0.0, 0.0) and wd.events["command_timeout"] == 1  # counted once


def test_watchdog_rejects_replayed_stale_foreign_and_unknown():
    wd = _wd()
    assert wd.command("s1", 5, 1.0, 0.1, 0.0, now=1.0, base_now=1.0) == ""
    assert wd.command("s1", 5, 1.0, 0.1, 0.0, now=1.01, base_now=1.01) == "replayed"
    assert wd.command("s1", 3, 1.0, 0.1, 0.0, now=1.01, base_now=1.01) == "replayed"
    assert wd.command("s1", 6, 0.5, 0.1, 0.0, now=1.6, base_now=1.6) == "stale"
    assert wd.command("s1", 7, 9.0, 0.1, 0.0, now=1.6, base_now=1.6) == "stale"  # from the future
    assert wd.command("intruder", 100, 1.6, 0.5, 0.0, now=1.6, base_now=1.6) == "foreign"
    assert Watchdog().command("s1", 1, 0.0, 0.1, 0.0, now=0.0, base_now=0.0) == "no_brain"
    assert wd.rejected["replayed"] == 2 and wd.rejected["stale"] == 2 and wd.rejected["foreign"] == 1


def test_watchdog_heartbeat_loss_refuses_motion_until_it_resumes():
    wd = _wd()
    wd.heartbeat("s1", 0.5)
    wd.command("s1", 1, 1.0, 0.2, 0.0, now=1.0, base_now=1.0)
    wd.update(1.2)
    assert wd.events["heartbeat_lost"] == 1 and wd.brain_state == "lost"
    assert wd.command("s1", 2, 1.2, 0.2, 0.0, now=1.2, base_now=1.2) == "no_brain"
    wd.heartbeat("s1", 1.3)
    assert wd.command("s1", 3, 1.3, 0.2, 0.0, now=1.3, base_now=1.3) == ""


def test_watchdog_estop_holds_until_reset_and_malformed_stops():
    wd = _wd()
    wd.command("s1", 1, 0.0, 0.4, 0.0, now=0.0, base_now=0.0)
    wd.estop(0.05)
    assert wd.update(0.06) == (0.0, 0.0) and wd.estopped
    assert wd.command("s1", 2, 0.06, 0.4, 0.0, now=0.06, base_now=0.06) == "estopped"
    wd.reset_estop()
    assert wd.command("s1", 3, 0.07, 0.4, 0.0, now=0.07, base_now=0.07) == ""
    wd.malformed(0.08)
    assert wd.update(0.09) == (0.0, 0.0)
    assert wd.events["estop"] == 1 and wd.events["malformed"] == 1 and wd.rejected["malformed"] == 1
    assert math.isclose(wd.summary()["stops"][0]["t"], 0.05)
