"""`python -m t3p_mission fly` as a user runs it, in a subprocess: SIGINT in flight ends
it within 2 s with status 0, the vehicle holding and the recording readable; a second
SIGINT exits at once; bad configuration is exit 2 naming the key."""

from __future__ import annotations

import json
import os
import selectors
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from t3p_mission.recording import read_recording

pytestmark = [pytest.mark.integration]

REPO = Path(__file__).resolve().parents[2]


def _spawn(tmp_path: Path, *args: str) -> subprocess.Popen[str]:
    cfg = tmp_path / "fly.toml"
    cfg.write_text("[sim]\nheartbeat_hz = 10.0\n[planner]\nname = \"lgvf\"\n")
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.Popen(
        [sys.executable, "-m", "t3p_mission", "-v", "fly", "--config", str(cfg), "--json",
         "--no-status", "--record", str(tmp_path / "f.mcap"), *args],
        cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_line(p: subprocess.Popen[str], needle: str, timeout_s: float) -> list[str]:
    """Read stderr until a line contains `needle`; the lines read."""
    sel = selectors.DefaultSelector()
    sel.register(p.stderr, selectors.EVENT_READ)  # type: ignore[arg-type]
    lines: list[str] = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if not sel.select(timeout=0.2):
            if p.poll() is not None:
                break
            continue
        line = p.stderr.readline()  # type: ignore[union-attr]
        if not line:
            break
        lines.append(line)
        if needle in line:
            return lines
    raise AssertionError(f"{needle!r} not seen in {timeout_s} s; stderr tail: {lines[-15:]}")


def _reap(p: subprocess.Popen[str]) -> None:
    if p.poll() is None:
        p.kill()
        p.wait(timeout=5)
    for s in (p.stdout, p.stderr):
        if s is not None:
            s.close()


def _finish(p: subprocess.Popen[str], timeout_s: float) -> tuple[str, str]:
    """The process's stdout and stderr once it exits (within `timeout_s`); reaped."""
    try:
        return p.communicate(timeout=timeout_s)
    finally:
        _reap(p)


@pytest.mark.timeout(90)
def test_sigint_in_flight_exits_0_within_2s_holding(tmp_path: Path) -> None:
    p = _spawn(tmp_path, "--duration", "60")
    try:
        _wait_for_line(p, "acquire -> track", 40.0)
        time.sleep(2.0)
        t0 = time.monotonic()
        p.send_signal(signal.SIGINT)
        try:
            out, err = p.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            out, err = p.communicate(timeout=5)
            raise AssertionError(f"no exit 10 s after SIGINT; stderr tail:\n{err[-6000:]}") from None
        took = time.monotonic() - t0
    finally:
        _reap(p)
    assert p.returncode == 0, err[-2000:]
    assert took < 2.0, f"exit took {took:.2f} s"
    summary = json.loads(out)
    assert summary["end_reason"].startswith("interrupted (SIGINT)"), summary["end_reason"]
    assert summary["finish_action"] == "hold"
    assert summary["final_flight_mode"] == "HOLD"
    assert summary["state"] == "done"
    rec = read_recording(summary["recording"])
    states = [(d["old"], d["new"]) for _, d in rec.channel("state")]
    assert ("track", "finish") in states and states[-1] == ("finish", "done"), states
    assert len(rec.channel("control")) > 20
    assert rec.config["mission"]["on_interrupt"] == "hold"


@pytest.mark.timeout(60)
def test_second_signal_exits_at_once(tmp_path: Path) -> None:
    """SIGTERM is handled like Ctrl-C (not a kill: the recording stays readable); a
    Ctrl-C right after it exits at once."""
    p = _spawn(tmp_path, "--duration", "60")
    try:
        _wait_for_line(p, "takeoff -> acquire", 40.0)
        t0 = time.monotonic()
        p.send_signal(signal.SIGTERM)
        p.send_signal(signal.SIGINT)
        p.communicate(timeout=10)
        took = time.monotonic() - t0
    finally:
        _reap(p)
    assert took < 1.5, f"second Ctrl-C took {took:.2f} s"
    assert p.returncode in (0, 130)
    # the recording is still readable up to the cut
    rec = read_recording(tmp_path / "f.mcap")
    assert rec.config is not None


@pytest.mark.timeout(30)
def test_bad_config_exit_2_names_the_key(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[camera.mount]\ntilt_deg = 'down'\n")
    env = dict(os.environ, PYTHONPATH=str(REPO))
    r = subprocess.run([sys.executable, "-m", "t3p_mission", "fly", "--config", str(bad)],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=30)
    assert r.returncode == 2
    assert "camera.mount.tilt_deg" in r.stderr and "Traceback" not in r.stderr
    assert r.stdout == ""


@pytest.mark.timeout(120)
def test_fly_engages_a_fixed_wing_sim_vehicle_in_the_air(tmp_path: Path,
                                                          sim_vehicle_process) -> None:
    """`sim-vehicle --profile fixedwing` on its own starts in the air, loitering (a fixed
    wing is launched, then handed over); `fly --connect` engages it without arming or
    taking off and flies it on path setpoints. A gimbal: a camera fixed to the body
    (35° down) sees the ground 170 m ahead from 120 m, not a target at 200-600 m."""
    from tests.integration.conftest import free_udp_port

    port = free_udp_port()
    veh = sim_vehicle_process(port, "--profile", "fixedwing", "--gimbal")
    p = _spawn(tmp_path, "--connect", f"udpin://127.0.0.1:{port}", "--camera", "synthetic",
               "--scenario", "straight", "--profile", "fixedwing", "--duration", "20")
    out, err = _finish(p, 100)
    assert p.returncode == 0, err[-2000:]
    s = json.loads(out)
    assert veh.poll() is None
    tr = [(t["from"], t["to"]) for t in s["transitions"]]
    assert ("takeoff", "acquire") in tr and ("acquire", "track") in tr, tr
    assert "already in the air" in err
    from t3p_mission.recording import read_recording
    rec = read_recording(tmp_path / "f.mcap")
    assert {m["output"]["setpoint"]["kind"] for _, m in rec.channel("control")} == {"path"}
    assert s["end_reason"] == "duration reached", s["end_reason"]


@pytest.mark.timeout(60)
def test_synthetic_camera_against_a_vehicle_the_app_did_not_start(
        tmp_path: Path, sim_vehicle_process) -> None:
    """`sim-vehicle` in its own process knows nothing of the target; the app's synthetic
    camera renders it from the vehicle's own telemetry."""
    from tests.integration.conftest import free_udp_port

    port = free_udp_port()
    veh = sim_vehicle_process(port)
    p = _spawn(tmp_path, "--connect", f"udpin://127.0.0.1:{port}", "--camera", "synthetic",
               "--scenario", "straight", "--duration", "8")
    out, err = _finish(p, 50)
    assert p.returncode == 0, err[-2000:]
    s = json.loads(out)
    assert veh.poll() is None, "the vehicle process must outlive the app"
    assert s["metrics_from"] == "estimate" and s["connect_url"].endswith(str(port))
    assert ("acquire", "track") in [(t["from"], t["to"]) for t in s["transitions"]]
    assert s["detections"] > 0.8 * s["frames"] > 100
    assert s["metrics"]["rd_in_band_frac"] > 0.9
    assert s["final_flight_mode"] == "RETURN_TO_LAUNCH"


@pytest.mark.timeout(30)
def test_sigint_while_connecting_exits_at_once(tmp_path: Path) -> None:
    """Nobody answers on the port: Ctrl-C does not wait for the connect timeout."""
    from tests.integration.conftest import free_udp_port

    p = _spawn(tmp_path, "--connect", f"udpin://127.0.0.1:{free_udp_port()}")
    try:
        _wait_for_line(p, "MAVSDK version", 15.0)     # the link is listening
        time.sleep(1.0)
        t0 = time.monotonic()
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=10)
        took = time.monotonic() - t0
    finally:
        _reap(p)
    assert p.returncode == 0, err[-2000:]
    assert took < 2.0, took
    s = json.loads(out)
    assert s["state"] == "done" and s["end_reason"].startswith("interrupted")
    assert [(t["from"], t["to"]) for t in s["transitions"]] == [("connect", "done")]


@pytest.mark.timeout(120)
def test_preflight_warns_on_px4_defaults_before_takeoff_and_refuses_a_bad_value(
        tmp_path: Path, sim_vehicle_process) -> None:
    """PX4's default COM_OBL_RC_ACT (0, Position mode on an offboard loss) is printed as
    a warning before take-off; a refused value (6: terminate) stops `fly` before it arms:
    exit 2 and one error line naming the parameter."""
    from tests.integration.conftest import free_udp_port

    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    cfg = tmp_path / "fly.toml"
    cfg.write_text("[sim]\nheartbeat_hz = 10.0\n[camera.mount]\ngimbal = false\n")

    def fly(port: int, *extra: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-m", "t3p_mission", "fly", "--config", str(cfg), "--connect",
             f"udpin://127.0.0.1:{port}", "--camera", "synthetic", "--duration", "3",
             "--record", str(tmp_path / f"p{port}.mcap"), *extra],
            cwd=tmp_path, env=env, capture_output=True, text=True, timeout=90)

    port = free_udp_port()
    sim_vehicle_process(port)
    r = fly(port)
    lines = r.stderr.splitlines()
    warn = next(i for i, line in enumerate(lines) if line.startswith("COM_OBL_RC_ACT"))
    assert "warning" in lines[warn] and "Position mode" in lines[warn], lines[warn]
    arming = next(i for i, line in enumerate(lines) if "fly: arming" in line)
    assert warn < arming, r.stderr[-3000:]
    port2 = free_udp_port()
    veh2 = sim_vehicle_process(port2, "--param", "COM_OBL_RC_ACT=6")
    r2 = fly(port2, "--no-status")
    assert r2.returncode == 2, r2.stderr[-2000:]
    errors = [line for line in r2.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "COM_OBL_RC_ACT = 6" in errors[0], r2.stderr[-2000:]
    assert sum("COM_OBL_RC_ACT" in line for line in r2.stderr.splitlines()) == 1, r2.stderr
    assert "Traceback" not in r2.stderr and r2.stdout == ""
    assert veh2.poll() is None


@pytest.mark.timeout(90)
def test_two_vehicles_with_one_system_id_refuse_the_flight(tmp_path: Path,
                                                           sim_vehicle_process) -> None:
    """Issue 17: two `sim-vehicle`s on one port, both system id 1. MAVSDK merges them
    into one system and would send every command to both: `fly` says so in one line and
    exits 2, having commanded nothing. `fly --system-id 2` beside a vehicle with id 1
    flies the one it asked for."""
    from tests.integration.conftest import free_udp_port

    port = free_udp_port()
    sim_vehicle_process(port)
    sim_vehicle_process(port)
    p = _spawn(tmp_path, "--connect", f"udpin://127.0.0.1:{port}", "--duration", "5")
    out, err = _finish(p, 60)
    assert p.returncode == 2, err[-2000:]
    errors = [ln for ln in err.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1 and "two vehicles with one system id" in errors[0], err[-2000:]
    assert "give each its own MAV_SYS_ID" in errors[0]
    s = json.loads(out)
    assert s["refused"] and s["finish_action"] == "none" and s["duplicate_system"]
    assert "takeoff" not in [t["to"] for t in s["transitions"]]

    port2 = free_udp_port()
    sim_vehicle_process(port2)
    sim_vehicle_process(port2, "--system-id", "2")
    p = _spawn(tmp_path, "--connect", f"udpin://127.0.0.1:{port2}", "--system-id", "2",
               "--scenario", "straight", "--duration", "5")
    out, err = _finish(p, 60)
    assert p.returncode == 0, err[-2000:]
    s = json.loads(out)
    assert s["duplicate_system"] is None and s["end_reason"] == "duration reached", s
