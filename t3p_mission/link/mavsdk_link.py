"""The drone link on MAVSDK 4 (`mavsdk.asyncio`, the native binding): the only module of
the project that imports `mavsdk`.

What it adds to MAVSDK:
- connects to the autopilot with the configured system id only; telemetry of any other
  system is never subscribed to;
- a timeout on connect and on every command; MAVSDK results and exceptions become the
  project's `LinkError` subclasses;
- offboard the PX4 way: a first setpoint, then `start()`, then a steady stream;
- a watchdog on the app (`SetpointWatchdog`): MAVSDK re-sends the last setpoint for ever,
  so if the app stops calling `send_setpoint` for `watchdog_s`, the link stops offboard
  (MAVSDK's `stop()` puts PX4 in Hold);
- link-loss detection of its own (no telemetry for `link_loss_s`, shorter than MAVSDK's
  3 s heartbeat timeout), and no automatic return to offboard when the vehicle comes back;
- the vehicle leaving offboard by itself (pilot, failsafe) ends offboard without a hold
  command, so the link never fights the pilot;
- telemetry rates asked at connect (MAVSDK's `set_rate_*`, MAV_CMD_SET_MESSAGE_INTERVAL):
  PX4 streams LOCAL_POSITION_NED at 1 Hz on a telemetry radio; `wait_healthy` measures
  what arrives and raises `TelemetryRateError` below the least the mission can fly on,
  and a TELEMETRY_RATE_LOW event says when a stream runs slow;
- offboard entry as PX4 wants it: the first setpoint streamed for `offboard_prestream_s`
  (PX4 checks for a setpoint within COM_OF_LOSS_T), a switch PX4 answers
  TEMPORARILY_REJECTED retried `offboard_retries` times (MAVSDK reports DENIED and
  TEMPORARILY_REJECTED alike; the link reads the COMMAND_ACK itself);
- arm and takeoff tried again on a lossy radio: when MAVSDK gives up with TIMEOUT
  after its own re-sends, the link sends it again, `command_retries` times, while the
  telemetry does not show it done (the command was lost). Done but unanswered, it is
  never sent again (a late answer would pass for the new one's): an arm is then an
  error (the answers may be late: nothing can be confirmed), a takeoff after an
  answered arm is confirmed by the telemetry (TAKEOFF, or the climb);
- a link loss silences MAVSDK's re-sending of the last setpoint without a mode command
  (the offboard plugin is replaced): PX4's offboard-loss fallback clears when setpoints
  come back, so a stale setpoint re-sent after the link returns would pull the vehicle
  back into offboard;
- modes read from the HEARTBEAT as PX4 means them (`px4_flight_mode`: ORBIT, DESCEND,
  TERMINATION, which MAVSDK shows as POSCTL, LAND and MANUAL), the failsafe flag
  (system_status CRITICAL) and STATUSTEXT as events;
- attitude, gimbal attitude and home in the telemetry; PX4 parameters read by name, and
  a PARAM_CHANGED event when PX4 sends out a parameter it was not asked for with
  another value (a ground station changed it in flight: PX4 sends changed values on
  every link);
  gimbal pointing as a stream (GIMBAL_MANAGER_SET_ATTITUDE) or as acked commands;
- MAVSDK's own log lines go to Python logging, never to stdout; from them, a second
  sender with the link's system id (MAVSDK logs each new UDP remote with the system id of
  its first message, and the remotes it drops after 10 s of silence) is a
  DUPLICATE_SYSTEM event: MAVSDK 4 merges both into one system and sends every command
  to both. A serial radio carries both vehicles on one stream and is not seen this way.

Setpoints are handed to MAVSDK's synchronous C call directly (it only queues one MAVLink
message) instead of through a thread-pool hop, under the lock the watchdog thread takes
when it stops offboard, so no setpoint can restart MAVSDK's re-sending after a stop.
"""

from __future__ import annotations

import asyncio
import collections
import json
import logging
import math
import re
import threading
import weakref
import time
from collections.abc import AsyncIterator, Awaitable, Callable, Iterable, Mapping
from typing import Any, TypeVar

import mavsdk
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, MavsdkError
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import (
    AccelerationNed,
    OffboardAsync,
    PositionNedYaw,
    VelocityBodyYawspeed,
    VelocityNedYaw,
)
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from planner.control import Setpoint as CoreSetpoint
from planner.errors import ConfigError
from t3p_mission.clock import Clock, WallClock
from t3p_mission.link.errors import (
    BadUrlError,
    CommandDeniedError,
    CommandError,
    CommandTimeoutError,
    ConnectTimeoutError,
    HealthTimeoutError,
    LinkError,
    LinkLostError,
    NotConnectedError,
    OffboardDeniedError,
    OffboardInactiveError,
    TelemetryRateError,
)
from t3p_mission.link.types import (
    MAV_STATE_CRITICAL,
    BodyRateSetpoint,
    EventKind,
    FlightMode,
    Health,
    LinkEvent,
    LinkState,
    OffboardState,
    ParamReading,
    PositionSetpoint,
    PositionVelocitySetpoint,
    Setpoint,
    Telemetry,
    TelemetryRates,
    VelocitySetpoint,
    check_heading,
    check_position,
    check_position_velocity_ned,
    decode_param_value,
    first_detail,
    px4_flight_mode,
    to_link_setpoint,
)
from t3p_mission.link.watchdog import SetpointWatchdog

log = logging.getLogger(__name__)
_mavsdk_log = logging.getLogger(__name__ + ".mavsdk")

T = TypeVar("T")

#: Monitor period (s): link-loss and offboard checks run at 20 Hz.
_MONITOR_S = 0.05
#: How long close() waits for MAVSDK calls still running (s): MAVSDK's own command
#: timeout and retries end every call within about 3 s while the instance lives.
_CLOSE_WAIT_S = 10.0


def _collect_late(fut: asyncio.Future) -> None:
    """Retrieve the result of a MAVSDK call nobody awaits any more (its caller timed out
    or was cancelled), so that asyncio does not report it as never retrieved."""
    if not fut.cancelled() and fut.exception() is not None:
        log.debug("a MAVSDK call ended after its caller stopped waiting: %r", fut.exception())


#: MAVSDK gives up re-sending setpoints when the heartbeat does not show OFFBOARD within
#: 3 s of start; if we have not seen OFFBOARD by then, offboard did not really start.
_OFFBOARD_CONFIRM_S = 3.0
#: A dropped telemetry value is logged as a warning at most this often (s) per kind, the
#: rest at debug level (a vehicle sending NaN at 50 Hz must not flood the log).
_DROP_WARN_EVERY_S = 5.0
#: Poll period (s) while waiting for the configured system to appear.
_DISCOVERY_POLL_S = 0.1
#: MAV_CMD_DO_SET_MODE, MAV_RESULT_TEMPORARILY_REJECTED, MAV_COMP_ID_AUTOPILOT1
_CMD_DO_SET_MODE = 176
_RESULT_TEMPORARILY_REJECTED = 1
_COMP_AUTOPILOT = 1
#: MAV_CMD_SET_MESSAGE_INTERVAL and GIMBAL_DEVICE_ATTITUDE_STATUS's message id
_CMD_SET_MESSAGE_INTERVAL = 511
_MSG_GIMBAL_DEVICE_ATTITUDE_STATUS = 285
#: How long after MAVSDK's offboard start fails the link waits for the COMMAND_ACK on its
#: own subscription (s): both come from MAVSDK's receive thread, in no fixed order.
_ACK_WAIT_S = 0.3
#: A STATUSTEXT this recent (s) is the reason of a failsafe flagged in the HEARTBEAT.
_FAILSAFE_TEXT_S = 3.0
#: Each stream keeps this many arrival times for its measured rate.
_RATE_SAMPLES = 256
#: How often (s) the monitor re-measures the rates for TELEMETRY_RATE_LOW.
_RATE_CHECK_EVERY_S = 1.0
#: The streams whose rates the link asks for and measures: name -> (telemetry rate field,
#: MAVSDK setter, or None for a raw MAV_CMD_SET_MESSAGE_INTERVAL)
_RATE_STREAMS = ("position_velocity_ned", "position", "attitude", "gimbal_attitude", "home")
_URL_SCHEMES = ("udpin://", "udpout://", "udp://", "tcpin://", "tcpout://", "tcp://",
                "serial://")


