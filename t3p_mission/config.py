"""The mission's configuration: TOML (read with `tomllib`) into frozen dataclasses.

Every parameter of a flight lives here: the vehicle and its distance band, speeds and
altitude, the planner, the camera (intrinsics and mount), the detector, the estimator,
the timeouts of each mission state, the safety envelope, what to do at the end and on an
interrupt, the recording, and the simulated scene of the built-in flight.

Loading is strict (`load_config`, `config_from_dict`): an unknown key, a value of the
wrong type or a value out of range raises `ConfigError` with the dotted key in the
message (`camera.mount.tilt_deg: ...`). Keys left out take the defaults below; vehicle
values left out (None) come from the chosen profile (`planner.models.PROFILES`).
`config/sample.toml` lists every key with its default and a comment.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from planner.control import CoreConfig
from planner.errors import BadInputError, ConfigError
from planner.estimator import EstimatorConfig
from planner.models import PROFILES, VehicleProfile
from planner.registry import DEFAULT_PLANNER, planner_names, side_params
from planner.scenarios import ALL_SCENARIOS


def _f(default: Any, *, lo: float | None = None, hi: float | None = None,
       lo_open: bool = False, choices: tuple[Any, ...] | None = None, doc: str = "") -> Any:
    """A dataclass field with its range (`lo`..`hi`, `lo_open`: lo excluded) or choices."""
    meta = {"lo": lo, "hi": hi, "lo_open": lo_open, "choices": choices, "doc": doc}
    if isinstance(default, (list, dict)):
        return field(default_factory=lambda: type(default)(default), metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(frozen=True, slots=True)
class VehicleSection:
    """The airframe and the band. None: the profile's own value."""

    profile: str = _f("multicopter", choices=tuple(sorted(PROFILES)))
    altitude_m: float | None = _f(None, lo=1.0, hi=500.0)
    d_min_m: float | None = _f(None, lo=0.0, hi=5000.0)
    d_max_m: float | None = _f(None, lo=1.0, hi=10000.0)
    cruise_speed_m_s: float | None = _f(None, lo=0.1, hi=100.0)
    max_speed_m_s: float | None = _f(None, lo=0.1, hi=100.0)
    u_max_deg_s: float | None = _f(None, lo=0.1, hi=360.0)


@dataclass(frozen=True, slots=True)
class PlannerSection:
    #: a planner of planner.registry. Default side-vf: it keeps the band and one viewing
    #: side (`side`); acs-vf holds the band orbiting the target (the view sweeps 360°);
    #: ctppa is the paper's; ctppa-plus, lgvf, mpc: the others measured
    name: str = _f(DEFAULT_PLANNER, choices=planner_names())
    #: the viewing side (planner.side), for a planner that keeps one (side-vf): auto (the
    #: side where the UAV first reaches the band), a compass point or azimuth with an
    #: optional half-width ("sw", "225±30"), relative to the target's course ("left",
    #: "right", "behind", "ahead", "course:120"), or "around" (orbit the target)
    side: str = _f("auto")
    #: control (projection + estimator + planner + setpoint) rate, Hz
    control_rate_hz: float = _f(20.0, lo=2.0, hi=100.0)
    #: planner parameters, passed to planner.registry.make_planner (checked there)
    params: dict = _f({})


@dataclass(frozen=True, slots=True)
class MountSection:
    pan_deg: float = _f(0.0, lo=-180.0, hi=180.0)
    #: tilt (deg, -90 straight down); with `gimbal`, the tilt while no target is known
    tilt_deg: float = _f(-35.0, lo=-90.0, hi=30.0)
    roll_deg: float = _f(0.0, lo=-180.0, hi=180.0)
    offset_frd_m: list = _f([0.0, 0.0, 0.0])
    #: a stabilised gimbal that the app points at the target (pitch and yaw)
    gimbal: bool = _f(True)


