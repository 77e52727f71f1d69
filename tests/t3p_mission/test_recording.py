"""The recorder and reader: exact round trips, crash cuts, foreign and corrupt files."""

from __future__ import annotations

import math
import os
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.writer import Writer

from planner.api import Measurement
from planner.models import FIXEDWING, TargetState, UavState
from t3p_mission.cli import main
from planner.control import core_from_settings, core_settings
from t3p_mission.recording import Recorder, RecordingError, read_recording
from t3p_mission.recording.codec import decode, encode
from t3p_mission.simrun import record_simulation

REPO = Path(__file__).resolve().parents[2]


def bits(x: float) -> bytes:
    return struct.pack("<d", x)


@given(st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True))
def test_every_float_round_trips_bit_exactly(x):
    y = decode(encode({"v": x, "l": [x, (x,)]}))
    for v in (y["v"], y["l"][0], y["l"][1][0]):
        if math.isnan(x):
            assert v is None          # format 3: NaN is null (the reader restores it)
        else:
            assert bits(v) == bits(x), (x, v)


def test_old_nan_strings_still_read_as_nan():
    assert math.isnan(decode(b'{"v":"nan"}')["v"])
    assert decode(b'{"v":"inf","w":"-inf"}') == {"v": math.inf, "w": -math.inf}


@given(st.floats(allow_nan=False), st.floats(allow_nan=False), st.floats(-4, 4),
       st.floats(0, 30))
@settings(max_examples=50)
def test_dataclasses_round_trip(e, n, h, v):
    from t3p_mission.recording.reader import _LAYOUTS, _layout_problem
    u = UavState(1.5, e, n, h, v)
    d = decode(encode(u))
    assert d["up_m"] is None                      # NaN written as null ...
    assert _layout_problem(_LAYOUTS["control"]["uav"], d) == ""
    assert UavState(**d) == u                     # ... and read back as NaN


