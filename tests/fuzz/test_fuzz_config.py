"""Boundary 3: configuration files (t3p_mission/config.py) and the CLI that reads them.

Contract: random text, random bytes, valid TOML with wrong types, unknown keys,
out-of-range or non-finite values give a `ConfigError` (a BadInputError) whose one line
names the key or the file; a configuration that loads is fully checked (every number
finite, inside its declared range). `fly --config BAD.toml` exits 2 with one line on
stderr and no traceback.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from planner.errors import ConfigError
from t3p_mission import cli
from t3p_mission.config import MissionConfig, config_from_dict, load_config
from tests.fuzz._fuzz import call_contract, count, floats_any, fuzz

B = "config"
SAMPLE = Path(__file__).resolve().parents[2] / "config" / "sample.toml"


def _schema(cls: type, prefix: str = "") -> dict[str, tuple[type, dict]]:
    """Dotted key -> (annotation, field metadata) of every leaf of MissionConfig."""
    out: dict[str, tuple[type, dict]] = {}
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            out.update(_schema(tp, f"{prefix}{f.name}."))
        else:
            out[f"{prefix}{f.name}"] = (tp, dict(f.metadata))
    return out


SCHEMA = _schema(MissionConfig)
KEYS = sorted(SCHEMA)

toml_scalars = st.one_of(floats_any(), st.integers(-2**63, 2**63 - 1), st.integers(-10**30, 10**30),
                         st.booleans(), st.text(max_size=8), st.none())
toml_values = st.recursive(
    toml_scalars,
    lambda c: st.one_of(st.lists(c, max_size=4),
                        st.dictionaries(st.text(max_size=5), c, max_size=3)),
    max_leaves=6)


@st.composite
def good_value(draw, key: str):
    """A value of the right type inside the declared range (may still fail the cross
    checks, which is fine: that is a ConfigError too)."""
    tp, meta = SCHEMA[key]
    if meta.get("choices"):
        return draw(st.sampled_from(meta["choices"]))
    lo, hi = meta.get("lo"), meta.get("hi")
    args = set(typing.get_args(tp)) or {tp}
    if int in args:
        return draw(st.integers(int(lo or 0), int(hi if hi is not None else 1000)))
    if float in args:
        return draw(st.floats(lo if lo is not None else -1e3, hi if hi is not None else 1e3,
                              exclude_min=bool(meta.get("lo_open"))))
    if bool in args:
        return draw(st.booleans())
    if list in args or typing.get_origin(tp) is list:
        return draw(st.lists(st.floats(-1, 1), min_size=3, max_size=5))
    if dict in args:
        return {}
    return draw(st.text(max_size=8))


@st.composite
def config_dicts(draw) -> dict:
    data: dict = {}
    for key in draw(st.lists(st.sampled_from(KEYS), max_size=6, unique=True)):
        sec, *rest = key.split(".")
        d = data.setdefault(sec, {})
        for part in rest[:-1]:
            d = d.setdefault(part, {}) if isinstance(d.get(part, {}), dict) else {}
        kind = draw(st.sampled_from(["good", "good", "any", "nonfinite", "unknown-key"]))
        if kind == "good":
            d[rest[-1]] = draw(good_value(key))
        elif kind == "nonfinite":
            d[rest[-1]] = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
        elif kind == "unknown-key":
            d[rest[-1] + "_typo"] = 1
        else:
            d[rest[-1]] = draw(toml_values)
    if draw(st.integers(0, 9)) == 0:        # a whole section of the wrong shape
        data[draw(st.sampled_from(sorted({k.split(".")[0] for k in KEYS})))] = draw(toml_scalars)
    return data


def check_loaded(cfg: MissionConfig) -> None:
    """Every leaf of a loaded configuration is of its type and in its range."""
    for key, (_tp, meta) in SCHEMA.items():
        v: object = cfg
        for part in key.split("."):
            v = getattr(v, part)
        if isinstance(v, float):
            assert math.isfinite(v), (key, v)
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            if meta.get("lo") is not None:
                assert v >= meta["lo"], (key, v)
            if meta.get("hi") is not None:
                assert v <= meta["hi"], (key, v)
        if meta.get("choices"):
            assert v in meta["choices"], (key, v)
    prof = cfg.profile()
    assert all(math.isfinite(getattr(prof, f.name)) for f in dataclasses.fields(prof)
               if isinstance(getattr(prof, f.name), float))


@fuzz(200)
@given(data=config_dicts())
def test_config_from_dict(data) -> None:
    count(B)
    cfg, err = call_contract(lambda: config_from_dict(data))
    if err is not None:
        assert isinstance(err, ConfigError), type(err)
    else:
        check_loaded(cfg)


@fuzz(60)
@given(params=st.dictionaries(st.sampled_from(["alpha", "gain", "horizon_s", "r_min_m",
                                               "standoff_m", "x", "k", "mu_1_s"]),
                              toml_scalars, max_size=3),
       name=st.sampled_from(["ctppa", "ctppa-plus", "lgvf", "mpc", "acs-vf"]))
def test_planner_params(params, name) -> None:
    count(B)
    _, err = call_contract(lambda: config_from_dict({"planner": {"name": name, "params": params}}))
    if err is not None:
        assert isinstance(err, ConfigError)


def _sample_lines() -> list[str]:
    return SAMPLE.read_text(encoding="utf-8").splitlines()


@fuzz(80)
@given(data=st.data())
def test_mutated_sample_toml(data, tmp_path: Path) -> None:
    """config/sample.toml with a line replaced, dropped, duplicated or cut: loads, or a
    ConfigError naming the file or a key."""
    count(B)
    lines = _sample_lines()
    i = data.draw(st.integers(0, len(lines) - 1))
    op = data.draw(st.sampled_from(["replace-value", "drop", "dup", "cut", "garbage"]))
    if op == "replace-value" and "=" in lines[i]:
        k = lines[i].split("=", 1)[0]
        lines[i] = k + "= " + data.draw(st.sampled_from(
            ["nan", "inf", "-inf", "1e999", "\"x\"", "true", "[1, \"a\"]", "{a = 1}", "-1",
             "99999999999999999999", "1979-05-27", "[]", "''", "0x7f"]))
    elif op == "drop":
        del lines[i]
    elif op == "dup":
        lines.insert(i, lines[i])
    elif op == "cut":
        lines = lines[:i] + [lines[i][: data.draw(st.integers(0, len(lines[i])))]]
    else:
        lines[i] = data.draw(st.text(max_size=20))
    p = tmp_path / "c.toml"
    p.write_text("\n".join(lines), encoding="utf-8", errors="surrogatepass") \
        if False else p.write_bytes("\n".join(lines).encode("utf-8", "surrogatepass"))
    cfg, err = call_contract(lambda: load_config(p))
    if err is None:
        check_loaded(cfg)
    else:
        assert isinstance(err, ConfigError)


@fuzz(80)
@given(raw=st.one_of(st.binary(max_size=200), st.text(max_size=200).map(str.encode),
                     st.sampled_from([b"\xff\xfe", b"\x00" * 10, b"[vehicle]\nprofile = \xff\n",
                                      b"\xef\xbb\xbf[vehicle]\n", b"[[vehicle]]\n",
                                      b"vehicle = 1\n", b"[a.b.c]\n" * 3])))
def test_random_bytes(raw: bytes, tmp_path: Path) -> None:
    count(B)
    p = tmp_path / "r.toml"
    p.write_bytes(raw)
    cfg, err = call_contract(lambda: load_config(p), names=(str(p), "."))
    if err is None:
        check_loaded(cfg)
    else:
        assert isinstance(err, ConfigError)


BAD_FILES = {
    "bytes.toml": b"\xff\xfe\x00garbage",
    "syntax.toml": b"[vehicle\nprofile = ",
    "type.toml": b"[vehicle]\naltitude_m = \"high\"\n",
    "range.toml": b"[vehicle]\naltitude_m = -5\n",
    "nan.toml": b"[estimator]\naccel_std_m_s2 = nan\n",
    "unknown.toml": b"[vehicle]\nwings = 2\n",
    "huge.toml": b"[vehicle]\naltitude_m = 1e999\n",
}


@pytest.mark.parametrize("name", sorted(BAD_FILES))
def test_fly_with_a_bad_config_exits_2(name: str, tmp_path: Path, capsys) -> None:
    count(B)
    p = tmp_path / name
    p.write_bytes(BAD_FILES[name])
    rc = cli.main(["fly", "--config", str(p), "--no-status"])
    err = capsys.readouterr().err
    assert rc == 2, (name, rc, err)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err


def test_fly_with_a_missing_config_exits_2(tmp_path: Path, capsys) -> None:
    rc = cli.main(["fly", "--config", str(tmp_path / "none.toml"), "--no-status"])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1, err


def test_fly_with_a_bad_config_subprocess(tmp_path: Path) -> None:
    """Once through a real process: status 2, one line on stderr, no traceback."""
    import subprocess
    import sys
    p = tmp_path / "bad.toml"
    p.write_bytes(b"[vehicle]\naltitude_m = nan\n")
    r = subprocess.run([sys.executable, "-m", "t3p_mission", "fly", "--config", str(p),
                        "--no-status"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.strip().splitlines() == [f"error: {p}: vehicle.altitude_m: must be finite, "
                                             f"got nan"], r.stderr