@dataclass(frozen=True, slots=True)
class CameraSection:
    spec: str = _f("synthetic")
    width_px: int = _f(640, lo=16, hi=8192)
    height_px: int = _f(480, lo=16, hi=8192)
    #: focal length and principal point (px); 0: from hfov_deg, centred
    fx_px: float = _f(0.0, lo=0.0, hi=1e5)
    fy_px: float = _f(0.0, lo=0.0, hi=1e5)
    cx_px: float = _f(0.0, lo=0.0, hi=1e5)
    cy_px: float = _f(0.0, lo=0.0, hi=1e5)
    #: horizontal field of view used when fx_px = 0 (RealSense D435i colour: 69 deg)
    hfov_deg: float = _f(69.0, lo=1.0, hi=179.0)
    dist: list = _f([0.0, 0.0, 0.0, 0.0, 0.0])
    #: frames a second (the synthetic camera renders at this rate)
    fps: float = _f(20.0, lo=1.0, hi=240.0)
    #: a read that takes longer is a missed frame
    frame_timeout_s: float = _f(1.0, lo=0.01, hi=30.0, lo_open=True)
    #: the synthetic camera's exposure-to-delivery time (s), as a real camera's readout
    #: and transfer take a nearly constant time: a frame rendered sooner is handed over
    #: then, a later one when rendered; at most 0.6 of a frame period; 0: when rendered
    synthetic_latency_s: float = _f(0.03, lo=0.0, hi=1.0)
    mount: MountSection = field(default_factory=MountSection)


@dataclass(frozen=True, slots=True)
class DetectorSection:
    #: aruco (a marked target), blob, or a tracker: dcf (the default one), mil
    name: str = _f("aruco", choices=("aruco", "blob", "dcf", "mil"))
    dictionary: str = _f("DICT_4X4_50")
    marker_id: int = _f(0, lo=0, hi=1000)
    #: dcf: the detector that starts the tracker and restarts it after a loss (aruco:
    #: the marker above; none: nothing does, so the tracker never starts in flight)
    acquire: str = _f("aruco", choices=("aruco", "blob", "none"))


@dataclass(frozen=True, slots=True)
class EstimatorSection:
    accel_std_m_s2: float = _f(1.5, lo=0.0, hi=50.0, lo_open=True)
    stale_after_s: float = _f(0.5, lo=0.0, hi=60.0, lo_open=True)
    reset_after_s: float = _f(30.0, lo=0.0, hi=3600.0, lo_open=True)


@dataclass(frozen=True, slots=True)
class TimeoutsSection:
    connect_s: float = _f(15.0, lo=0.1, hi=600.0)
    health_s: float = _f(15.0, lo=0.1, hi=600.0)
    #: a fixed wing climbs to 120 m at 3 m/s: 40 s and more
    takeoff_s: float = _f(90.0, lo=1.0, hi=600.0)
    #: give up (finish) when no target was seen this long after takeoff
    acquire_s: float = _f(60.0, lo=1.0, hi=3600.0)
    #: no detection used for this long: the target is lost (start coasting)
    lost_after_s: float = _f(1.0, lo=0.05, hi=60.0)
    #: coast on the estimator's prediction this long after losing the target
    coast_s: float = _f(3.0, lo=0.0, hi=600.0)
    #: lost for this long (from losing it): return to launch
    lost_timeout_s: float = _f(20.0, lo=0.1, hi=3600.0)
    #: the link's own setpoint watchdog (the app went quiet: hold)
    watchdog_s: float = _f(0.5, lo=0.05, hi=10.0)
    #: no telemetry for this long: the link is lost
    link_loss_s: float = _f(1.5, lo=0.1, hi=30.0)
    #: in offboard, no vehicle position for this long while the link is up (a GPS or
    #: estimator failure): stop commanding velocities from an old pose and land (hold
    #: and return need a position). Longer than link_loss_s: a link loss stops the
    #: positions too, and must be told apart first
    position_stale_s: float = _f(2.0, lo=0.2, hi=60.0)
    #: wait for the vehicle to come back after a link loss, then give up
    link_restore_s: float = _f(10.0, lo=0.0, hi=600.0)