@pytest.fixture(scope="module")
def short_rec(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("rec") / "loop.mcap"
    record_simulation(path, profile="fixedwing", planner="ctppa", scenario="turn", duration_s=40.0)
    return path


def test_recording_has_every_channel_and_the_metadata(short_rec):
    rec = read_recording(short_rec)
    assert not rec.truncated
    assert rec.metadata["app"] == "t3p" and rec.metadata["format_version"] == "3"
    counts = rec.counts()
    n = counts["control"]
    assert n == int(round(40.0 / 0.05)) + 1
    for ch in ("measurement", "estimate", "planner", "setpoint", "truth", "telemetry",
               "view"):
        assert counts[ch] == n, (ch, counts)
    assert "detection" not in counts      # a pure simulation has no camera
    assert counts["config"] == counts["control_settings"] == 1
    assert [m["new"] for _, m in rec.channel("state")] == ["ACQUIRE", "TRACK", "DONE"]
    # times are increasing and carried exactly
    ts = [t for t, _ in rec.channel("control")]
    assert ts == sorted(ts) and ts[1] == 0.05
    # the planner channel carries the geometry the report draws
    planner = [m for _, m in rec.channel("planner")]
    assert any(m["circle"] is not None for m in planner)
    assert all("radius_m" in m["circle"] for m in planner if m["circle"])


def test_channels_have_json_schemas(short_rec):
    from mcap.reader import make_reader
    with open(short_rec, "rb") as f:
        r = make_reader(f)
        summary = r.get_summary()
    enc = {ch.topic: (summary.schemas[ch.schema_id].encoding, ch.message_encoding)
           for ch in summary.channels.values()}
    t3p = {t for t, e in enc.items() if e == ("jsonschema", "json")}
    fox = {t for t, e in enc.items() if e == ("protobuf", "protobuf")}
    assert t3p | fox == set(enc)
    assert {"/control", "/measurement", "/estimate", "/planner", "/setpoint", "/view"} <= t3p
    assert {"/map/uav", "/scene", "/tf"} <= fox
    # a third-party reader decodes every t3p message as JSON
    import json
    with open(short_rec, "rb") as f:
        for _, ch, msg in make_reader(f).iter_messages():
            if ch.message_encoding == "json":
                json.loads(msg.data)   # strict JSON: no NaN literals


def test_every_message_validates_against_its_channel_schema(tmp_path):
    """What Foxglove and PlotJuggler are told about the fields is what is written."""
    import json

    from mcap.reader import make_reader
    jsonschema = pytest.importorskip("jsonschema")     # not a dependency of t3p itself
    path = tmp_path / "v.mcap"
    record_simulation(path, profile="multicopter", planner="ctppa", scenario="u-turn",
                duration_s=60.0)
    frames = tmp_path / "frames.mcap"
    with Recorder(frames, frame_rate_hz=1.0) as rec:
        rec.record_frame(0.0, np.zeros((16, 16, 3), np.uint8))
        from vision.types import Detection
        rec.record_detection(0.0, Detection.from_box(0.0, (10.0, 20.0, 30.0, 40.0), 0.9, "x"))
    seen = set()
    for p in (path, frames):
        with open(p, "rb") as f:
            for schema, ch, msg in make_reader(f).iter_messages():
                if ch.message_encoding == "protobuf":      # test_recording_foxglove.py
                    continue
                assert schema.encoding == "jsonschema" and ch.message_encoding == "json"
                validator = jsonschema.Draft202012Validator(json.loads(schema.data))
                errors = list(validator.iter_errors(json.loads(msg.data)))
                assert not errors, (ch.topic, errors[0].message, list(errors[0].path))
                seen.add(ch.topic)
    assert {"/control", "/planner", "/telemetry", "/detection", "/truth", "/state",
            "/view"} <= seen


def test_recorded_inputs_are_bit_exact(tmp_path):
    """What record_control writes reads back as the very same floats."""
    s = core_settings(FIXEDWING, "lgvf")
    core = core_from_settings(s)
    path = tmp_path / "x.mcap"
    rng = np.random.default_rng(3)
    inputs = []
    with Recorder(path, metadata={"command": "test"}) as rec:
        rec.record_control_settings(s)
        for k in range(50):
            t = 0.05 * k + 1e-13 * k
            uav = UavState(t, *(rng.standard_normal(2) * 1e3), float(rng.uniform(-3, 3)), 18.0)
            m = Measurement(t, float(rng.uniform(100, 600)), float(rng.uniform(-3, 3)),
                            4.0, 1e-4) if k % 3 else Measurement.missing(t, "gone")
            out = core.step(t, uav, m)
            rec.record_control(t, uav, m, out)
            inputs.append((uav, m, out))
    got = read_recording(path).channel("control")
    for (uav, m, out), (_, msg) in zip(inputs, got, strict=True):
        assert UavState(**msg["uav"]) == uav
        back = msg["measurement"]
        for f in ("t_s", "range_m", "bearing_rad"):
            a, b = getattr(m, f), back[f]
            assert (math.isnan(a) and math.isnan(b)) or bits(a) == bits(b)
        assert bits(msg["output"]["setpoint"]["vel_north_m_s"]) == \
            bits(out.setpoint.vel_north_m_s)


def test_close_is_idempotent_and_later_records_are_ignored(tmp_path):
    rec = Recorder(tmp_path / "a.mcap")
    rec.record_event(0.0, "x", "y")
    rec.close()
    rec.close()
    rec.record_event(1.0, "late", "dropped")
    r = read_recording(tmp_path / "a.mcap")
    assert len(r.channel("event")) == 1 and not r.truncated


def test_frames_are_rate_limited_jpeg(tmp_path):
    import cv2

    from t3p_mission.recording.foxglove import decode
    img = np.zeros((48, 64, 3), np.uint8)
    img[10:30, 20:40] = (0, 0, 255)
    with Recorder(tmp_path / "f.mcap", frame_rate_hz=2.0) as rec:
        for k in range(20):                    # 2 s at 10 Hz -> 4 frames at 2 Hz
            rec.record_frame(0.1 * k, img)
    r = read_recording(tmp_path / "f.mcap")
    frames = r.raw["camera"]
    assert [round(t, 3) for t, _ in frames] == [0.0, 0.5, 1.0, 1.5]
    msg = decode(r.schemas["camera"], frames[0][1])
    assert msg.format == "jpeg" and msg.frame_id == "camera"
    jpg = bytes(msg.data)
    dec = cv2.imdecode(np.frombuffer(jpg, np.uint8), cv2.IMREAD_COLOR)
    assert dec.shape == img.shape and dec[20, 30, 2] > 200 and dec[5, 5].max() < 30


@pytest.mark.parametrize("bad", [np.zeros((0, 0, 3), np.uint8), np.full((8, 8, 3), np.nan),
                                 np.zeros((8, 8, 7), np.uint8), None, "not an image"],
                         ids=["empty", "nan", "seven-channel", "none", "str"])
def test_a_frame_that_is_no_image_is_skipped_and_the_recording_goes_on(tmp_path, bad):
    """Found by the fault campaign (garbage frames): an empty image smuggled past the
    camera's checks made cv2.imencode assert, and the recorder stopped the whole
    recording (cut off, no final state)."""
    img = np.zeros((8, 8, 3), np.uint8)
    with Recorder(tmp_path / "f.mcap", frame_rate_hz=2.0) as rec:
        rec.record_frame(0.0, bad)
        assert not rec.failed
        rec.record_frame(0.5, img)
        rec.record_event(1.0, "after", "the bad frame")
    r = read_recording(tmp_path / "f.mcap")
    # (OpenCV encodes a NaN float image as it can: recorded or not, never fatal)
    assert not r.truncated and 0.5 in [round(t, 3) for t, _ in r.raw["camera"]]
    assert r.channel("event")[-1][1]["kind"] == "after"


def test_no_frames_without_a_rate(tmp_path):
    with Recorder(tmp_path / "f.mcap") as rec:
        rec.record_frame(0.0, np.zeros((8, 8, 3), np.uint8))
    r = read_recording(tmp_path / "f.mcap")
    assert r.channel("camera") == [] and "camera" not in r.raw


def test_truth_state_and_events(tmp_path):
    with Recorder(tmp_path / "t.mcap") as rec:
        rec.record_truth(2.0, TargetState(2.0, 1.0, 2.0, 0.5, 3.0))
        rec.record_state(2.0, "A", "B", "because")
        rec.record_event(2.5, "link_lost", "no heartbeat", seconds=3.0)
    r = read_recording(tmp_path / "t.mcap")
    assert r.channel("truth")[0][1]["speed_m_s"] == 3.0
    assert r.channel("event")[0][1] == {"t_s": 2.5, "kind": "link_lost",
                                        "message": "no heartbeat", "seconds": 3.0}


# --- cut files --------------------------------------------------------------------------

@pytest.mark.parametrize("frac", [0.003, 0.05, 0.31, 0.5, 0.77, 0.999])
def test_truncated_file_reads_up_to_the_cut(short_rec, tmp_path, frac):
    data = short_rec.read_bytes()
    full = read_recording(short_rec).channel("control")
    cut = int(len(data) * frac)
    p = tmp_path / "cut.mcap"
    p.write_bytes(data[:cut])
    rec = read_recording(p)
    got = rec.channel("control")
    # a cut inside the summary (after DataEnd) leaves the data complete
    assert rec.truncated or len(got) == len(full), frac
    assert 0 <= len(got) <= len(full)
    assert got == full[:len(got)], frac          # a prefix, unchanged
    if frac > 0.05:
        assert len(got) > frac * len(full) * 0.8, (frac, len(got))


@pytest.fixture(scope="module")
def tiny_rec(tmp_path_factory) -> Path:
    """4 s: a cut in its middle is read in a tenth of short_rec's time."""
    path = tmp_path_factory.mktemp("rec") / "tiny.mcap"
    record_simulation(path, profile="fixedwing", planner="ctppa", scenario="turn", duration_s=4.0)
    return path


def test_every_cut_offset_near_a_record_boundary(tiny_rec, tmp_path):
    """Cuts at every byte of a stretch: never an exception other than the metadata one."""
    data = tiny_rec.read_bytes()
    p = tmp_path / "cut.mcap"
    for cut in range(len(data) // 2, len(data) // 2 + 600, 7):
        p.write_bytes(data[:cut])
        assert read_recording(p).truncated


WRITER = r"""
import sys, time
from t3p_mission.simrun import record_simulation
record_simulation(sys.argv[1], duration_s=3600.0, scenario="straight")
"""


def test_kill_9_of_a_recording_process(tmp_path):
    """A process writing a recording is killed with SIGKILL; the file reads up to the
    cut and replays to zero difference."""
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], cwd=REPO,
                            env={**os.environ, "PYTHONPATH": str(REPO)})
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if path.exists() and path.stat().st_size > 400_000:
                break
            time.sleep(0.05)
        else:
            pytest.fail("the writer did not produce a recording in time")
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    assert proc.returncode == -signal.SIGKILL
    rec = read_recording(path)
    assert rec.truncated
    n = len(rec.channel("control"))
    assert n > 50
    from t3p_mission.replay import replay
    res = replay(rec)
    assert res.steps == n
    assert res.max_setpoint_diff == 0.0
    assert main(["replay", str(path)]) == 0


