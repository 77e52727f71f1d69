"""The mission configuration: the sample file is complete and loads to the defaults;
unknown keys, wrong types and out-of-range values are refused naming the key."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.errors import ConfigError
from t3p_mission.config import MissionConfig, config_from_dict, load_config, with_overrides

SAMPLE = Path(__file__).resolve().parents[2] / "config" / "sample.toml"


def _keys(cls: type, prefix: str = "") -> set[str]:
    out = set()
    for f in dataclasses.fields(cls):
        tp = f.default_factory if f.default_factory is not dataclasses.MISSING else None
        if tp is not None and dataclasses.is_dataclass(tp):
            out |= _keys(tp, f"{prefix}{f.name}.")
        else:
            out.add(prefix + f.name)
    return out


def _toml_keys(d: dict, prefix: str = "") -> set[str]:
    out = set()
    for k, v in d.items():
        if isinstance(v, dict) and k != "params":
            out |= _toml_keys(v, f"{prefix}{k}.")
        else:
            out.add(prefix + k)
    return out


#: The keys the sample shows commented out: they default to the profile's own values,
#: and a sample that set them would pin one profile's band on the other (issue 17).
PROFILE_KEYS = ("altitude_m", "d_min_m", "d_max_m", "cruise_speed_m_s", "max_speed_m_s",
                "u_max_deg_s", "geofence_radius_m", "min_altitude_m", "max_altitude_m")


def _uncommented(text: str) -> str:
    """The sample with its commented-out profile keys set (`# d_min_m = 15.0`)."""
    import re
    rx = re.compile(r"^# (%s) = (.+)$" % "|".join(PROFILE_KEYS))
    return "\n".join(rx.sub(r"\1 = \2", line) for line in text.splitlines())


def test_sample_lists_every_key_and_loads() -> None:
    data = tomllib.loads(_uncommented(SAMPLE.read_text()))
    raw = tomllib.loads(SAMPLE.read_text())
    assert not set(PROFILE_KEYS) & (set(raw["vehicle"]) | set(raw["safety"])), \
        "the sample pins a profile's values"
    # shown commented out, they are the multicopter's own values
    shown = load_config(None)
    assert config_from_dict(data).profile() == shown.profile()
    assert config_from_dict(data).envelope() == shown.envelope()
    want = _keys(MissionConfig)
    have = _toml_keys(data)
    assert want - have == set(), f"keys missing from the sample: {sorted(want - have)}"
    assert have - want == set(), f"sample keys the loader does not know: {sorted(have - want)}"
    cfg = load_config(SAMPLE)
    # the sample's values are the defaults
    d = load_config(None)
    assert cfg.profile() == d.profile()
    assert cfg.envelope() == d.envelope()
    assert cfg.planner == d.planner and cfg.camera == d.camera and cfg.timeouts == d.timeouts
    assert cfg.mission == d.mission and cfg.detector == d.detector
    assert cfg.sim == dataclasses.replace(d.sim, target_north_m=d.profile().band_centre_m)


BAD = [
    ({"camera": {"colour": 1}}, "camera.colour: unknown key"),
    ({"nonsense": {}}, "nonsense: unknown key"),
    ({"camera": {"mount": {"tilt": -30}}}, "camera.mount.tilt: unknown key"),
    ({"camera": {"mount": {"tilt_deg": "down"}}}, "camera.mount.tilt_deg: must be a number"),
    ({"camera": {"width_px": 640.5}}, "camera.width_px: must be an integer"),
    ({"camera": {"mount": {"gimbal": 1}}}, "camera.mount.gimbal: must be a boolean"),
    ({"planner": {"control_rate_hz": 0.5}}, "planner.control_rate_hz: must be >= 2"),
    ({"planner": {"control_rate_hz": 1000}}, "planner.control_rate_hz: must be <= 100"),
    ({"planner": {"name": "rrt"}}, "planner.name: must be one of"),
    ({"planner": {"params": {"bogus": 1}}}, "planner.params:"),
    ({"timeouts": {"lost_after_s": -1}}, "timeouts.lost_after_s: must be >= 0.05"),
    ({"timeouts": {"coast_s": 30.0, "lost_timeout_s": 10.0}}, "timeouts.lost_timeout_s"),
    ({"estimator": {"accel_std_m_s2": 0}}, "estimator.accel_std_m_s2: must be > 0"),
    ({"safety": {"max_speed_m_s": "fast"}}, "safety.max_speed_m_s: must be a number"),
    ({"safety": {"geofence_radius_m": 40.0}}, "safety.geofence_radius_m"),
    ({"safety": {"max_altitude_m": 10.0}}, "vehicle.altitude_m"),
    ({"vehicle": {"d_min_m": 50.0}}, "vehicle:"),
    ({"vehicle": {"profile": "blimp"}}, "vehicle.profile: must be one of"),
    ({"mission": {"finish": "crash"}}, "mission.finish: must be one of"),
    ({"camera": {"dist": [0.1, "x"]}}, "camera.dist: must be a list of numbers"),
    ({"camera": {"dist": [0.1, 0.2, 0.3]}}, "camera.dist: needs"),
    ({"camera": {"mount": {"offset_frd_m": [0, 0]}}}, "camera.mount.offset_frd_m"),
    ({"camera": {"fps": math.inf}}, "camera.fps: must be finite"),
    ({"camera": 3}, "camera: must be a table"),
]


@pytest.mark.parametrize("data,message", BAD, ids=[m for _, m in BAD])
def test_bad_values_are_refused_naming_the_key(data: dict, message: str) -> None:
    with pytest.raises(ConfigError) as ei:
        config_from_dict(data)
    assert message in str(ei.value), f"{data}: got {ei.value!s}"


def test_bad_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.toml")
    p = tmp_path / "bad.toml"
    p.write_text("[camera\nspec = 1\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(p)
    p.write_text("[timeouts]\ncoast_s = 'long'\n")
    with pytest.raises(ConfigError, match="timeouts.coast_s"):
        load_config(p)


def test_profile_values_and_overrides() -> None:
    c = config_from_dict({"vehicle": {"profile": "fixedwing"}})
    p = c.profile()
    assert (p.d_min_m, p.d_max_m, p.altitude_m) == (200.0, 600.0, 120.0)
    env = c.envelope()
    assert env.geofence_radius_m > p.d_max_m and env.max_altitude_m >= p.altitude_m
    c2 = config_from_dict({"vehicle": {"d_min_m": 10, "d_max_m": 50, "u_max_deg_s": 30}})
    assert (c2.profile().d_min_m, c2.profile().d_max_m) == (10.0, 50.0)
    assert c2.profile().u_max_rad_s == pytest.approx(math.radians(30))
    c3 = with_overrides(c2, planner={"name": "lgvf"}, sim={"scenario": "random"})
    assert c3.planner.name == "lgvf" and c3.sim.scenario == "random"
    assert c3.profile() == c2.profile()
    with pytest.raises(ConfigError, match="sim.scenario"):
        with_overrides(c2, sim={"scenario": "teleport"})


@settings(max_examples=60, deadline=None)
@given(rate=st.floats(allow_nan=True, allow_infinity=True))
def test_control_rate_range_property(rate: float) -> None:
    ok = math.isfinite(rate) and 2.0 <= rate <= 100.0
    try:
        c = config_from_dict({"planner": {"control_rate_hz": rate}})
    except ConfigError as exc:
        assert not ok, f"{rate} refused: {exc}"
        assert "planner.control_rate_hz" in str(exc)
    else:
        assert ok, f"{rate} accepted"
        assert c.dt_s == pytest.approx(1.0 / rate)


@pytest.mark.parametrize("planner, side, want", [
    ({}, None, {"side": "auto"}),                          # the default: side-vf, auto
    ({"name": "acs-vf"}, None, {}),                        # a planner without a side
    ({}, "left", {"side": "left"}),                        # a side alone: side-vf
    ({"name": "side-vf"}, "sw±30", {"side": "az:225±30"}),
    ({"name": "side-vf"}, "left", {"side": "left"}),
    ({"name": "lgvf"}, "auto", {}),                        # a planner without a side
])
def test_planner_side_reaches_the_planner(planner: dict, side: str | None, want: dict) -> None:
    sec = dict(planner)
    if side is not None:
        sec["side"] = side
    cfg = config_from_dict({"planner": sec})
    assert cfg.core_config().planner_params == want, (planner, side)


@pytest.mark.parametrize("sec, match", [
    ({"side": "sideways"}, "planner.side: side 'sideways': not understood"),
    ({"side": 225}, "planner.side: must be a string"),
    ({"name": "ctppa", "side": "sw"}, "planner.side: planner ctppa cannot keep a viewing side"),
    ({"side": "sw", "params": {"side": "ne"}}, "disagree"),
])
def test_planner_side_refused(sec: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        config_from_dict({"planner": sec})


def test_the_sample_flies_either_profile_with_its_own_band(tmp_path: Path) -> None:
    """Issue 17: `fly --config config/sample.toml --profile fixedwing` flew the fixed wing
    with the multicopter's 15-45 m band; a file that pins one profile's values is refused
    for the other, naming the keys."""
    import argparse

    from t3p_mission.commands import fly
    from t3p_mission.errors import BadInputError
    p = argparse.ArgumentParser()
    fly.add_arguments(p)
    cfg = fly._config(p.parse_args(["--config", str(SAMPLE), "--profile", "fixedwing"]))
    assert (cfg.profile().d_min_m, cfg.profile().d_max_m) == (200.0, 600.0)
    pinned = tmp_path / "mc.toml"
    pinned.write_text('[vehicle]\nprofile = "multicopter"\nd_min_m = 15.0\nd_max_m = 45.0\n')
    with pytest.raises(BadInputError, match=r"--profile fixedwing: .* sets vehicle.d_min_m, "
                                            r"vehicle.d_max_m for the multicopter"):
        fly._config(p.parse_args(["--config", str(pinned), "--profile", "fixedwing"]))
    # the same profile, or none given: the file's values are flown
    cfg = fly._config(p.parse_args(["--config", str(pinned), "--profile", "multicopter"]))
    assert cfg.profile().d_max_m == 45.0