@dataclass(frozen=True, slots=True)
class SafetySection:
    """The envelope; leaving it means return to launch. None: from the profile (geofence
    max(300 m, 4 D_max), altitudes min(5 m, alt/2) .. max(60 m, 2 alt), speed 1.5 v_max)."""

    #: horizontal distance from home beyond which the app returns to launch
    geofence_radius_m: float | None = _f(None, lo=1.0, hi=100000.0)
    #: altitude limits (m above home) while tracking
    min_altitude_m: float | None = _f(None, lo=0.0, hi=1000.0)
    max_altitude_m: float | None = _f(None, lo=1.0, hi=10000.0)
    #: ground speed above which the app returns to launch (setpoints stay below it)
    max_speed_m_s: float | None = _f(None, lo=0.1, hi=200.0)
    #: how long the envelope may be left before returning (a spike is not an excursion)
    grace_s: float = _f(0.5, lo=0.0, hi=60.0)
    #: PX4 parameters whose refused preflight verdict the operator accepts by name (e.g.
    #: ["COM_OBL_RC_ACT"]): `fly` then takes off anyway (see `python -m t3p_mission
    #: preflight`)
    preflight_accept: list[str] = _f([])


@dataclass(frozen=True, slots=True)
class Envelope:
    """The resolved safety envelope (every value set)."""

    geofence_radius_m: float
    min_altitude_m: float
    max_altitude_m: float
    max_speed_m_s: float
    grace_s: float


@dataclass(frozen=True, slots=True)
class MissionSection:
    #: at the end of the flight: return to launch, land where it is, or hold
    finish: str = _f("return", choices=("return", "land", "hold"))
    #: on Ctrl-C or SIGTERM: hold or return
    on_interrupt: str = _f("hold", choices=("hold", "return"))
    #: tracking altitude hold: vertical velocity per metre of altitude error (1/s)
    altitude_gain_1_s: float = _f(0.5, lo=0.0, hi=10.0, lo_open=True)
    #: wait at the end for the vehicle to confirm return/land/hold (s)
    finish_confirm_s: float = _f(3.0, lo=0.0, hi=120.0)


@dataclass(frozen=True, slots=True)
class RecordingSection:
    #: camera frames kept in the recording as JPEG, at most this often (0: none); at
    #: 1 Hz, 640x480, quality 75, the synthetic camera's noisy frames add 2.8 MB a
    #: minute (about 46 kB each)
    frame_rate_hz: float = _f(1.0, lo=0.0, hi=60.0)
    #: frames wider than this are scaled down before they are recorded
    frame_max_width_px: int = _f(640, lo=16, hi=8192)
    #: JPEG quality of the recorded frames (1-100)
    frame_jpeg_quality: int = _f(75, lo=1, hi=100)
    #: default folder for timestamped recordings
    folder: str = _f("recordings-out")


@dataclass(frozen=True, slots=True)
class SimSection:
    """The simulated scene: the target of the built-in flight (and of `--camera
    synthetic` against any vehicle)."""

    scenario: str = _f("straight", choices=ALL_SCENARIOS)
    #: a CSV/GPX target track instead of the scenario ("" = use the scenario)
    target_track: str = _f("")
    seed: int = _f(0, lo=0, hi=2**31 - 1)
    #: where the target stands until tracking starts (HPCS m from home); None: straight
    #: ahead (north) at the band's centre (D_min + D_max) / 2
    target_east_m: float = _f(0.0, lo=-1e5, hi=1e5)
    target_north_m: float | None = _f(None, lo=-1e5, hi=1e5)
    #: the track's initial heading is turned by this (deg from north, clockwise)
    target_heading_deg: float = _f(45.0, lo=-360.0, hi=360.0)
    #: the marker's black square (m): a filming target wears a big one
    marker_size_m: float = _f(3.0, lo=0.05, hi=50.0)
    #: sensor noise of the synthetic camera (grey levels, 1 sigma)
    noise_std: float = _f(2.0, lo=0.0, hi=50.0)
    #: foliage hides the target from the synthetic camera for `occlusion_s` seconds (0:
    #: never) from `occlusion_start_s` after the target starts to move (when offboard
    #: starts), to check losing and re-acquiring it
    occlusion_start_s: float = _f(0.0, lo=0.0, hi=86400.0)
    occlusion_s: float = _f(0.0, lo=0.0, hi=3600.0)
    #: heartbeat of the built-in vehicle (Hz): 5-10 Hz shortens every MAVSDK wait
    heartbeat_hz: float = _f(5.0, lo=0.5, hi=50.0)