# --- foreign and damaged files ----------------------------------------------------------

def _foreign_mcap(path: Path) -> None:
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="someone else")
        sid = w.register_schema("x", "jsonschema", b"{}")
        cid = w.register_channel("/chatter", "json", sid)
        w.add_message(cid, 1, b'{"data": "hello"}', 1)
        w.finish()


def _t3p_profile_no_metadata(path: Path) -> None:
    with open(path, "wb") as f:
        w = Writer(f, use_chunking=False)
        w.start(profile="t3p")
        w.add_metadata("other", {"a": "b"})
        w.finish()


def _png(path: Path) -> None:
    import cv2
    ok, buf = cv2.imencode(".png", np.zeros((8, 8, 3), np.uint8))
    path.write_bytes(buf.tobytes())


def _random(path: Path) -> None:
    path.write_bytes(np.random.default_rng(0).bytes(5000))


def _magic_then_random(path: Path) -> None:
    path.write_bytes(b"\x89MCAP0\r\n" + np.random.default_rng(1).bytes(5000))


def _empty(path: Path) -> None:
    path.write_bytes(b"")


def _future_version(path: Path) -> None:
    with Recorder(path) as rec:
        rec.record_event(0.0, "x")
    from t3p_mission.recording import FORMAT_VERSION
    data = path.read_bytes().replace(b"format_version\x01\x00\x00\x00" + str(FORMAT_VERSION).encode(),
                                     b"format_version\x01\x00\x00\x009")
    path.write_bytes(data)


