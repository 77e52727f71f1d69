"""A real ground station against `sim-vehicle`: MAVProxy (the MAVLink ground station on
PyPI), driven through its command line on a pipe, sees the vehicle, names its modes,
arms, takes off, switches to Hold and RTL and reads and sets parameters; and `fly
--connect` flies the same vehicle through MAVProxy's `--out` while MAVProxy watches
(two ground stations on one vehicle, as in the field: MAVProxy as the router).

MAVProxy calls PX4's Hold "LOITER" (AUTO.LOITER, pymavlink's PX4 mode table).
Its `mode NAME` command cannot switch a PX4 (any PX4, not only ours): MAVProxy 1.8
passes pymavlink's PX4 mode tuple as a float parameter ("required argument is not a
float"), so the test switches modes as a user must, with `long DO_SET_MODE 1 MAIN SUB`
(MAV_CMD_DO_SET_MODE, custom mode enabled, PX4 main/sub mode).

Skips with the reason when MAVProxy is not installed (the README's test command
installs it, without its GUI dependencies).
"""

from __future__ import annotations

import json
import queue
import re
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Iterator

import pytest

from tests.integration.conftest import REPO, free_udp_port

pytestmark = pytest.mark.integration

MAVPROXY = shutil.which("mavproxy.py")
#: MAVProxy modules loaded: none of the ArduPilot-only or GUI ones.
MODULES = "cmdlong,mode,param,arm,link,misc"