@dataclass(frozen=True, slots=True)
class MissionConfig:
    vehicle: VehicleSection = field(default_factory=VehicleSection)
    planner: PlannerSection = field(default_factory=PlannerSection)
    camera: CameraSection = field(default_factory=CameraSection)
    detector: DetectorSection = field(default_factory=DetectorSection)
    estimator: EstimatorSection = field(default_factory=EstimatorSection)
    timeouts: TimeoutsSection = field(default_factory=TimeoutsSection)
    safety: SafetySection = field(default_factory=SafetySection)
    mission: MissionSection = field(default_factory=MissionSection)
    recording: RecordingSection = field(default_factory=RecordingSection)
    sim: SimSection = field(default_factory=SimSection)

    def __post_init__(self) -> None:
        _cross_check(self)

    # --- derived objects ---------------------------------------------------------------

    def profile_values_set(self) -> list[str]:
        """The keys ("vehicle.d_min_m", "safety.max_altitude_m", ...) this configuration
        sets that otherwise come from the profile (the fields whose default is None)."""
        return [f"{name}.{f.name}" for name, sec in (("vehicle", self.vehicle),
                                                     ("safety", self.safety))
                for f in dataclasses.fields(sec)
                if f.default is None and getattr(sec, f.name) is not None]

    def profile(self) -> VehicleProfile:
        """The vehicle profile with this configuration's band, speeds and altitude."""
        v = self.vehicle
        base = PROFILES[v.profile]
        kw: dict[str, Any] = {}
        for name in ("altitude_m", "d_min_m", "d_max_m", "cruise_speed_m_s", "max_speed_m_s"):
            val = getattr(v, name)
            if val is not None:
                kw[name] = float(val)
        if v.u_max_deg_s is not None:
            kw["u_max_rad_s"] = math.radians(v.u_max_deg_s)
        if not base.can_hover and "cruise_speed_m_s" in kw:   # a fixed wing holds its speed
            kw.setdefault("max_speed_m_s", kw["cruise_speed_m_s"])
            kw["min_speed_m_s"] = kw["cruise_speed_m_s"]
        try:
            return dataclasses.replace(base, **kw)
        except BadInputError as exc:
            raise ConfigError(f"vehicle: {exc}") from None

    def estimator_config(self) -> EstimatorConfig:
        e = self.estimator
        return EstimatorConfig(accel_std_m_s2=e.accel_std_m_s2, stale_after_s=e.stale_after_s,
                               reset_after_s=e.reset_after_s)

    def envelope(self) -> Envelope:
        s, p = self.safety, self.profile()
        return Envelope(
            s.geofence_radius_m if s.geofence_radius_m is not None else max(300.0, 4 * p.d_max_m),
            s.min_altitude_m if s.min_altitude_m is not None else min(5.0, 0.5 * p.altitude_m),
            s.max_altitude_m if s.max_altitude_m is not None else max(60.0, 2 * p.altitude_m),
            s.max_speed_m_s if s.max_speed_m_s is not None else 1.5 * p.max_speed_m_s,
            s.grace_s)

    @property
    def dt_s(self) -> float:
        return 1.0 / self.planner.control_rate_hz

    def core_config(self) -> CoreConfig:
        """The control core of this configuration: the planner, the timing of the
        steering states, the altitude hold, the speed bound (0.9 of the envelope's, so
        setpoints stay clear of the return it triggers) and the camera mount."""
        p, t, m = self.profile(), self.timeouts, self.camera.mount
        return CoreConfig(
            p, self.planner.name, self.planner_params(), dt_s=self.dt_s,
            estimator=self.estimator_config(), lost_after_s=t.lost_after_s,
            coast_s=t.coast_s, altitude_gain_1_s=self.mission.altitude_gain_1_s,
            speed_limit_m_s=min(p.max_speed_m_s, 0.9 * self.envelope().max_speed_m_s),
            gimbal=bool(m.gimbal), mount_pan_rad=math.radians(m.pan_deg),
            mount_tilt_rad=math.radians(m.tilt_deg))

    def planner_params(self) -> dict:
        """planner.params with planner.side for a planner that keeps one
        (planner.registry.side_params; ConfigError naming the key otherwise)."""
        try:
            return side_params(self.planner.name, self.planner.side, self.planner.params)
        except BadInputError as exc:
            raise ConfigError(f"planner.side: {exc}") from None

    def to_dict(self) -> dict:
        """Plain data (for the recording), the same shape the TOML has."""
        return dataclasses.asdict(self)