BAD = {"random bytes": _random, "mcap magic then random": _magic_then_random,
       "foreign mcap": _foreign_mcap, "t3p profile without metadata": _t3p_profile_no_metadata,
       "png": _png, "empty": _empty, "future format": _future_version}


@pytest.mark.parametrize("kind", sorted(BAD))
def test_foreign_or_empty_files_are_rejected_with_exit_2(kind, tmp_path, capsys):
    p = tmp_path / "bad.mcap"
    BAD[kind](p)
    with pytest.raises(RecordingError):
        read_recording(p)
    for argv in (["replay", str(p)], ["replay", str(p), "--json"]):
        assert main(argv) == 2, kind
        cap = capsys.readouterr()
        assert cap.out == ""
        lines = cap.err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in cap.err, \
            (kind, cap.err)


def test_missing_file_and_folder_exit_2(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "nope.mcap")]) == 2
    assert main(["replay", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "no such file" in err[0] and "folder" in err[1]


@pytest.mark.parametrize("where", [0.2, 0.5, 0.8])
def test_damage_in_the_middle_is_an_error_not_a_cut(short_rec, tmp_path, where):
    data = bytearray(short_rec.read_bytes())
    i = int(len(data) * where)
    data[i:i + 64] = np.random.default_rng(int(where * 10)).bytes(64)
    p = tmp_path / "damaged.mcap"
    p.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match="damaged"):
        read_recording(p)


# --- write failures -------------------------------------------------------------------

def test_an_unwritable_path_is_a_clear_error_at_the_start(tmp_path):
    with pytest.raises(RecordingError, match="cannot write the recording"):
        Recorder("/dev/full")                              # ENOSPC at the first flush
    (tmp_path / "file").write_text("")
    with pytest.raises(RecordingError, match="cannot write the recording"):
        Recorder(tmp_path / "file" / "x.mcap")                # a file where a folder must be


DISK_FULL = r"""
import resource, signal, sys, logging
logging.basicConfig(level=logging.ERROR, stream=sys.stderr)
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)          # writes past the limit fail (EFBIG)
resource.setrlimit(resource.RLIMIT_FSIZE, (300_000, 300_000))
from t3p_mission.simrun import record_simulation
out = record_simulation(sys.argv[1], duration_s=60.0, scenario="straight")
print("steps", out["steps"])
"""


def test_the_disk_filling_up_mid_flight_stops_the_recording_not_the_flight(tmp_path):
    """A file-size limit (RLIMIT_FSIZE) makes writes fail mid-flight: the loop runs to
    its end, the recorder logs one error, the file reads up to the failure."""
    path = tmp_path / "full.mcap"
    r = subprocess.run([sys.executable, "-c", DISK_FULL, str(path)], cwd=REPO,
                       env={**os.environ, "PYTHONPATH": str(REPO)}, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-800:]
    assert "steps 1201" in r.stdout
    assert r.stderr.count("recording to") == 1 and "stopped" in r.stderr, r.stderr[-800:]
    rec = read_recording(path)
    assert rec.truncated and path.stat().st_size <= 300_000
    n = len(rec.channel("control"))
    assert 10 < n < 1201
    from t3p_mission.replay import replay
    assert replay(rec).max_setpoint_diff == 0.0