#: A MAVSDK message repeated within this long (s) goes to debug: MAVSDK retries a failed
#: tcp connection every second and says so every time.
_MAVSDK_REPEAT_S = 60.0
_mavsdk_seen: dict[str, float] = {}

#: MAVSDK's lines about UDP remotes (udp_connection.cpp): a new one, with the system id
#: of its first message, and one dropped after 10 s of silence
_NEW_REMOTE = re.compile(r"New system on: (\S+):(\d+) \(system ID: (\d+)\)")
_GONE_REMOTE = re.compile(r"Removing inactive remote: (\S+):(\d+)")
#: the links connected (or connecting) in this process; MAVSDK's log does not say which
#: connection a remote came in on, so the lines are read only while there is one
_links_watching: weakref.WeakSet[MavsdkLink] = weakref.WeakSet()


def _watch_remotes(message: str) -> None:
    m = _NEW_REMOTE.search(message) or _GONE_REMOTE.search(message)
    links = list(_links_watching)
    if m is None or len(links) != 1:
        return
    links[0]._remote_line(f"{m[1]}:{m[2]}", int(m[3]) if m.re is _NEW_REMOTE else None)


def _forward_mavsdk_log(level: Any, message: str, file: str | None, line: int) -> bool:
    """MAVSDK's log lines into Python logging (never to stdout). MAVSDK's warnings and
    errors are about its own plumbing (a retried connection, a busy port): they are
    warnings here, once a minute each; the link raises its own error for what matters."""
    lvl = {0: logging.DEBUG, 1: logging.INFO, 2: logging.WARNING, 3: logging.WARNING}.get(
        int(level), logging.INFO)
    now = time.monotonic()
    key = " ".join(str(message).split())
    last = _mavsdk_seen.get(key)
    if last is not None and now - last < _MAVSDK_REPEAT_S:
        lvl = logging.DEBUG
    else:
        if len(_mavsdk_seen) > 1000:
            _mavsdk_seen.clear()
        _mavsdk_seen[key] = now
    _mavsdk_log.log(lvl, "%s", message)
    try:
        _watch_remotes(str(message))
    except Exception:  # noqa: BLE001 - MAVSDK's logging thread must never see an error
        _mavsdk_log.exception("reading MAVSDK's remote line failed")
    return True  # suppress MAVSDK's own printing to stdout


_log_hooked = False


def _hook_mavsdk_log() -> None:
    global _log_hooked
    if not _log_hooked:
        mavsdk.log_subscribe(_forward_mavsdk_log)
        _log_hooked = True


def check_url(url: str) -> None:
    """Reject URLs MAVSDK cannot use, with a hint, before handing them over."""
    if not url.startswith(_URL_SCHEMES):
        raise BadUrlError(f"connection URL {url!r} must start with one of {', '.join(_URL_SCHEMES)}")
    if url.startswith(("udpin://:", "udp://:")):
        raise BadUrlError(f"connection URL {url!r} needs a host: use "
                          f"{url.replace('://:', '://0.0.0.0:', 1)}")


def _translate(what: str, exc: BaseException, offboard: bool = False) -> LinkError:
    """A MAVSDK exception as the project's error."""
    result = getattr(exc, "result", None)
    name = getattr(result, "name", None) or type(exc).__name__
    if "DENIED" in name:
        cls: type[CommandError] = OffboardDeniedError if offboard else CommandDeniedError
        return cls(what, name)
    if name == "TIMEOUT":
        return CommandTimeoutError(what, name, "the vehicle did not answer")
    if name in ("NO_SYSTEM", "CONNECTION_ERROR"):
        return LinkLostError(f"{what} failed: {name}")
    return CommandError(what, name, str(exc))