class MavProxy:
    """A MAVProxy process on a pipe: `send(command)`, `expect(regex, timeout_s)`."""

    def __init__(self, master: str, *extra: str) -> None:
        self.proc = subprocess.Popen(
            [MAVPROXY, f"--master={master}", "--no-state", f"--default-modules={MODULES}",
             *extra], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True, bufsize=1, cwd=REPO)
        self.lines: list[str] = []
        self._q: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip())
            self._q.put(line.rstrip())

    def send(self, command: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def _next_line(self, deadline: float, what: object, timeout_s: float) -> str | None:
        """The next line before `deadline` (None: none yet); AssertionError naming
        `what` when the deadline passed or MAVProxy exited."""
        left = deadline - time.monotonic()
        if left <= 0:
            tail = "\n".join(self.lines[-25:])
            raise AssertionError(f"MAVProxy did not say {what!r} in {timeout_s} s; "
                                 f"its last lines:\n{tail}")
        try:
            return self._q.get(timeout=min(left, 0.2))
        except queue.Empty:
            if self.proc.poll() is not None:
                raise AssertionError(f"MAVProxy exited ({self.proc.returncode}):\n"
                                     + "\n".join(self.lines[-25:])) from None
            return None

    def expect(self, pattern: str, timeout_s: float = 10.0) -> re.Match[str]:
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        while True:
            line = self._next_line(deadline, pattern, timeout_s)
            m = rx.search(line) if line is not None else None
            if m:
                return m

    def expect_all(self, *patterns: str, timeout_s: float = 10.0) -> None:
        """Every pattern, in any order: MAVProxy prints a message as it arrives, so the
        vehicle's STATUSTEXT may come before or after the COMMAND_ACK it follows."""
        left = [re.compile(p) for p in patterns]
        deadline = time.monotonic() + timeout_s
        while left:
            line = self._next_line(deadline, [r.pattern for r in left], timeout_s)
            if line is not None:
                left = [r for r in left if not r.search(line)]

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.send("exit")
                self.proc.stdin.close()  # type: ignore[union-attr]
                self.proc.wait(timeout=5)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.terminate()
                try:
                    self.proc.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait(timeout=5)
        assert self.proc.poll() is not None


@pytest.fixture
def mavproxy() -> Iterator:
    if MAVPROXY is None:
        pytest.skip("MAVProxy is not installed (pip install --no-deps MAVProxy, as the "
                    "README's test command does)")
    started: list[MavProxy] = []

    def start(master: str, *extra: str) -> MavProxy:
        mp = MavProxy(master, *extra)
        started.append(mp)
        try:
            mp.expect(r"Detected vehicle 1:1", 15.0)
        except AssertionError as exc:
            if "Traceback" in "\n".join(mp.lines) and "Detected" not in "\n".join(mp.lines):
                pytest.skip(f"MAVProxy cannot start here: {mp.lines[-1] if mp.lines else exc}")
            raise
        return mp

    yield start
    for mp in started:
        mp.close()


def test_mavproxy_sees_names_arms_switches_and_reads_parameters(sim_vehicle_process, mavproxy):
    port = free_udp_port()
    sim_vehicle_process(port)
    mp = mavproxy(f"udpin:127.0.0.1:{port}")
    # the vehicle's heartbeat: a PX4 quadrotor in Hold, which MAVProxy calls LOITER
    mp.send("status HEARTBEAT")
    hb = mp.expect(r"HEARTBEAT \{type : (\d+), autopilot : (\d+), base_mode : (\d+), "
                   r"custom_mode : (\d+)")
    assert (int(hb[1]), int(hb[2])) == (2, 12)          # MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_PX4
    assert int(hb[4]) == (4 << 16 | 3 << 24)            # AUTO (4) . LOITER (3): PX4 Hold
    mp.send("mode")
    modes = mp.expect(r"Available modes:\s+(.*)")[1]
    assert {"LOITER", "RTL", "LAND", "OFFBOARD", "TAKEOFF", "POSCTL"} <= {
        m.strip() for m in modes.split(",")}
    # the parameters a ground station reads, and a set that the vehicle confirms
    mp.send("param fetch")
    n = int(mp.expect(r"Received (\d+) parameters")[1])
    assert n >= 5
    mp.send("param show MIS_TAKEOFF_ALT")
    assert float(mp.expect(r"MIS_TAKEOFF_ALT\s+([-\d.]+)")[1]) > 0
    mp.send("param set MIS_TAKEOFF_ALT 6")
    time.sleep(0.5)
    mp.send("param show MIS_TAKEOFF_ALT")
    assert float(mp.expect(r"MIS_TAKEOFF_ALT\s+([-\d.]+)")[1]) == 6.0
    # arm, take off, Hold, RTL (which lands at home and disarms, as PX4's does)
    mp.send("arm throttle")
    # "ARMED" may print before the ack, and after the prompt ("LOITER> ARMED")
    mp.expect_all(r"COMPONENT_ARM_DISARM: ACCEPTED", r"(^|> )ARMED$")
    mp.send("takeoff 5")
    mp.expect(r"NAV_TAKEOFF: ACCEPTED")
    mp.expect(r"Mode TAKEOFF")
    mp.expect(r"Mode LOITER", 20.0)                     # climbed: PX4 holds
    mp.send("long DO_SET_MODE 1 4 5")                   # AUTO.RTL
    mp.expect(r"DO_SET_MODE: ACCEPTED")
    mp.expect(r"Mode RTL")
    mp.expect(r"Mode LAND", 30.0)
    mp.expect(r"(^|> )DISARMED$", 30.0)
    mp.send("long DO_SET_MODE 1 4 3")                   # AUTO.LOITER: Hold
    mp.expect(r"DO_SET_MODE: ACCEPTED")
    mp.expect(r"Mode LOITER")
    text = "\n".join(mp.lines)
    assert "Traceback" not in text, text


def test_fly_connect_through_mavproxy_while_it_watches(sim_vehicle_process, mavproxy, tmp_path):
    port, out_port = free_udp_port(), free_udp_port()
    sim_vehicle_process(port)
    mp = mavproxy(f"udpin:127.0.0.1:{port}", f"--out=udpout:127.0.0.1:{out_port}")
    rec = tmp_path / "through-mavproxy.mcap"
    fly = subprocess.run(
        [sys.executable, "-m", "t3p_mission", "fly", "--connect",
         f"udpin://127.0.0.1:{out_port}", "--duration", "12", "--record", str(rec),
         "--json", "--no-status"],
        cwd=REPO, capture_output=True, text=True, timeout=150)
    assert fly.returncode == 0, fly.stderr[-3000:]
    summary = json.loads(fly.stdout)
    assert summary["state"] == "done" and summary["end_reason"] == "duration reached"
    assert summary["metrics"]["rd_in_band_frac"] > 0.9
    # MAVProxy saw the flight, in this order: arming, the takeoff, offboard and the
    # return (its last lines may still be on their way when fly exits: wait for them)
    for seen in (r"ARMED", r"Mode TAKEOFF", r"Mode OFFBOARD", r"Mode RTL"):
        mp.expect(seen, 15.0)
    text = "\n".join(mp.lines)
    assert "Traceback" not in text, text
