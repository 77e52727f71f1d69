"""Boundary 5: target track files (t3p_mission/tracks.py): CSV, GPX and the CITR loader.

Contract: a truncated file, a wrong header, wrong types, NaN/inf, non-monotonic or
duplicate times, random bytes or huge values give a `TrackFileError` (a BadInputError)
whose one line names the file; a track that loads is finite everywhere, its time starts
at 0 and increases, and its span and extent are bounded.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from planner.errors import TrackFileError
from t3p_mission import cli
from t3p_mission.tracks import MAX_TRACK_EXTENT_M, MAX_TRACK_SPAN_S, load_citr, load_track
from tests.fuzz._fuzz import call_contract, count, floats_any, fuzz

B = "tracks"


def check_track(tr) -> None:
    t = np.asarray(tr.t_s)
    for arr in (tr.t_s, tr.east_m, tr.north_m, tr.heading_rad, tr.speed_m_s):
        assert np.all(np.isfinite(arr)), tr.name
    assert t[0] == 0.0 and np.all(np.diff(t) > 0)
    assert t[-1] <= MAX_TRACK_SPAN_S
    assert np.max(np.abs(tr.east_m)) <= 2 * MAX_TRACK_EXTENT_M
    assert np.max(np.abs(tr.north_m)) <= 2 * MAX_TRACK_EXTENT_M


def _fmt(v) -> str:
    return repr(v) if isinstance(v, float) else str(v)


cells = st.one_of(st.floats(-1e3, 1e3).map(_fmt), floats_any().map(_fmt),
                  st.sampled_from(["", "abc", "1,2", "1e999", "-1e999", "0x10", " 7 ", "nan",
                                   "NaN", "Infinity", "1_000", "١٢"]),
                  st.text(max_size=6))


@st.composite
def csv_texts(draw) -> str:
    header = draw(st.sampled_from(["t_s,east_m,north_m", "t_s,east_m,north_m,extra",
                                   "north_m,t_s,east_m", "t,east,north", "", "t_s,east_m",
                                   "t_s;east_m;north_m", "\ufefft_s,east_m,north_m"]))
    n = draw(st.integers(0, 12))
    t = 0.0
    rows = []
    for _ in range(n):
        kind = draw(st.sampled_from(["good"] * 4 + ["bad", "dup", "back", "short", "huge"]))
        if kind == "good":
            t += draw(st.floats(0.01, 5.0))
            rows.append(f"{t!r},{draw(st.floats(-500, 500))!r},{draw(st.floats(-500, 500))!r}")
        elif kind == "dup":
            rows.append(f"{t!r},1.0,2.0")
        elif kind == "back":
            rows.append(f"{t - draw(st.floats(0.01, 10.0))!r},1.0,2.0")
        elif kind == "short":
            rows.append(f"{t + 1!r},1.0")
        elif kind == "huge":
            t2 = t + draw(st.sampled_from([1e9, 1e300, 1.0]))
            rows.append(f"{t2!r},{draw(st.sampled_from(['1e300', '1e12', '5.0']))},0")
        else:
            rows.append(",".join(draw(st.lists(cells, min_size=1, max_size=4))))
    text = "\n".join([header, *rows])
    cut = draw(st.one_of(st.none(), st.integers(0, len(text))))
    return text if cut is None else text[:cut]


@fuzz(150)
@given(text=csv_texts())
def test_csv(text: str, tmp_path: Path) -> None:
    count(B)
    p = tmp_path / "t.csv"
    p.write_bytes(text.encode("utf-8", "surrogatepass"))
    tr, err = call_contract(lambda: load_track(p), names=(str(p),))
    if err is None:
        check_track(tr)
    else:
        assert isinstance(err, TrackFileError), type(err)


@fuzz(60)
@given(raw=st.binary(max_size=300), suffix=st.sampled_from([".csv", ".gpx", ".CSV", ".txt"]))
def test_random_bytes(raw: bytes, suffix: str, tmp_path: Path) -> None:
    count(B)
    p = tmp_path / f"t{suffix}"
    p.write_bytes(raw)
    tr, err = call_contract(lambda: load_track(p), names=(str(p),))
    if err is None:
        check_track(tr)


def _gpx(points: list[tuple[str, str, str | None]], route: bool = False) -> str:
    tag = "rtept" if route else "trkpt"
    body = "".join(f'<{tag} lat="{la}" lon="{lo}">' + (f"<time>{t}</time>" if t else "")
                   + f"</{tag}>" for la, lo, t in points)
    inner = f"<rte>{body}</rte>" if route else f"<trk><trkseg>{body}</trkseg></trk>"
    return ('<?xml version="1.0"?><gpx version="1.1" creator="fuzz" '
            'xmlns="http://www.topografix.com/GPX/1/1">' + inner + "</gpx>")


@st.composite
def gpx_texts(draw) -> str:
    n = draw(st.integers(0, 8))
    pts = []
    sec = 0
    for _ in range(n):
        kind = draw(st.sampled_from(["good"] * 4 + ["badlat", "notime", "back", "dup", "junk"]))
        la, lo = 48.0 + draw(st.floats(0, 0.01)), 11.0 + draw(st.floats(0, 0.01))
        if kind != "back":
            sec += draw(st.integers(1, 30)) if kind != "dup" else 0
        else:
            sec = max(0, sec - draw(st.integers(1, 30)))
        t = f"2024-05-01T10:{sec // 60 % 60:02d}:{sec % 60:02d}Z"
        if kind == "badlat":
            la = draw(st.sampled_from(["nan", "inf", "91", "-1e300", "x", ""]))
        if kind == "notime":
            t = None
        if kind == "junk":
            t = draw(st.sampled_from(["yesterday", "2024-13-45T99:99:99Z", "0000-00-00", ""]))
        pts.append((str(la), str(lo), t))
    text = _gpx(pts, route=draw(st.booleans()))
    cut = draw(st.one_of(st.none(), st.none(), st.integers(0, len(text))))
    return text if cut is None else text[:cut]


@fuzz(100)
@given(text=gpx_texts())
def test_gpx(text: str, tmp_path: Path) -> None:
    count(B)
    p = tmp_path / "t.gpx"
    p.write_text(text, encoding="utf-8")
    tr, err = call_contract(lambda: load_track(p), names=(str(p),))
    if err is None:
        check_track(tr)
    else:
        assert isinstance(err, TrackFileError), type(err)


@fuzz(40)
@given(files=st.lists(st.lists(st.tuples(st.one_of(st.integers(0, 500).map(str), cells),
                                         cells, cells), max_size=6), min_size=1, max_size=3),
       header=st.sampled_from(["id,frame,label,x_est,y_est", "id,frame,label,x,y", ""]))
def test_citr(files, header, tmp_path: Path) -> None:
    count(B)
    paths = []
    for i, rows in enumerate(files):
        p = tmp_path / f"c{i}.csv"
        p.write_text("\n".join([header, *(f"1,{fr},cart,{x},{y}" for fr, x, y in rows)]))
        paths.append(p)
    tr, err = call_contract(lambda: load_citr(paths))
    if err is None:
        check_track(tr)
    else:
        assert isinstance(err, TrackFileError), type(err)


BAD = {
    "nan.csv": "t_s,east_m,north_m\n0,0,0\n1,nan,0\n",
    "dup.csv": "t_s,east_m,north_m\n0,0,0\n0,1,0\n1,2,0\n",
    "back.csv": "t_s,east_m,north_m\n0,0,0\n2,1,0\n1,2,0\n",
    "header.csv": "time,x,y\n0,0,0\n1,1,1\n",
    "type.csv": "t_s,east_m,north_m\n0,0,0\n1,one,0\n",
    "huge.csv": "t_s,east_m,north_m\n0,0,0\n1e300,0,0\n",
    "bytes.csv": b"\xff\xfe\x00\x01",
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_simulate_with_a_bad_track_exits_2(name: str, tmp_path: Path, capsys) -> None:
    p = tmp_path / name
    data = BAD[name]
    p.write_bytes(data if isinstance(data, bytes) else data.encode())
    rc = cli.main(["simulate", "--target-track", str(p), "--json"])
    cap = capsys.readouterr()
    assert rc == 2, (name, rc, cap.err)
    assert len(cap.err.strip().splitlines()) == 1 and str(p) in cap.err, cap.err
    assert cap.out == ""


def test_simulate_with_a_bad_track_subprocess(tmp_path: Path) -> None:
    """Once through a real process: status 2, one line, no traceback."""
    p = tmp_path / "dup.csv"
    p.write_text(BAD["dup.csv"])
    r = subprocess.run([sys.executable, "-m", "t3p_mission", "simulate", "--target-track",
                        str(p), "--json"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