def _cross_check(c: MissionConfig) -> None:
    p = c.profile()     # raises ConfigError on an inconsistent band or speeds
    e = c.envelope()
    if e.min_altitude_m >= e.max_altitude_m:
        raise ConfigError("safety.min_altitude_m must be below safety.max_altitude_m")
    if not e.min_altitude_m <= p.altitude_m <= e.max_altitude_m:
        raise ConfigError(f"vehicle.altitude_m = {p.altitude_m:g} outside the safety altitude "
                          f"limits [{e.min_altitude_m:g}, {e.max_altitude_m:g}]")
    if p.max_speed_m_s > e.max_speed_m_s:
        raise ConfigError(f"vehicle.max_speed_m_s = {p.max_speed_m_s:g} above "
                          f"safety.max_speed_m_s = {e.max_speed_m_s:g}")
    if e.geofence_radius_m <= p.d_max_m:
        raise ConfigError(f"safety.geofence_radius_m = {e.geofence_radius_m:g} must be "
                          f"larger than the band's outer edge D_max = {p.d_max_m:g} m")
    if c.timeouts.lost_timeout_s < c.timeouts.coast_s:
        raise ConfigError("timeouts.lost_timeout_s must be at least timeouts.coast_s")
    if c.timeouts.position_stale_s <= c.timeouts.link_loss_s:
        raise ConfigError("timeouts.position_stale_s must be longer than timeouts.link_loss_s "
                          "(a link loss stops positions too)")
    if len(c.camera.mount.offset_frd_m) != 3:
        raise ConfigError("camera.mount.offset_frd_m: needs 3 numbers (forward, right, down)")
    if len(c.camera.dist) not in (0, 4, 5, 8, 12, 14):
        raise ConfigError("camera.dist: needs 0, 4, 5, 8, 12 or 14 coefficients")


# --- strict loading ------------------------------------------------------------------------

