"""`fly --duration 60` (the built-in vehicle through MAVSDK, the synthetic camera), its
recording read back with the `mcap` library: the Foxglove channels under their
well-known schema names, the map fixes within 1 m of the truth, JPEG frames, a bounded
size, and `replay` still exact."""

from __future__ import annotations

import bisect
import json
import math
import subprocess
import sys
from dataclasses import fields

import numpy as np
import pymap3d
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from planner.registry import DEFAULT_PLANNER
from t3p_mission.recording import read_recording
from t3p_mission.replay import replay
from t3p_mission.simvehicle.vehicle import VehicleConfig
from tests.integration.conftest import REPO

pytestmark = pytest.mark.integration

#: The recording of a 60 s flight (about 70 s with the climb) stays under this: the t3p
#: channels at 20 Hz are about 4 MB, the Foxglove ones about 1.5 MB, frames at 1 Hz
#: about 2 MB.
MAX_BYTES = 12_000_000


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    rec = tmp_path_factory.mktemp("fly") / "fly60.mcap"
    run = subprocess.run([sys.executable, "-m", "t3p_mission", "fly", "--duration", "60",
                          "--record", str(rec), "--json", "--no-status"],
                         cwd=REPO, capture_output=True, text=True, timeout=240)
    assert run.returncode == 0, run.stderr[-3000:]
    return rec, json.loads(run.stdout)


def _decoded(path):
    factory, decoders, out, schemas = DecoderFactory(), {}, {}, {}
    with open(path, "rb") as f:
        for schema, ch, msg in make_reader(f).iter_messages():
            schemas[ch.topic] = schema.name
            if ch.message_encoding == "protobuf":
                if ch.id not in decoders:
                    decoders[ch.id] = factory.decoder_for("protobuf", schema)
                out.setdefault(ch.topic, []).append((msg.log_time, decoders[ch.id](msg.data)))
    return schemas, out


def test_a_60_s_flight_opens_in_foxglove(flight):
    path, summary = flight
    assert summary["state"] == "done" and summary["end_reason"] == "duration reached"
    schemas, msgs = _decoded(path)
    want = {"/map/uav": "foxglove.LocationFix", "/map/target": "foxglove.LocationFix",
            "/map/target_truth": "foxglove.LocationFix", "/tf": "foxglove.FrameTransforms",
            "/scene": "foxglove.SceneUpdate", "/scene/plan": "foxglove.SceneUpdate",
            "/scene/band": "foxglove.SceneUpdate", "/camera": "foxglove.CompressedImage",
            "/camera/annotations": "foxglove.ImageAnnotations", "/log": "foxglove.Log"}
    assert {t: schemas.get(t) for t in want} == want
    assert {"/control", "/view", "/telemetry", "/truth"} <= set(schemas)
    size = path.stat().st_size
    assert size < MAX_BYTES, size
    # frames: JPEG, the configured size, about 1 Hz; boxes on most of them
    import cv2
    frames = msgs["/camera"]
    assert 50 <= len(frames) <= 75
    for _, fr in frames:
        assert fr.format == "jpeg"
        img = cv2.imdecode(np.frombuffer(fr.data, np.uint8), cv2.IMREAD_COLOR)
        assert img is not None and img.shape == (480, 640, 3)
    boxes = [a for _, a in msgs["/camera/annotations"] if a.points]
    assert len(boxes) > 0.8 * len(frames)
    # times are the wall clock of the flight
    rec = read_recording(path)
    created = float(rec.metadata["created_unix_s"])
    assert abs(frames[0][0] / 1e9 - created) < 120


