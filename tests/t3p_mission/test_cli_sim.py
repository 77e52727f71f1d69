import json

import pytest

from t3p_mission.cli import main
from tests.conftest import DATA_DIR


def run_cli(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_simulate_json_has_section4_keys(capsys):
    from planner.metrics import METRIC_KEYS
    rc, out, err = run_cli(capsys, "simulate", "--scenario", "straight", "--planner", "lgvf",
                           "--profile", "multicopter", "--duration", "30", "--json")
    assert rc == 0, err
    obj = json.loads(out)
    assert set(METRIC_KEYS) <= set(obj)
    assert obj["planner"] == "lgvf" and obj["simulated_s"] == pytest.approx(30.0)


@pytest.mark.parametrize("argv,match", [
    (["simulate", "--scenario", "nope"], "invalid choice"),
    (["simulate"], "required"),
    (["simulate", "--scenario", "straight", "--duration", "-5"], "duration"),
    (["simulate", "--target-track", "/no/such/file.csv"], "not found"),
    (["simulate", "--scenario", "straight", "--planner", "zzz"], "invalid choice"),
    (["compare", "--planners", "zzz"], "unknown planner"),
    (["frobnicate"], "invalid choice"),
    (["simulate", "--scenario", "straight", "--planner", "side-vf", "--side", "sideways"],
     "not understood"),
    (["simulate", "--scenario", "straight", "--planner", "ctppa", "--side", "sw"],
     "cannot keep a viewing side"),
    (["compare", "--planners", "lgvf", "--side", "north-north"], "not understood"),
    (["compare", "--planners", "lgvf", "--seed", "0,x"], "seeds must be integers"),
])
def test_bad_input_exits_2_with_one_line(capsys, argv, match):
    rc, out, err = run_cli(capsys, *argv)
    assert rc == 2
    assert out == ""
    assert len(err.strip().splitlines()) == 1 and match in err, err
    assert "Traceback" not in err


def test_malformed_track_file_exits_2(capsys, tmp_path):
    p = tmp_path / "bad.csv"
    p.write_text("time,x,y\n1,2,3\n")
    rc, _out, err = run_cli(capsys, "simulate", "--target-track", str(p))
    assert rc == 2 and "header" in err


def test_compare_small_suite_json(capsys, tmp_path):
    rc, out, err = run_cli(capsys, "compare", "--planners", "lgvf", "--profiles", "multicopter",
                           "--duration", "20", "--workers", "2", "--data", str(tmp_path), "--json")
    assert rc == 0, err
    obj = json.loads(out)
    assert [r["scenario"] for r in obj["runs"]] == sorted(r["scenario"] for r in obj["runs"])
    assert len(obj["runs"]) == 7
    assert all(r["planner"] == "lgvf" for r in obj["runs"])


@pytest.mark.skipif(not DATA_DIR.is_dir(), reason="real data folder absent")
def test_compare_uses_real_tracks_when_present(capsys):
    rc, out, err = run_cli(capsys, "compare", "--planners", "lgvf", "--duration", "10",
                           "--workers", "1", "--data", str(DATA_DIR), "--json")
    assert rc == 0, err
    names = {r["scenario"] for r in json.loads(out)["runs"]}
    assert {"gpx-car", "citr-golf-cart"} <= names


def test_simulate_with_a_side(capsys):
    """--side reaches the planner: a world side 45° from the start is where the view ends."""
    rc, out, err = run_cli(capsys, "simulate", "--scenario", "stationary", "--planner",
                           "side-vf", "--profile", "multicopter", "--side", "w",
                           "--duration", "90", "--json")
    assert rc == 0, err
    obj = json.loads(out)
    assert obj["side"] == "w" and obj["rd_in_band_frac"] >= 0.999
    assert 240.0 < obj["view_mean_deg"] < 285.0, obj["view_mean_deg"]


def test_compare_seeds_and_side_columns(capsys, tmp_path):
    """Several seeds in one run; the table shows the view spread, its centre and the
    course-relative spread; planners without a side fly their own (auto)."""
    rc, out, err = run_cli(capsys, "compare", "--planners", "lgvf,side-vf", "--profiles",
                           "multicopter", "--duration", "15", "--workers", "2", "--seed", "0,1",
                           "--side", "sw", "--data", str(tmp_path), "--json")
    assert rc == 0, err
    obj = json.loads(out)
    assert obj["seeds"] == [0, 1] and obj["side"] == "sw"
    assert len(obj["runs"]) == 2 * 2 * 7
    assert {(r["planner"], r["side"]) for r in obj["runs"]} == {("lgvf", "auto"),
                                                               ("side-vf", "sw")}
    rc, out, err = run_cli(capsys, "compare", "--planners", "side-vf", "--profiles",
                           "multicopter", "--duration", "15", "--workers", "1",
                           "--data", str(tmp_path))
    assert rc == 0, err
    header = out.splitlines()[0].split()
    assert {"view.spread", "view.mean", "crs.spread", "u.max"} <= set(header), header


@pytest.mark.parametrize("side, planner", [(None, "side-vf"), ("sw", "side-vf"),
                                            ("auto", "side-vf")])
def test_simulate_and_fly_share_their_defaults(capsys, side, planner):
    """One set of defaults: simulate flies what fly flies when neither is told; a side
    asked for, without a planner, flies the planner that keeps one."""
    import argparse

    from t3p_mission.commands import fly
    p = argparse.ArgumentParser()
    fly.add_arguments(p)
    extra = [] if side is None else ["--side", side]
    cfg = fly._config(p.parse_args(extra))
    rc, out, err = run_cli(capsys, "simulate", "--scenario", "straight", "--duration", "5",
                           "--json", *extra)
    assert rc == 0, err
    obj = json.loads(out)
    assert (obj["planner"], obj["profile"]) == (cfg.planner.name, cfg.vehicle.profile) \
        == (planner, "multicopter")


def test_a_side_in_the_configuration_flies_side_vf():
    from t3p_mission.config import config_from_dict
    assert config_from_dict({"planner": {"side": "left"}}).planner.name == "side-vf"
    assert config_from_dict({"planner": {"side": "auto"}}).planner.name == "side-vf"
    assert config_from_dict({"planner": {"name": "acs-vf"}}).planner.name == "acs-vf"
    with pytest.raises(Exception, match="planner lgvf cannot keep a viewing side"):
        config_from_dict({"planner": {"name": "lgvf", "side": "left"}})


def test_simulate_says_what_it_wrote(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, out, err = run_cli(capsys, "simulate", "--scenario", "straight", "--duration", "20",
                           "--report", "out/r.html", "--record", "out/r.mcap", "--json")
    assert rc == 0, err
    assert json.loads(out)["recording"] == "out/r.mcap"
    assert "created folder out" in err
    assert "wrote out/r.mcap" in err and "wrote out/r.html" in err, err
    assert (tmp_path / "out" / "r.html").stat().st_size > 0


def test_compare_says_when_the_recorded_tracks_are_left_out(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)                       # no ../shared/data from here
    monkeypatch.delenv("T3P_DATA", raising=False)
    rc, out, err = run_cli(capsys, "compare", "--planners", "lgvf", "--profiles",
                           "multicopter", "--duration", "5", "--workers", "1",
                           "--report", "c.html")
    assert rc == 0, err
    assert "recorded tracks are left out" in err and "wrote c.html" in err, err


@pytest.mark.parametrize("cmd", [["simulate", "--scenario", "straight"],
                                 ["compare", "--planners", "lgvf", "--workers", "1"]])
@pytest.mark.parametrize("duration", ["1e12", "inf", "0"])
def test_a_duration_that_cannot_run_is_refused(capsys, cmd, duration):
    """simulate --duration 1e12 tried to allocate 73 TiB and said so in numpy's words."""
    rc, _out, err = run_cli(capsys, *cmd, "--duration", duration)
    assert rc == 2, err
    assert err.startswith("error: --duration must be > 0 and at most 604800 s"), err