def _type_ok(value: Any, tp: Any) -> tuple[bool, Any]:
    """(ok, converted) for a TOML value against an annotation (int accepted for float)."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return True, None
        for a in args:
            if a is type(None):
                continue
            ok, conv = _type_ok(value, a)
            if ok:
                return True, conv
        return False, None
    if tp is bool:
        return isinstance(value, bool), value
    if tp is int:
        return isinstance(value, int) and not isinstance(value, bool), value
    if tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return True, float(value)
        return False, None
    if tp is str:
        return isinstance(value, str), value
    if origin is list and typing.get_args(tp) == (str,):
        if isinstance(value, list) and all(isinstance(v, str) for v in value):
            return True, [v.strip().upper() for v in value]
        return False, None
    if tp is list or origin is list:
        if isinstance(value, list) and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                           for v in value):
            return True, [float(v) for v in value]
        return False, None
    if tp is dict:
        return isinstance(value, dict), value
    return False, None


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(tp) if a is not type(None))
    if origin is list and typing.get_args(tp) == (str,):
        return "a list of strings"
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string",
            list: "a list of numbers", dict: "a table"}.get(tp, str(tp))


def _build(cls: type, data: Any, prefix: str) -> Any:
    if not isinstance(data, dict):
        raise ConfigError(f"{prefix.rstrip('.') or 'configuration'}: must be a table")
    hints = typing.get_type_hints(cls)
    flds = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(flds))
    if unknown:
        key = f"{prefix}{unknown[0]}"
        raise ConfigError(f"{key}: unknown key (known here: {', '.join(sorted(flds))})")
    kw: dict[str, Any] = {}
    for name, value in data.items():
        key = f"{prefix}{name}"
        tp = hints[name]
        if dataclasses.is_dataclass(tp):
            kw[name] = _build(tp, value, key + ".")
            continue
        ok, conv = _type_ok(value, tp)
        if not ok:
            raise ConfigError(f"{key}: must be {_type_name(tp)}, got {value!r}")
        meta = flds[name].metadata
        if isinstance(conv, float) and not math.isfinite(conv):
            raise ConfigError(f"{key}: must be finite, got {value!r}")
        if isinstance(conv, list) and not all(isinstance(v, str) or math.isfinite(v)
                                              for v in conv):
            raise ConfigError(f"{key}: every number must be finite")
        choices = meta.get("choices")
        if choices is not None and conv not in choices:
            raise ConfigError(f"{key}: must be one of {', '.join(map(str, choices))}, got {value!r}")
        if isinstance(conv, (int, float)) and not isinstance(conv, bool):
            lo, hi = meta.get("lo"), meta.get("hi")
            if lo is not None and (conv < lo or (meta.get("lo_open") and conv == lo)):
                rel = ">" if meta.get("lo_open") else ">="
                raise ConfigError(f"{key}: must be {rel} {lo:g}, got {value!r}")
            if hi is not None and conv > hi:
                raise ConfigError(f"{key}: must be <= {hi:g}, got {value!r}")
        kw[name] = conv
    return cls(**kw)


def config_from_dict(data: dict) -> MissionConfig:
    """A checked `MissionConfig` from TOML-shaped data (see the module docstring). A
    viewing side asked for without a planner named flies the default, side-vf, which
    keeps one."""
    cfg = _build(MissionConfig, data, "")
    _check_planner_params(cfg)
    return cfg


def _check_planner_params(cfg: MissionConfig) -> None:
    from planner.registry import make_planner
    params = cfg.planner_params()       # ConfigError for a bad planner.side
    try:
        make_planner(cfg.planner.name, cfg.profile(), **params)
    except BadInputError as exc:
        raise ConfigError(f"planner.params: {exc}") from None
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"planner.params: {exc}") from None


def load_config(path: str | Path | None) -> MissionConfig:
    """Read a TOML file (None: the defaults). `ConfigError` names the bad key."""
    if path is None:
        return config_from_dict({})
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise ConfigError(f"cannot read configuration {str(p)!r}: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{p}: not a text file (invalid UTF-8 at byte {exc.start})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from None
    except RecursionError:
        raise ConfigError(f"{p}: not valid TOML: nested too deeply") from None
    try:
        return config_from_dict(data)
    except ConfigError as exc:
        raise ConfigError(f"{p}: {exc}") from None


def with_overrides(cfg: MissionConfig, **sections: dict) -> MissionConfig:
    """A copy with some keys replaced, e.g. `with_overrides(c, planner={"name": "lgvf"})`;
    checked like a file."""
    data = cfg.to_dict()
    for sec, vals in sections.items():
        if sec not in data:
            raise ConfigError(f"{sec}: unknown section")
        _merge(data[sec], vals)
    return config_from_dict(data)


def _merge(dst: dict, src: dict) -> None:
    for k, v in src.items():
        if isinstance(v, dict) and isinstance(dst.get(k), dict) and k != "params":
            _merge(dst[k], v)
        else:
            dst[k] = v