class MavsdkLink:
    """`DroneLink` on MAVSDK 4. See the module docstring.

    `watchdog_s`: the longest the app may go without `send_setpoint` while offboard.
    `link_loss_s`: no telemetry for this long means the link is lost.
    `command_timeout_s`: the longest any command may take before `CommandTimeoutError`.
    """

    def __init__(self, *, clock: Clock | None = None, watchdog_s: float = 0.5,
                 link_loss_s: float = 1.5, command_timeout_s: float = 8.0,
                 rates: TelemetryRates | None = TelemetryRates(),
                 offboard_prestream_s: float = 1.0, offboard_retries: int = 3,
                 offboard_retry_s: float = 0.5, command_retries: int = 3) -> None:
        for name, v in (("watchdog_s", watchdog_s), ("link_loss_s", link_loss_s),
                        ("command_timeout_s", command_timeout_s),
                        ("offboard_retry_s", offboard_retry_s)):
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"{name} must be finite and > 0, got {v}")
        if not (math.isfinite(offboard_prestream_s) and 0 <= offboard_prestream_s < 3.0):
            # MAVSDK stops re-sending a setpoint that is not followed by OFFBOARD in 3 s
            raise ConfigError(f"offboard_prestream_s must be in [0, 3) s, got "
                              f"{offboard_prestream_s}")
        if not 0 <= offboard_retries <= 20:
            raise ConfigError(f"offboard_retries must be 0..20, got {offboard_retries}")
        if not 0 <= command_retries <= 20:
            raise ConfigError(f"command_retries must be 0..20, got {command_retries}")
        self._clock = clock or WallClock()
        self.watchdog_s = watchdog_s
        self.link_loss_s = link_loss_s
        self.command_timeout_s = command_timeout_s
        #: the rates asked at connect; None: keep the vehicle's own
        self.rates = rates
        self.offboard_prestream_s = offboard_prestream_s
        self.offboard_retries = offboard_retries
        #: how many times arm and takeoff are sent again after MAVSDK's TIMEOUT
        self.command_retries = command_retries
        self.offboard_retry_s = offboard_retry_s
        self._mavsdk: Mavsdk | None = None
        self._system: Any = None
        self._telemetry: TelemetryAsync | None = None
        self._action: ActionAsync | None = None
        self._offboard: OffboardAsync | None = None
        self._gimbal: Any = None
        self._direct: Any = None
        self._param: Any = None
        self._runner: asyncio.Task[None] | None = None
        #: MAVSDK calls still running in its executor threads: a call the app stopped
        #: waiting for (its own timeout, or a caller's) goes on until MAVSDK answers, and
        #: must not outlive MAVSDK itself (destroyed under it, it never returns and the
        #: process cannot exit; found by the fault campaign, acks delayed)
        self._inflight: set[asyncio.Future] = set()
        self._loop: asyncio.AbstractEventLoop | None = None
        self.system_id: int | None = None
        self.url: str | None = None
        # state shared with the watchdog thread, under _lock
        self._lock = threading.Lock()
        self._link_state = LinkState.DISCONNECTED
        self._offboard_state = OffboardState.INACTIVE
        self._offboard_reason = "offboard was never started"
        self._offboard_started_mono = 0.0
        self._seen_offboard = False
        self._cleanup_after_restore = False
        self._watchdog = SetpointWatchdog(watchdog_s, self._on_watchdog)
        # latest telemetry pieces
        self._last_rx_mono = -math.inf
        self._pvn: tuple[float, ...] = (math.nan,) * 6   # last good N, E, D, vN, vE, vD
        self._pvn_t_s = math.nan                          # when it arrived (link clock)
        self._pos: tuple[float, ...] = (math.nan,) * 4   # last good lat, lon, alt, rel alt
        self._heading_deg = math.nan
        self._att: tuple[float, ...] = (math.nan,) * 4   # roll, pitch, yaw (deg), t_s
        self._gimbal_att: tuple[float, ...] = (math.nan,) * 4  # roll, pitch, yaw, t_s
        self._home: tuple[float, ...] = (math.nan,) * 6  # lat, lon, alt, north, east, down
        self._failsafe = False
        self._last_text: tuple[float, str] = (-math.inf, "")
        #: raw HEARTBEAT of the autopilot: custom_mode, base_mode, system_status, or None
        self._raw_hb: tuple[int, int, int] | None = None
        self._mavsdk_mode = FlightMode.UNKNOWN
        self._mode_rx_mono = -math.inf
        self._restored_mono = -math.inf
        #: COMMAND_ACKs the link saw itself: (monotonic time, command, result)
        self._acks: collections.deque[tuple[float, int, int]] = collections.deque(maxlen=64)
        self._ack_event = asyncio.Event()
        #: arrival times (monotonic) per stream, for the measured rates
        self._arrivals: dict[str, collections.deque[float]] = {
            k: collections.deque(maxlen=_RATE_SAMPLES) for k in _RATE_STREAMS}
        self._rates_requested_mono = -math.inf
        self._first_arrival: dict[str, float] = {}
        #: what the vehicle answered to each rate request (stream -> "ok" or the error)
        self.rate_results: dict[str, str] = {}
        self._rates_low: set[str] = set()
        self._rates_judged = False
        self._gimbal_controlled: set[int] = set()
        #: PX4 parameter values last known (read, or sent out by PX4), and how many reads
        #: are running (their PARAM_VALUE answers are no change)
        self._params_known: dict[str, float] = {}
        self._param_reads = 0
        #: telemetry values dropped at the boundary (kind -> count) and the last warning
        self.telemetry_dropped: dict[str, int] = {}
        self._drop_warned_s: dict[str, float] = {}
        self._mode = FlightMode.UNKNOWN
        self._armed = False
        self._in_air = False
        self._health = Health()
        self._latest: Telemetry | None = None
        self._tel_queues: set[asyncio.Queue[Telemetry | None]] = set()
        self._event_queues: set[asyncio.Queue[LinkEvent | None]] = set()
        self.event_log: list[LinkEvent] = []
        #: the UDP senders seen with the link's system id (MAVSDK's log lines)
        self._senders: set[str] = set()
        self.setpoints_sent = 0
        self.offboard_attempts = 0
        self.gimbal_setpoints_sent = 0

    # ------------------------------------------------------------------ states

    @property
    def link_state(self) -> LinkState:
        return self._link_state

    @property
    def offboard_state(self) -> OffboardState:
        return self._offboard_state

    @property
    def offboard_reason(self) -> str:
        return self._offboard_reason

    @property
    def flight_mode(self) -> FlightMode:
        return self._mode

    def _set_offboard(self, state: OffboardState, reason: str) -> OffboardState:
        with self._lock:
            old = self._offboard_state
            self._offboard_state = state
            self._offboard_reason = reason
        return old

    def _emit(self, kind: EventKind, detail: str = "",
              param: tuple[str, float] | None = None) -> None:
        ev = LinkEvent(self._clock.now(), kind, detail, param)
        self.event_log.append(ev)
        (log.warning if kind in (EventKind.LINK_LOST, EventKind.WATCHDOG_HOLD,
                                 EventKind.OFFBOARD_LEFT, EventKind.ERROR,
                                 EventKind.DUPLICATE_SYSTEM)
         else log.info)("link event %s %s", kind.value, detail)
        for q in self._event_queues:
            q.put_nowait(ev)
        self._publish()

    # ------------------------------------------------------------------ connect

    async def connect(self, url: str, system_id: int = 1, timeout_s: float = 10.0) -> None:
        """Listen on `url` and wait for the autopilot with `system_id`."""
        if self._mavsdk is not None:
            raise LinkError("already connected; close() first")
        if not 1 <= system_id <= 254:
            raise ConfigError(f"system_id must be 1..254, got {system_id}")
        check_url(url)
        _hook_mavsdk_log()
        self._loop = asyncio.get_running_loop()
        self.url, self.system_id = url, system_id
        _links_watching.add(self)
        m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        self._mavsdk = m
        try:
            try:
                await m.add_any_connection(url)
            except MavsdkError as exc:
                raise BadUrlError(f"cannot open {url!r}: {exc}") from exc
            self._system = await self._find_system(system_id, timeout_s)
            self._telemetry = TelemetryAsync(self._system)
            self._action = ActionAsync(self._system)
            self._offboard = OffboardAsync(self._system)
            from mavsdk.asyncio.plugins.gimbal import GimbalAsync
            from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
            self._gimbal = GimbalAsync(self._system)
            self._direct = MavlinkDirectAsync(self._system)
        except BaseException:
            await self._teardown()
            raise
        self._last_rx_mono = time.monotonic()
        self._link_state = LinkState.CONNECTED
        self._watchdog.start()
        self._runner = asyncio.create_task(self._run(), name=f"mavsdk-link:{url}")
        self._emit(EventKind.CONNECTED, f"system {system_id} on {url}")
        if self.rates is not None:
            await self._request_rates(self.rates)

    def _remote_line(self, endpoint: str, system_id: int | None) -> None:
        """MAVSDK's log saw a new UDP remote (`system_id` of its first message) or dropped
        one (None); from MAVSDK's thread, so handed to the event loop."""
        loop = self._loop
        if loop is None or loop.is_closed():
            return
        try:
            loop.call_soon_threadsafe(self._on_remote, endpoint, system_id)
        except RuntimeError:            # the loop closed meanwhile
            pass

    def _on_remote(self, endpoint: str, system_id: int | None) -> None:
        if system_id is None:
            self._senders.discard(endpoint)
            return
        if system_id != self.system_id or endpoint in self._senders:
            return
        others = sorted(self._senders)
        self._senders.add(endpoint)
        if not others:
            return
        detail = (f"system id {system_id} also sends from {endpoint} (first from "
                  f"{', '.join(others)}): two vehicles with one MAV_SYS_ID are merged "
                  "into one by MAVSDK, and every command goes to both; give each its own "
                  "MAV_SYS_ID")
        self._emit(EventKind.DUPLICATE_SYSTEM, detail)

    @property
    def duplicate_system(self) -> str | None:
        """The first DUPLICATE_SYSTEM's detail (None: one sender seen)."""
        return first_detail(self.event_log, EventKind.DUPLICATE_SYSTEM)

    async def _request_rates(self, r: TelemetryRates) -> None:
        """Ask for the mission's rates (MAVSDK's set_rate_* send
        MAV_CMD_SET_MESSAGE_INTERVAL, telemetry_impl.cpp); a refusal is recorded and
        logged, and `wait_healthy` judges what arrives."""
        tel = self._telemetry
        assert tel is not None
        asks: dict[str, Awaitable[Any]] = {
            "position_velocity_ned": tel.set_rate_position_velocity_ned(r.position_velocity_ned_hz),
            "position": tel.set_rate_position(r.position_hz),
            "attitude": tel.set_rate_attitude_euler(r.attitude_hz),
            "home": tel.set_rate_home(r.home_hz),
            "gimbal_attitude": self._set_message_rate(_MSG_GIMBAL_DEVICE_ATTITUDE_STATUS,
                                                      r.gimbal_attitude_hz),
        }
        self._rates_requested_mono = time.monotonic()
        names = list(asks)
        results = await asyncio.gather(*(self._call(f"set rate {n}", a)
                                         for n, a in asks.items()), return_exceptions=True)
        for name, res in zip(names, results, strict=True):
            if isinstance(res, BaseException):
                self.rate_results[name] = str(res)
                (log.info if name == "gimbal_attitude" else log.warning)(
                    "rate request for %s not accepted: %s", name, res)
            else:
                self.rate_results[name] = "ok"

    async def _set_message_rate(self, msg_id: int, rate_hz: float) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL through MavlinkDirect, for a message MAVSDK has no
        setter for; raises CommandError unless the vehicle accepts."""
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkMessage
        sid = self.system_id or 1
        cmd = MavlinkMessage("COMMAND_LONG", 0, 0, sid, _COMP_AUTOPILOT, json.dumps({
            "target_system": sid, "target_component": _COMP_AUTOPILOT,
            "command": _CMD_SET_MESSAGE_INTERVAL, "confirmation": 0,
            "param1": float(msg_id), "param2": 1e6 / rate_hz, "param3": 0.0, "param4": 0.0,
            "param5": 0.0, "param6": 0.0, "param7": 0.0}))
        ack = await self._direct.send_command(cmd)
        try:
            result = int(json.loads(ack.fields_json).get("result", -1))
        except (ValueError, TypeError, AttributeError):
            result = -1
        if result != 0:
            raise CommandError(f"set message {msg_id} interval", f"result {result}")

    async def _find_system(self, system_id: int, timeout_s: float) -> Any:
        assert self._mavsdk is not None
        deadline = time.monotonic() + timeout_s
        seen: set[int] = set()
        while True:
            for s in await self._mavsdk.get_systems():
                sid = await s.get_system_id()
                seen.add(sid)
                if sid == system_id and await s.has_autopilot():
                    return s
            if time.monotonic() >= deadline:
                others = f"; heard only system(s) {sorted(seen)}" if seen else ""
                raise ConnectTimeoutError(
                    f"no autopilot with system id {system_id} on {self.url} within "
                    f"{timeout_s:g} s{others}")
            await asyncio.sleep(_DISCOVERY_POLL_S)

    # ------------------------------------------------------------------ streams

    async def _run(self) -> None:
        tel = self._telemetry
        assert tel is not None
        try:
            async with asyncio.TaskGroup() as tg:
                tg.create_task(self._stream(tel.subscribe_position_velocity_ned(), self._on_pvn))
                tg.create_task(self._stream(tel.subscribe_position(), self._on_position))
                tg.create_task(self._stream(tel.subscribe_heading(), self._on_heading))
                tg.create_task(self._stream(tel.subscribe_flight_mode(), self._on_mode))
                tg.create_task(self._stream(tel.subscribe_armed(), self._on_armed))
                tg.create_task(self._stream(tel.subscribe_in_air(), self._on_in_air))
                tg.create_task(self._stream(tel.subscribe_health(), self._on_health))
                tg.create_task(self._stream(tel.subscribe_attitude_euler(), self._on_attitude))
                tg.create_task(self._stream(tel.subscribe_home(), self._on_home))
                tg.create_task(self._stream(tel.subscribe_status_text(), self._on_status_text))
                tg.create_task(self._stream(self._gimbal.subscribe_attitude(),
                                            self._on_gimbal_attitude))
                tg.create_task(self._stream(self._direct.subscribe_message("HEARTBEAT"),
                                            self._on_raw_heartbeat))
                tg.create_task(self._stream(self._direct.subscribe_message("COMMAND_ACK"),
                                            self._on_raw_ack))
                tg.create_task(self._stream(self._direct.subscribe_message("PARAM_VALUE"),
                                            self._on_raw_param))
                tg.create_task(self._monitor())
        except asyncio.CancelledError:
            raise
        except Exception as exc:  # noqa: BLE001 - report, the mission decides
            log.exception("link telemetry failed")
            self._emit(EventKind.ERROR, f"telemetry failed: {exc}")

    async def _stream(self, agen: AsyncIterator[Any], handler: Callable[[Any], None]) -> None:
        try:
            async for item in agen:
                self._last_rx_mono = time.monotonic()
                handler(item)
                if self._link_state == LinkState.LOST:
                    self._on_link_restored()
        finally:
            await agen.aclose()  # type: ignore[attr-defined]

    # telemetry values are checked here, at the boundary (link.types.check_*): a bad one
    # is dropped with a logged reason and the last good one stays, so the mission sees
    # stale telemetry, never a NaN or an absurd number

    def _drop_telemetry(self, kind: str, reason: str) -> None:
        n = self.telemetry_dropped.get(kind, 0) + 1
        self.telemetry_dropped[kind] = n
        now = self._clock.now()
        last = self._drop_warned_s.get(kind, -math.inf)
        if not now - last < _DROP_WARN_EVERY_S:
            self._drop_warned_s[kind] = now
            log.warning("telemetry %s dropped (%d so far): %s", kind, n, reason)
        else:
            log.debug("telemetry %s dropped (%d so far): %s", kind, n, reason)

    def _arrived(self, stream: str) -> None:
        now = time.monotonic()
        self._arrivals[stream].append(now)
        self._first_arrival.setdefault(stream, now)

    def measured_rates_hz(self, window_s: float = 2.0) -> dict[str, float]:
        """Messages a second of each stream over the last `window_s` (monotonic clock),
        counted from the rate request or the stream's first message if later."""
        now = time.monotonic()
        out: dict[str, float] = {}
        for k, times in self._arrivals.items():
            start = max(self._rates_requested_mono, self._first_arrival.get(k, -math.inf))
            span = min(window_s, now - start) if math.isfinite(start) else window_s
            span = max(span, 1e-3)
            n = sum(1 for t in times if now - t <= span)
            out[k] = n / span
        return out

    def _on_pvn(self, pvn: Any) -> None:
        self._arrived("position_velocity_ned")
        vals, why = check_position_velocity_ned(pvn)
        if why:
            self._drop_telemetry("position_velocity_ned", why)
            return
        self._pvn = vals
        self._pvn_t_s = self._clock.now()
        self._publish()

    def _on_position(self, pos: Any) -> None:
        self._arrived("position")
        vals, why = check_position(pos)
        if why:
            self._drop_telemetry("position", why)
            return
        self._pos = vals

    def _on_heading(self, h: Any) -> None:
        deg, why = check_heading(h)
        if deg is None:
            self._drop_telemetry("heading", why)
            return
        self._heading_deg = deg

    def _on_attitude(self, a: Any) -> None:
        self._arrived("attitude")
        vals = (getattr(a, "roll_deg", math.nan), getattr(a, "pitch_deg", math.nan),
                getattr(a, "yaw_deg", math.nan))
        try:
            vals = tuple(float(v) for v in vals)
        except (TypeError, ValueError):
            vals = (math.nan,) * 3
        if not all(math.isfinite(v) and abs(v) <= 360.0 for v in vals):
            self._drop_telemetry("attitude", f"non-finite or absurd attitude {vals}")
            return
        self._att = (*vals, self._clock.now())

    def _on_gimbal_attitude(self, a: Any) -> None:
        self._arrived("gimbal_attitude")
        e = getattr(a, "euler_angle_forward", None)
        vals = (getattr(e, "roll_deg", math.nan), getattr(e, "pitch_deg", math.nan),
                getattr(e, "yaw_deg", math.nan))
        try:
            vals = tuple(float(v) for v in vals)
        except (TypeError, ValueError):
            vals = (math.nan,) * 3
        if not all(math.isfinite(v) and abs(v) <= 360.0 for v in vals):
            self._drop_telemetry("gimbal attitude", f"non-finite gimbal attitude {vals}")
            return
        self._gimbal_att = (*vals, self._clock.now())

    def _on_home(self, h: Any) -> None:
        self._arrived("home")
        vals = tuple(float(getattr(h, k, math.nan)) for k in (
            "latitude_deg", "longitude_deg", "absolute_altitude_m", "local_north_m",
            "local_east_m", "local_down_m"))
        if not all(math.isfinite(v) for v in vals[:3]):
            self._drop_telemetry("home", f"non-finite home {vals}")
            return
        changed = vals != self._home
        self._home = vals
        if changed:
            self._publish()

    def _on_status_text(self, st: Any) -> None:
        text = str(getattr(st, "text", "")).strip()
        kind = getattr(getattr(st, "type", None), "name", "INFO")
        self._last_text = (time.monotonic(), text)
        self._emit(EventKind.STATUS_TEXT, f"{kind}: {text}")

    def _on_raw_heartbeat(self, msg: Any) -> None:
        """The autopilot's HEARTBEAT as MavlinkDirect decodes it (JSON fields)."""
        if getattr(msg, "component_id", 0) != _COMP_AUTOPILOT or \
                getattr(msg, "system_id", 0) != self.system_id:
            return
        try:
            f = json.loads(msg.fields_json)
            hb = (int(f["custom_mode"]), int(f["base_mode"]), int(f["system_status"]))
        except (ValueError, KeyError, TypeError):
            return
        self._raw_hb = hb
        failsafe = hb[2] == MAV_STATE_CRITICAL
        if failsafe != self._failsafe:
            self._failsafe = failsafe
            if failsafe:
                t, text = self._last_text
                why = f" ({text})" if time.monotonic() - t < _FAILSAFE_TEXT_S and text else ""
                self._emit(EventKind.FAILSAFE, f"the vehicle reports a failsafe{why}")
            else:
                self._emit(EventKind.FAILSAFE_CLEARED, "the vehicle reports no failsafe")
        self._update_mode()

    def _on_raw_ack(self, msg: Any) -> None:
        if getattr(msg, "system_id", 0) != self.system_id:
            return
        try:
            f = json.loads(msg.fields_json)
            self._acks.append((time.monotonic(), int(f["command"]), int(f["result"])))
        except (ValueError, KeyError, TypeError):
            return
        self._ack_event.set()

    def _on_raw_param(self, msg: Any) -> None:
        """A PARAM_VALUE: an answer to the link's own reads (recorded), or PX4 sending
        out a changed value (PARAM_CHANGED, when it differs from the last one known)."""
        if getattr(msg, "system_id", 0) != self.system_id or \
                getattr(msg, "component_id", 0) != _COMP_AUTOPILOT:
            return
        try:
            f = json.loads(msg.fields_json)
            name = str(f["param_id"]).split("\x00", 1)[0]
            value = decode_param_value(float(f["param_value"]), int(f["param_type"]))
        except (ValueError, KeyError, TypeError):
            return
        if value is None or not name:
            return
        old = self._params_known.get(name)
        self._params_known[name] = value
        if self._param_reads > 0 or old == value:
            return              # an answer to a read, or the same value again
        self._emit(EventKind.PARAM_CHANGED, f"{name} = {value:g}"
                   + (f" (was {old:g})" if old is not None else ""), (name, value))

    async def _ack_result(self, command: int, since_mono: float) -> int | None:
        """The result of the last COMMAND_ACK for `command` seen since `since_mono`,
        waiting up to _ACK_WAIT_S for it; None if none was seen."""
        deadline = time.monotonic() + _ACK_WAIT_S
        while True:
            for t, cmd, result in reversed(self._acks):
                if cmd == command and t >= since_mono:
                    return result
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            self._ack_event.clear()
            try:
                async with asyncio.timeout(left):
                    await self._ack_event.wait()
            except TimeoutError:
                return None

    # snapshots go out with every position update, and on any change of these, so that
    # waits on them work without position telemetry (GPS lost)

    def _on_armed(self, armed: bool) -> None:
        changed = bool(armed) != self._armed
        self._armed = bool(armed)
        if changed:
            self._publish()

    def _on_in_air(self, in_air: bool) -> None:
        changed = bool(in_air) != self._in_air
        self._in_air = bool(in_air)
        if changed:
            self._publish()

    def _on_health(self, h: Any) -> None:
        health = Health(h.is_gyrometer_calibration_ok, h.is_accelerometer_calibration_ok,
                        h.is_magnetometer_calibration_ok, h.is_local_position_ok,
                        h.is_global_position_ok, h.is_home_position_ok, h.is_armable)
        changed = health != self._health
        self._health = health
        if changed:
            self._publish()

    def _on_mode(self, m: Any) -> None:
        self._mavsdk_mode = FlightMode.from_name(getattr(m, "name", str(m)))
        self._update_mode()

    def _update_mode(self) -> None:
        """The mode: from the raw HEARTBEAT as PX4 means it when the link has one,
        else MAVSDK's name for it."""
        if self._raw_hb is not None:
            custom, base, status = self._raw_hb
            mode = px4_flight_mode(custom, base, status, self._health.local_position_ok)
        else:
            mode = self._mavsdk_mode
        self._mode_rx_mono = time.monotonic()
        changed = mode is not self._mode
        self._mode = mode
        if changed:
            self._emit(EventKind.MODE_CHANGED, mode.value)  # publishes a snapshot too
        if self._offboard_state != OffboardState.ACTIVE:
            return
        if mode == FlightMode.OFFBOARD:
            self._seen_offboard = True
        elif self._seen_offboard:
            why = " (failsafe)" if self._failsafe else ""
            self._vehicle_left_offboard(f"vehicle switched to {mode.value}{why}")

    def _vehicle_left_offboard(self, reason: str) -> None:
        with self._lock:
            if self._offboard_state != OffboardState.ACTIVE:
                return
            self._offboard_state = OffboardState.LEFT_BY_VEHICLE
            self._offboard_reason = reason
        self._watchdog.disarm()
        # no hold command here: the pilot or the vehicle's failsafe has control. MAVSDK
        # goes on re-sending for up to 3 s after a start; a setpoint that reaches a PX4
        # in its offboard-loss fallback would pull it back into offboard: silence it
        self._silence_offboard()
        self._emit(EventKind.OFFBOARD_LEFT, reason)

    async def _monitor(self) -> None:
        next_rate_check = time.monotonic() + _RATE_CHECK_EVERY_S
        while True:
            await asyncio.sleep(_MONITOR_S)
            now = time.monotonic()
            if now >= next_rate_check:
                next_rate_check = now + _RATE_CHECK_EVERY_S
                if self._rates_judged and self._link_state == LinkState.CONNECTED:
                    self._check_rates()
            if self._link_state == LinkState.CONNECTED and \
                    now - self._last_rx_mono > self.link_loss_s:
                self._on_link_lost(now - self._last_rx_mono)
            if (self._offboard_state == OffboardState.ACTIVE and not self._seen_offboard
                    and now - self._offboard_started_mono > _OFFBOARD_CONFIRM_S):
                self._vehicle_left_offboard("vehicle never reported OFFBOARD after start")
            if self._cleanup_after_restore and self._link_state == LinkState.CONNECTED \
                    and self._mode_rx_mono > self._restored_mono:
                self._cleanup_after_restore = False
                # MAVSDK's re-sending was silenced at the loss. A vehicle that a fresh
                # heartbeat still shows in OFFBOARD (a COM_OF_LOSS_T longer than the
                # link loss) flies its last setpoint: stop it, MAVSDK's stop puts it in
                # Hold. One that left offboard (PX4's offboard-loss failsafe) is left
                # alone: a Hold sent now could land after the mission's own return or
                # land command (a race seen in CI: the vehicle ended in HOLD instead of
                # RETURN_TO_LAUNCH); the mode known before the restore is stale, so
                # only a heartbeat received after it decides. Offboard is not resumed:
                # the mission decides.
                if self._mode != FlightMode.OFFBOARD:
                    continue
                try:
                    await self._call("offboard stop after link loss", self._offboard_stop_raw())
                except LinkError as exc:
                    log.warning("could not stop offboard after link restore: %s", exc)

    def _on_link_lost(self, silent_s: float) -> None:
        self._link_state = LinkState.LOST
        with self._lock:
            was_active = self._offboard_state == OffboardState.ACTIVE
            if was_active:
                self._offboard_state = OffboardState.LINK_LOST
                self._offboard_reason = f"link lost after {silent_s:.1f} s of silence"
        if was_active:
            self._watchdog.disarm()
            self._cleanup_after_restore = True
            self._silence_offboard()
        self._emit(EventKind.LINK_LOST, f"no telemetry for {silent_s:.1f} s")

    def _silence_offboard(self) -> None:
        """Stop MAVSDK re-sending the last setpoint without commanding a mode: its
        offboard plugin is replaced (destroying it stops the re-sending, offboard_impl.cpp
        deinit). PX4 then acts on its own offboard loss, and a setpoint re-sent after the
        link comes back cannot pull it into offboard again."""
        if self._system is None:
            return
        with self._lock:
            old, self._offboard = self._offboard, OffboardAsync(self._system)
        if old is not None:
            try:
                old.destroy()
            except MavsdkError as exc:
                log.warning("could not silence the offboard setpoints: %s", exc)
        log.info("MAVSDK's offboard setpoints silenced (no mode command)")

    def _on_link_restored(self) -> None:
        self._restored_mono = time.monotonic()
        self._link_state = LinkState.CONNECTED
        self._emit(EventKind.LINK_RESTORED, f"vehicle back in {self._mode.value}")

    def _publish(self) -> None:
        snap = Telemetry(
            self._clock.now(), *self._pvn, *self._pos,
            self._heading_deg, self._mode, self._armed, self._in_air, self._health,
            self._link_state, self._offboard_state, self._pvn_t_s, *self._att,
            *self._gimbal_att, *self._home, self._failsafe)
        self._latest = snap
        for q in self._tel_queues:
            if q.full():
                q.get_nowait()
            q.put_nowait(snap)

    # ------------------------------------------------------------------ telemetry API

    def latest(self) -> Telemetry | None:
        """The last telemetry snapshot, or None before any arrived."""
        return self._latest

    @staticmethod
    async def _subscribe(queues: set[asyncio.Queue], maxsize: int) -> AsyncIterator[Any]:
        """A subscriber's queue in `queues` (the publisher fans out to each); yields
        until the link puts None on close."""
        q: asyncio.Queue = asyncio.Queue(maxsize=maxsize)
        queues.add(q)
        try:
            while (item := await q.get()) is not None:
                yield item
        finally:
            queues.discard(q)

    def telemetry(self) -> AsyncIterator[Telemetry]:
        """Telemetry snapshots as they come (the newest only, if the reader is slow);
        ends when the link closes."""
        return self._subscribe(self._tel_queues, 1)

    def events(self) -> AsyncIterator[LinkEvent]:
        """Link events from now on; ends when the link closes."""
        return self._subscribe(self._event_queues, 0)

    async def wait_for(self, predicate: Callable[[Telemetry], bool], timeout_s: float,
                       what: str) -> Telemetry:
        """The first snapshot satisfying `predicate`; `LinkError` after `timeout_s`."""
        self._require()
        if self._latest is not None and predicate(self._latest):
            return self._latest

        async def waiter() -> Telemetry:
            async for snap in self.telemetry():
                if predicate(snap):
                    return snap
            raise NotConnectedError(f"link closed while waiting for {what}")

        try:
            return await asyncio.wait_for(waiter(), timeout_s)
        except TimeoutError:
            raise LinkError(f"timed out after {timeout_s:g} s waiting for {what}") from None

    async def wait_healthy(self, timeout_s: float = 10.0) -> None:
        """Wait until the vehicle is armable with local, global and home position; then,
        with rates asked at connect, judge the telemetry rates (`verify_rates`)."""
        try:
            await self.wait_for(lambda t: t.health.ok_to_fly, timeout_s, "health")
        except LinkError:
            raise HealthTimeoutError(
                f"vehicle not healthy after {timeout_s:g} s: failing "
                f"{', '.join(self._health.failing()) or 'nothing reported'}") from None
        if self.rates is not None:
            await self.verify_rates()

    async def verify_rates(self) -> dict[str, float]:
        """Measure the rates over `rates.window_s` after the request and judge them:
        `TelemetryRateError` when LOCAL_POSITION_NED arrives below
        `rates.min_position_velocity_ned_hz` (the mission cannot fly on it), a
        TELEMETRY_RATE_LOW event for any stream below `warn_fraction` of its asked rate.
        Returns the measured rates (Hz)."""
        self._require()
        r = self.rates or TelemetryRates()
        # a full window after the request and after the first position (a vehicle that
        # booted meanwhile sends none before its fix)
        since = max(self._rates_requested_mono,
                    self._first_arrival.get("position_velocity_ned", -math.inf))
        wait = since + r.window_s - time.monotonic() if math.isfinite(since) else r.window_s
        if wait > 0:
            await asyncio.sleep(wait)
        rates = self.measured_rates_hz(r.window_s)
        self._rates_judged = True
        pv = rates.get("position_velocity_ned", 0.0)
        if pv < r.min_position_velocity_ned_hz:
            refused = self.rate_results.get("position_velocity_ned", "not asked")
            raise TelemetryRateError(
                f"LOCAL_POSITION_NED arrives at {pv:.1f} Hz, below the "
                f"{r.min_position_velocity_ned_hz:g} Hz the mission needs (asked "
                f"{r.position_velocity_ned_hz:g} Hz: {refused}); the link cannot carry the "
                f"telemetry, or the vehicle ignores the rate request", rates)
        self._check_rates(rates)
        return rates

    def _check_rates(self, rates: dict[str, float] | None = None) -> None:
        r = self.rates or TelemetryRates()
        rates = rates if rates is not None else self.measured_rates_hz(r.window_s)
        asked = {"position_velocity_ned": r.position_velocity_ned_hz,
                 "position": r.position_hz, "attitude": r.attitude_hz}
        if math.isfinite(self._gimbal_att[3]):   # a gimbal has reported
            asked["gimbal_attitude"] = r.gimbal_attitude_hz
        for name, want in asked.items():
            got = rates.get(name, 0.0)
            low = got < r.warn_fraction * want
            if low and name not in self._rates_low:
                self._rates_low.add(name)
                self._emit(EventKind.TELEMETRY_RATE_LOW,
                           f"{name} at {got:.1f} Hz, asked {want:g} Hz")
            elif not low:
                self._rates_low.discard(name)

    # ------------------------------------------------------------------ commands

    def _require(self) -> None:
        if self._mavsdk is None or self._action is None:
            raise NotConnectedError("the link is not connected")

    async def _call(self, what: str, aw: Awaitable[T], offboard: bool = False) -> T:
        # the MAVSDK call runs on in its thread whatever happens here: it is tracked
        # (close waits for it) and never cancelled, and its late result is collected
        fut = asyncio.ensure_future(aw)
        self._inflight.add(fut)
        fut.add_done_callback(self._inflight.discard)
        fut.add_done_callback(_collect_late)
        # (a caller that is cancelled here leaves the call running and tracked)
        done, _ = await asyncio.wait({fut}, timeout=self.command_timeout_s)
        if not done:
            err = CommandTimeoutError(what, "TIMEOUT",
                                      f"no answer in {self.command_timeout_s:g} s")
            err.call_running = True
            raise err
        try:
            return fut.result()
        except MavsdkError as exc:
            raise _translate(what, exc, offboard) from exc

    async def _call_again(self, what: str, make: Callable[[], Awaitable[Any]],
                          took_effect: Callable[[], bool], *,
                          effect_confirms: bool) -> None:
        """`_call(what, make())`, sent again after MAVSDK's own TIMEOUT, `command_retries`
        times, while the telemetry does not show it `took_effect()`: on a lossy radio
        the command was lost. A vehicle that shows it done got the command, and its
        answer was lost or is late; sent again, a late answer to the first would pass for
        the answer to the second (MAVSDK matches answers by command): the ack_delay_start
        fault took off on a link whose every answer came seconds late. So then it is
        never sent again: with `effect_confirms` (the takeoff, after an answered arm) the
        telemetry confirms it; without (the arm, the first command) it raises, and the
        flight ends on the ground. A call still running past the link's deadline is not
        doubled: that raises."""
        tries = self.command_retries + 1
        for attempt in range(1, tries + 1):
            try:
                await self._call(what, make())
                return
            except CommandTimeoutError as exc:
                if exc.call_running:
                    raise
                if took_effect():
                    if effect_confirms:
                        log.warning("%s: no answer, but the vehicle shows it done", what)
                        return
                    raise CommandTimeoutError(
                        what, "TIMEOUT", "the vehicle did it but did not answer: its "
                        "answers are lost or late, and no command can be confirmed") from exc
                if attempt == tries:
                    if attempt == 1:
                        raise
                    raise CommandTimeoutError(what, "TIMEOUT",
                                              f"no answer to {attempt} tries") from exc
                log.warning("%s: no answer (try %d of %d), sending it again", what,
                            attempt, tries)

    def _armed_now(self) -> bool:
        return self._armed

    def _taking_off(self) -> bool:
        """The takeoff arrived: PX4 is in TAKEOFF (or already climbed out and holds)."""
        tel = self._latest
        return tel is not None and tel.armed and (
            tel.flight_mode == FlightMode.TAKEOFF
            or (tel.in_air and tel.flight_mode == FlightMode.HOLD))

    async def arm(self) -> None:
        self._require()
        act = self._action
        assert act is not None
        await self._call_again("arm", act.arm, self._armed_now, effect_confirms=False)

    async def disarm(self) -> None:
        self._require()
        await self._call("disarm", self._action.disarm())  # type: ignore[union-attr]

    async def takeoff(self, altitude_m: float) -> None:
        """Take off to `altitude_m` above home (PX4 MIS_TAKEOFF_ALT, then NAV_TAKEOFF)."""
        self._require()
        if not (math.isfinite(altitude_m) and altitude_m > 0):
            raise ConfigError(f"takeoff altitude must be finite and > 0 m, got {altitude_m}")
        act = self._action
        assert act is not None
        alt = float(altitude_m)
        # a parameter set: sending it again is harmless
        await self._call_again("set takeoff altitude",
                               lambda: act.set_takeoff_altitude(alt), lambda: False,
                               effect_confirms=False)
        await self._call_again("takeoff", act.takeoff, self._taking_off, effect_confirms=True)

    async def hold(self) -> None:
        self._require()
        if self._offboard_state == OffboardState.ACTIVE:
            await self.stop_offboard()  # MAVSDK's stop() puts PX4 in Hold
            return
        self._end_offboard_quietly("hold commanded")
        await self._call("hold", self._action.hold())  # type: ignore[union-attr]

    async def return_to_launch(self) -> None:
        self._require()
        self._end_offboard_quietly("return commanded")
        await self._call("return to launch",
                         self._action.return_to_launch())  # type: ignore[union-attr]

    async def land(self) -> None:
        self._require()
        self._end_offboard_quietly("land commanded")
        await self._call("land", self._action.land())  # type: ignore[union-attr]

    def _end_offboard_quietly(self, reason: str) -> None:
        """Another mode is commanded: offboard ends without an extra hold command
        (MAVSDK stops re-sending by itself once the heartbeat leaves OFFBOARD)."""
        # a mode commanded by the app supersedes the clean-up after a link loss
        self._cleanup_after_restore = False
        old = self._set_offboard(OffboardState.INACTIVE, reason)
        self._watchdog.disarm()
        if old == OffboardState.ACTIVE:
            self._emit(EventKind.OFFBOARD_STOPPED, reason)

    # ------------------------------------------------------------------ offboard

    def _send_raw(self, sp: Setpoint) -> None:
        """Hand one setpoint to MAVSDK's synchronous C call (it only queues a message).

        `OffboardAsync` wraps this same call in a thread-pool hop; calling the plugin
        directly keeps the latency down and lets us hold `_lock` around it."""
        plugin = self._offboard._plugin  # type: ignore[union-attr]
        if isinstance(sp, CoreSetpoint):
            sp = to_link_setpoint(sp, self._home[5])
        if isinstance(sp, VelocitySetpoint):
            plugin.set_velocity_ned(VelocityNedYaw(sp.vel_north_m_s, sp.vel_east_m_s,
                                                   sp.vel_down_m_s, sp.yaw_deg))
        elif isinstance(sp, BodyRateSetpoint):
            plugin.set_velocity_body(VelocityBodyYawspeed(sp.forward_m_s, sp.right_m_s,
                                                          sp.down_m_s, sp.yaw_rate_deg_s))
        elif isinstance(sp, PositionSetpoint):
            plugin.set_position_ned(PositionNedYaw(sp.north_m, sp.east_m, sp.down_m,
                                                   sp.yaw_deg))
        elif isinstance(sp, PositionVelocitySetpoint):
            pos = PositionNedYaw(sp.north_m, sp.east_m, sp.down_m, sp.yaw_deg)
            vel = VelocityNedYaw(sp.vel_north_m_s, sp.vel_east_m_s, sp.vel_down_m_s, sp.yaw_deg)
            if sp.has_acceleration:
                plugin.set_position_velocity_acceleration_ned(pos, vel, AccelerationNed(
                    sp.acc_north_m_s2, sp.acc_east_m_s2, sp.acc_down_m_s2))
            else:
                plugin.set_position_velocity_ned(pos, vel)
        else:
            raise ConfigError(f"not a setpoint: {sp!r}")

    async def start_offboard(self, first: Setpoint) -> None:
        """Stream `first` for `offboard_prestream_s` (MAVSDK re-sends it at 20 Hz), then
        switch the vehicle to offboard, retrying a TEMPORARILY_REJECTED switch up to
        `offboard_retries` times `offboard_retry_s` apart; `OffboardDeniedError` when it
        stays refused (or is DENIED). The watchdog starts."""
        self._require()
        with self._lock:
            if self._offboard_state == OffboardState.ACTIVE:
                return
        try:
            self._send_raw(first)
        except MavsdkError as exc:
            raise _translate("first setpoint", exc, offboard=True) from exc
        if self.offboard_prestream_s > 0:
            await asyncio.sleep(self.offboard_prestream_s)
        try:
            attempt = 0
            while True:
                attempt += 1
                self.offboard_attempts += 1
                asked = time.monotonic()
                try:
                    # the offboard plugin may have been replaced meanwhile (a link loss)
                    with self._lock:
                        plugin = self._offboard
                    await self._call("offboard start", plugin.start(),  # type: ignore[union-attr]
                                     offboard=True)
                    break
                except OffboardDeniedError as exc:
                    result = await self._ack_result(_CMD_DO_SET_MODE, asked)
                    if result not in (None, _RESULT_TEMPORARILY_REJECTED) or \
                            attempt > self.offboard_retries:
                        why = "TEMPORARILY_REJECTED" if result == _RESULT_TEMPORARILY_REJECTED \
                            else (f"result {result}" if result is not None else exc.result)
                        raise OffboardDeniedError(
                            "offboard start", exc.result,
                            f"{why} after {attempt} attempt(s)") from exc
                    log.info("offboard switch temporarily rejected (attempt %d of %d): retry "
                             "in %.1f s", attempt, self.offboard_retries + 1,
                             self.offboard_retry_s)
                    await asyncio.sleep(self.offboard_retry_s)
                    # keep MAVSDK streaming (it gives up 3 s after the first setpoint)
                    try:
                        self._send_raw(first)
                    except MavsdkError as exc2:
                        raise _translate("first setpoint", exc2, offboard=True) from exc2
        except LinkError:
            # do not leave MAVSDK re-sending the first setpoint; the vehicle holds
            try:
                await self._call("offboard stop", self._offboard_stop_raw())
            except LinkError as exc2:
                log.warning("offboard stop after a failed start: %s", exc2)
            self._set_offboard(OffboardState.INACTIVE, "offboard start failed")
            raise
        with self._lock:
            self._offboard_state = OffboardState.ACTIVE
            self._offboard_reason = "started"
            self._seen_offboard = self._mode == FlightMode.OFFBOARD
            self._offboard_started_mono = time.monotonic()
        self._watchdog.arm()
        self._emit(EventKind.OFFBOARD_STARTED)

    async def send_setpoint(self, setpoint: Setpoint) -> None:
        """Stream one setpoint. Raises `OffboardInactiveError` unless offboard is active
        (after a watchdog hold, a link loss or a pilot takeover: never resumed here)."""
        with self._lock:
            if self._offboard_state != OffboardState.ACTIVE:
                raise OffboardInactiveError(self._offboard_state, self._offboard_reason)
            self._watchdog.feed()
            try:
                self._send_raw(setpoint)
            except MavsdkError as exc:
                raise _translate("setpoint", exc, offboard=True) from exc
        self.setpoints_sent += 1

    async def _offboard_stop_raw(self) -> None:
        await self._offboard.stop()  # type: ignore[union-attr]

    async def stop_offboard(self) -> None:
        """Stop offboard; the vehicle holds (MAVSDK's stop() commands PX4 Hold)."""
        self._require()
        old = self._set_offboard(OffboardState.INACTIVE, "stopped by the app")
        self._watchdog.disarm()
        if old != OffboardState.ACTIVE:
            return  # already ended: by the watchdog, the vehicle or a link loss
        await self._call("offboard stop", self._offboard_stop_raw(), offboard=True)
        self._emit(EventKind.OFFBOARD_STOPPED, "stopped by the app")

    def _on_watchdog(self, age_s: float) -> None:
        """Watchdog thread: the app went quiet. Stop offboard (Hold) from this thread."""
        with self._lock:
            if self._offboard_state != OffboardState.ACTIVE:
                return
            self._offboard_state = OffboardState.WATCHDOG_HOLD
            self._offboard_reason = f"no setpoint from the app for {age_s:.2f} s"
        detail = f"no setpoint for {age_s:.2f} s: offboard stopped, holding"
        try:
            self._offboard._plugin.stop()  # type: ignore[union-attr]
        except MavsdkError as exc:
            detail += f" (offboard stop failed: {exc}; commanding hold)"
            try:
                self._action._plugin.hold()  # type: ignore[union-attr]
            except MavsdkError as exc2:
                detail += f" (hold failed: {exc2})"
        loop = self._loop
        if loop is not None and not loop.is_closed():
            loop.call_soon_threadsafe(self._emit, EventKind.WATCHDOG_HOLD, detail)

    # ------------------------------------------------------------------ gimbal

    def _gimbal_plugin(self) -> Any:
        self._require()
        plugin = self._gimbal
        if plugin is None:
            from mavsdk.asyncio.plugins.gimbal import GimbalAsync
            plugin = self._gimbal = GimbalAsync(self._system)
        return plugin

    async def gimbal_ids(self, timeout_s: float = 2.0) -> list[int]:
        """The gimbals the vehicle reports (MAVLink gimbal protocol v2); [] when none is
        reported within `timeout_s` (a vehicle without a gimbal says nothing)."""
        plugin = self._gimbal_plugin()

        async def first() -> list[int]:
            async for gl in plugin.subscribe_gimbal_list():
                return [int(item.gimbal_id) for item in (gl.gimbals or [])]
            return []

        try:
            async with asyncio.timeout(timeout_s):   # (wait_for can swallow a cancel)
                return await first()
        except TimeoutError:
            return []
        except MavsdkError as exc:
            raise _translate("gimbal list", exc) from exc

    async def point_gimbal(self, gimbal_id: int, pitch_deg: float, yaw_deg: float) -> None:
        """Point a gimbal: pitch (deg, negative down) and yaw relative to the vehicle's
        nose (deg, clockwise; MAVSDK's YAW_FOLLOW mode). Takes control of it first."""
        from mavsdk.asyncio.plugins.gimbal import GimbalMode, SendMode

        if not (math.isfinite(pitch_deg) and math.isfinite(yaw_deg)):
            raise ConfigError(f"gimbal angles must be finite, got {pitch_deg}, {yaw_deg}")
        plugin = self._gimbal_plugin()
        await self._take_gimbal_control(gimbal_id)
        await self._call("gimbal angles", plugin.set_angles(
            gimbal_id, 0.0, float(pitch_deg), float(yaw_deg), GimbalMode.YAW_FOLLOW,
            SendMode.ONCE))

    async def _take_gimbal_control(self, gimbal_id: int) -> None:
        from mavsdk.asyncio.plugins.gimbal import ControlMode

        if gimbal_id in self._gimbal_controlled:
            return
        await self._call("gimbal take control",
                         self._gimbal_plugin().take_control(gimbal_id, ControlMode.PRIMARY))
        self._gimbal_controlled.add(gimbal_id)

    async def stream_gimbal(self, gimbal_id: int, pitch_deg: float, yaw_deg: float) -> None:
        """Point a gimbal continuously: pitch (deg, negative down) and yaw relative to the
        nose (deg, clockwise), sent as GIMBAL_MANAGER_SET_ATTITUDE without an ack
        (MAVSDK's SendMode.STREAM, gimbal_impl.cpp) - call it at the control rate. Takes
        control first (an acked MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, once)."""
        from mavsdk.asyncio.plugins.gimbal import GimbalMode, SendMode

        if not (math.isfinite(pitch_deg) and math.isfinite(yaw_deg)):
            raise ConfigError(f"gimbal angles must be finite, got {pitch_deg}, {yaw_deg}")
        plugin = self._gimbal_plugin()
        await self._take_gimbal_control(gimbal_id)
        try:
            # the synchronous C call only queues the message in stream mode
            plugin._plugin.set_angles(gimbal_id, 0.0, float(pitch_deg), float(yaw_deg),
                                      GimbalMode.YAW_FOLLOW, SendMode.STREAM)
        except MavsdkError as exc:
            raise _translate("gimbal angles", exc) from exc
        self.gimbal_setpoints_sent += 1

    # ------------------------------------------------------------------ parameters

    def _param_plugin(self) -> Any:
        self._require()
        if self._param is None:
            from mavsdk.asyncio.plugins.param import ParamAsync
            self._param = ParamAsync(self._system)
        return self._param

    async def read_params(self, names: Iterable[str],
                          int_names: Iterable[str] | Mapping[str, object] = ()
                          ) -> dict[str, ParamReading]:
        """Read PX4 parameters by name (MAVSDK's Param plugin, PARAM_REQUEST_READ). Each
        is read as an INT32 if it is in `int_names`, else as a float, and as the other
        type when MAVSDK says WRONG_TYPE. A parameter the vehicle does not answer comes
        back with no value and the reason (MAVSDK times out after its retries)."""
        plugin = self._param_plugin()
        ints = set(int_names)
        out: dict[str, ParamReading] = {}
        self._param_reads += 1
        try:
            await self._read_params(plugin, names, ints, out)
        finally:
            self._param_reads -= 1
        for name, r in out.items():
            if r.value is not None:
                self._params_known[name] = r.value
        return out

    async def _read_params(self, plugin: Any, names: Iterable[str], ints: set[str],
                           out: dict[str, ParamReading]) -> None:
        from mavsdk.asyncio.plugins.param import ParamError

        for name in names:
            order = ("int", "float") if name in ints else ("float", "int")
            reading = ParamReading(name, None, name in ints, "not read")
            for kind in order:
                call = plugin.get_param_int(name) if kind == "int" else \
                    plugin.get_param_float(name)
                try:
                    value = await self._call(f"read parameter {name}", call)
                except CommandError as exc:
                    cause = exc.__cause__
                    res = getattr(getattr(cause, "result", None), "name", exc.result)
                    reading = ParamReading(name, None, kind == "int", str(res))
                    if isinstance(cause, ParamError) and res == "WRONG_TYPE":
                        continue
                    break
                if isinstance(value, (int, float)) and math.isfinite(value):
                    reading = ParamReading(name, float(value), kind == "int")
                else:
                    reading = ParamReading(name, None, kind == "int", f"bad value {value!r}")
                break
            out[name] = reading

    # ------------------------------------------------------------------ close

    async def close(self) -> None:
        """Leave offboard stopped (vehicle holding) and release MAVSDK. Idempotent."""
        if self._mavsdk is None:
            return
        try:
            if self._offboard_state == OffboardState.ACTIVE and \
                    self._link_state == LinkState.CONNECTED:
                try:
                    await self.stop_offboard()
                except LinkError as exc:
                    log.warning("close: offboard stop failed: %s", exc)
                    try:
                        await self._call("hold", self._action.hold())  # type: ignore[union-attr]
                    except LinkError as exc2:
                        log.error("close: hold failed too: %s", exc2)
        finally:
            await self._teardown()

    async def _teardown(self) -> None:
        _links_watching.discard(self)
        self._watchdog.stop()
        pending = {f for f in self._inflight if not f.done()}
        if pending:
            # MAVSDK answers every command within its own timeouts (about 3 s) while it
            # lives: let the calls the app gave up on finish before destroying it
            log.info("close: waiting for %d MAVSDK call(s) still running", len(pending))
            _done, late = await asyncio.wait(pending, timeout=_CLOSE_WAIT_S)
            if late:
                log.error("close: %d MAVSDK call(s) did not return in %g s",
                          len(late), _CLOSE_WAIT_S)
        runner, self._runner = self._runner, None
        if runner is not None:
            runner.cancel()
            try:
                await runner
            except asyncio.CancelledError:
                pass
        self._link_state = LinkState.CLOSED
        for q in self._tel_queues:
            if q.full():
                q.get_nowait()
            q.put_nowait(None)
        for q in self._event_queues:
            q.put_nowait(None)
        self._telemetry = self._action = self._offboard = None
        self._gimbal = self._direct = self._param = None
        self._system = None
        m, self._mavsdk = self._mavsdk, None
        if m is not None:
            m.destroy()

    async def __aenter__(self) -> MavsdkLink:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()