def test_the_map_is_within_a_metre_of_the_truth(flight):
    """The UAV's fixes against the vehicle's own local position, and the true target's
    fixes against the truth channel, both through the simulated vehicle's configured
    home (not the origin the recorder solved for)."""
    path, _ = flight
    _, msgs = _decoded(path)
    rec = read_recording(path)
    home = {f.name: f.default for f in fields(VehicleConfig)}
    h = (home["home_lat_deg"], home["home_lon_deg"], home["home_alt_amsl_m"])

    def local(fix):
        e, n, _ = pymap3d.geodetic2enu(fix.latitude, fix.longitude, fix.altitude, *h)
        return e, n

    tel = rec.channel("telemetry")
    tel_ns = [rec.epoch_ns + round(t * 1e9) for t, _ in tel]
    err_uav = []
    for ns, fix in msgs["/map/uav"]:
        i = bisect.bisect_left(tel_ns, ns)
        assert tel_ns[i] == ns                      # a fix is a telemetry sample's
        e, n = local(fix)
        err_uav.append(math.hypot(e - tel[i][1]["east_m"], n - tel[i][1]["north_m"]))
    # the truth message of each period, by its log_time (its own t_s is the time of
    # the simulated target's state, a few ms before the period's)
    with open(path, "rb") as f:
        truth = {m.log_time: json.loads(m.data)
                 for _, _, m in make_reader(f).iter_messages(topics=["/truth"])}
    err_tgt = []
    for ns, fix in msgs["/map/target_truth"]:
        e, n = local(fix)
        err_tgt.append(math.hypot(e - truth[ns]["east_m"], n - truth[ns]["north_m"]))
    assert len(err_uav) > 250 and len(err_tgt) > 250
    assert max(err_uav) < 1.0 and max(err_tgt) < 1.0, (max(err_uav), max(err_tgt))
    print(f"LocationFix error: UAV max {max(err_uav):.4f} m, true target max "
          f"{max(err_tgt):.4f} m")


def test_the_recording_still_replays_exactly(flight):
    path, _ = flight
    res = replay(read_recording(path))
    assert res.steps > 1000 and res.max_setpoint_diff == 0.0


def test_the_quick_start_flight_follows_the_walker_in_band(flight):
    """The quick start's 60 s flight (the default planner, the straight walk), judged
    from its recording: tracked the whole time without a loss, in the band by the truth,
    the nose (camera) on the target, setpoints at the control rate, every control step
    recorded, the return at the end. (The in-process flight with 10 Hz truth samples,
    tests/integration/test_mission_flight.py, flies it with --runslow.)"""
    path, s = flight
    assert s["end_reason"] == "duration reached"
    assert s["final_flight_mode"] == "RETURN_TO_LAUNCH" and s["finish_action"] == "return"
    tr = [(t["from"], t["to"], t["t_s"]) for t in s["transitions"]]
    assert ("track", "coast") not in [(a, b) for a, b, _ in tr], "target lost in a clean flight"
    t_track = next(t for a, b, t in tr if b == "track")
    t_end = next(t for a, b, t in tr if b == "finish")
    assert t_end - t_track >= 55.0, tr
    assert s["metrics_from"] == "truth" and s["metrics"]["rd_in_band_frac"] >= 0.99, s["metrics"]
    assert 19.0 < s["setpoint_rate_hz"] < 21.0
    rec = read_recording(path)
    assert len(rec.channel("control")) >= 0.95 * 60.0 * 20
    assert rec.control_settings["planner"] == DEFAULT_PLANNER == "side-vf"
    # by the recording's own truth: the range in band and the camera on the target
    truth = rec.channel("truth")
    tt = np.array([t for t, _ in truth])
    te = np.array([m["east_m"] for _, m in truth])
    tn = np.array([m["north_m"] for _, m in truth])
    assert math.hypot(te[-1] - te[0], tn[-1] - tn[0]) > 60.0      # the walker walked
    ranges, off = [], []
    for t, m in rec.channel("telemetry"):
        if not t_track + 1.0 <= t <= t_end:
            continue
        e, n = float(np.interp(t, tt, te)), float(np.interp(t, tt, tn))
        de, dn = e - m["east_m"], n - m["north_m"]
        ranges.append(math.hypot(de, dn))
        los = math.degrees(math.atan2(de, dn))
        off.append(abs((m["yaw_deg"] - los + 180.0) % 360.0 - 180.0))
    assert len(ranges) > 200
    frac = sum(15.0 <= r <= 45.0 for r in ranges) / len(ranges)
    assert frac >= 0.99, (frac, min(ranges), max(ranges))
    p90 = sorted(off)[int(0.9 * (len(off) - 1))]
    assert p90 < 15.0, f"camera off the target by {p90:.1f}° (p90)"
