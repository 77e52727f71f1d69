"""Reports: produced for a recording and for a simulation; figures exist, are PNGs of
the right size and show something (not blank); the HTML needs no network."""

from __future__ import annotations

import base64
import json
import math
import re

import cv2
import numpy as np
import pytest

from t3p_mission.cli import main
from t3p_mission.recording import read_recording
from t3p_mission.recording.flightlog import from_recording, from_simulation
from t3p_mission.simrun import record_simulation
from t3p_mission.replay import replay
from t3p_mission.report import FIGURES, make_figures, render_html, write_report

#: The UAV's colour (#1f5fa8) in BGR, and the target's (#c62828).
UAV_BGR = (0xA8, 0x5F, 0x1F)
TARGET_BGR = (0x28, 0x28, 0xC6)


def decode_png(png: bytes) -> np.ndarray:
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    assert img is not None
    return img


def has_colour(img: np.ndarray, bgr, tol: int = 40, min_px: int = 50) -> bool:
    d = np.abs(img.astype(int) - np.array(bgr)).max(axis=2)
    return int((d <= tol).sum()) >= min_px


def check_figure(name: str, png: bytes) -> np.ndarray:
    img = decode_png(png)
    h, w = img.shape[:2]
    assert w >= 600 and h >= 250, (name, img.shape)
    non_white = (img.min(axis=2) < 240).mean()
    assert non_white > 0.03, (name, non_white)          # not blank
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 20, name
    return img


def embedded_pngs(html: str) -> list[bytes]:
    return [base64.b64decode(b) for b in re.findall(r"data:image/png;base64,([A-Za-z0-9+/=]+)",
                                                    html)]


def assert_self_contained(html: str) -> None:
    assert "http://" not in html and "https://" not in html
    assert "<script" not in html and "<link" not in html
    assert "src='data:image/png;base64," in html


@pytest.fixture(scope="module")
def rec_path(tmp_path_factory):
    p = tmp_path_factory.mktemp("rep") / "flight.mcap"
    record_simulation(p, profile="fixedwing", planner="ctppa", scenario="u-turn", duration_s=150.0)
    return p


def test_report_of_a_recording(rec_path, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)               # a missing folder is made only under the cwd
    out = tmp_path / "r.html"
    pngs = tmp_path / "png"
    assert main(["report", str(rec_path), "-o", str(out), "--png", str(pngs)]) == 0
    html = out.read_text()
    assert_self_contained(html)
    emb = embedded_pngs(html)
    assert len(emb) == len(FIGURES)
    files = sorted(pngs.glob("*.png"))
    assert {f.stem for f in files} == set(FIGURES)
    for f in files:
        img = check_figure(f.stem, f.read_bytes())
        assert f.read_bytes() in emb                  # the same figures
        if f.stem == "trajectory":
            assert has_colour(img, UAV_BGR) and has_colour(img, TARGET_BGR)
        if f.stem == "range":
            assert has_colour(img, UAV_BGR)
    # the metrics table and summary are there
    for text in ("time in band", "circles planned", "view spread p2-p98", "ctppa",
                 "Mission states and events", "TRACK",
                 "setpoints identical over 3001 periods"):
        assert text in html, text


def test_report_metrics_equal_the_replay_metrics(rec_path):
    """One definition of the metrics: the report's (from the recorded channels) and the
    replay's (from a fresh core) agree on everything but the wall-time fields."""
    rec = read_recording(rec_path)
    log = from_recording(rec)
    rm = replay(rec).runs["ctppa"].metrics
    for k, v in rm.items():
        if k.startswith("planner_step"):
            continue
        assert log.metrics[k] == v, k


def test_flight_log_geometry(rec_path):
    log = from_recording(read_recording(rec_path))
    assert log.target_source == "truth"
    assert len(log.t_s) == 3001
    assert 1 <= len(log.circles) <= log.metrics["circles"] + 1
    kinds = [k for *_, k in log.switch_points]
    assert kinds.count("leave") == len(log.transfer_paths) or not log.transfer_paths
    for c in log.circles:
        # eq. (11): R_min ≤ R ≤ (D_max - D_min)/2
        assert log.profile.min_turn_radius_m - 1e-6 <= c.radius_m <= \
            log.profile.max_circle_radius_m + 1e-6


def test_report_of_a_truncated_recording(rec_path, tmp_path):
    data = rec_path.read_bytes()
    p = tmp_path / "cut.mcap"
    p.write_bytes(data[:len(data) // 3])
    out = tmp_path / "cut.html"
    assert main(["report", str(p), "-o", str(out), "--json"]) == 0
    html = out.read_text()
    assert "yes, plotted up to the cut" in html
    for i, png in enumerate(embedded_pngs(html)):
        check_figure(str(i), png)


def test_report_of_a_recording_without_truth(rec_path, tmp_path):
    rec = read_recording(rec_path)
    rec.channels.pop("truth")
    log = from_recording(rec)
    assert log.target_source == "estimate"
    figs = make_figures(log)
    for name, png in figs.items():
        check_figure(name, png)
    assert "estimator" in render_html(log, figs)


@pytest.mark.parametrize("profile,planner,scenario", [
    ("multicopter", "ctppa", "stop-and-go"),
    # the same code on other inputs, 12 s each: behind --runslow (CI's time)
    pytest.param("fixedwing", "lgvf", "turn", marks=pytest.mark.slow),
    pytest.param("fixedwing", "mpc", "straight", marks=pytest.mark.slow)])
def test_report_of_a_simulation(tmp_path, profile, planner, scenario):
    from planner.models import get_profile
    from t3p_mission.simrun import Case, simulate_case
    case = Case(planner, profile, scenario=scenario, duration_s=120.0)
    result, _, _ = simulate_case(case, keep_statuses=True)
    log = from_simulation(result, get_profile(profile), planner=planner, title="t")
    assert log.metrics == result.metrics or all(
        log.metrics[k] == result.metrics[k] or (log.metrics[k] != log.metrics[k])
        for k in result.metrics)
    figs = write_report(log, tmp_path / "s.html", tmp_path / "png")
    for name, png in figs.items():
        img = check_figure(name, png)
        if name == "trajectory":
            assert has_colour(img, UAV_BGR) and has_colour(img, TARGET_BGR)
    assert_self_contained((tmp_path / "s.html").read_text())


def test_simulate_and_compare_report_options(tmp_path, capsys):
    out = tmp_path / "sim.html"
    assert main(["simulate", "--scenario", "turn", "--profile", "multicopter", "--duration",
                 "60", "--json", "--report", str(out)]) == 0
    json.loads(capsys.readouterr().out)              # --json still one object
    assert len(embedded_pngs(out.read_text())) == len(FIGURES)
    cmp = tmp_path / "cmp.html"
    assert main(["compare", "--profiles", "multicopter", "--planners", "ctppa,lgvf",
                 "--duration", "30", "--workers", "1", "--data", str(tmp_path),
                 "--report", str(cmp)]) == 0
    html = cmp.read_text()
    assert_self_contained(html)
    (png,) = embedded_pngs(html)
    check_figure("compare", png)
    assert html.count("<tr>") == 1 + 2 * 7          # header + 2 planners x 7 scenarios


def test_report_bad_input_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n" + b"0" * 100)
    assert main(["report", str(bad), "-o", str(tmp_path / "x.html")]) == 2
    assert main(["report", str(bad)]) == 2          # neither -o nor --png
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(e.startswith("error: ") for e in err)


# --- issue 16: reports read well -------------------------------------------------------
#
# Checked on the matplotlib objects before rendering (report.figure returns the Figure)
# and on the HTML; the last test renders the pages in a headless browser when one is
# installed.

import dataclasses  # noqa: E402
import html.parser  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
from pathlib import Path  # noqa: E402

import matplotlib.colors as mcolors  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402

from t3p_mission import report as R  # noqa: E402

SAMPLE = Path(__file__).resolve().parents[2] / "recordings" / "multicopter-ctppa-turn.mcap"


@pytest.fixture(scope="module")
def sample_log():
    """A flown recording: its states start at 0.54 s of the app's clock, its first
    control period at 9.09 s; modes acquire, circle, transfer; one event."""
    return from_recording(read_recording(SAMPLE))


@pytest.fixture
def fig_of():
    made = []

    def make(name, log):
        fig = R.figure(name, log)
        made.append(fig)
        return fig
    yield make
    for f in made:
        plt.close(f)


def shifted_recording(path, dt: float):
    """The recording with its clock moved by dt: every message time and t_s field."""
    rec = read_recording(path)

    def move(m):
        return {**m, "t_s": m["t_s"] + dt} if isinstance(m.get("t_s"), float) else m
    rec.channels = {k: [(t + dt if k not in ("config", "control_settings") else t, move(m))
                        for t, m in v] for k, v in rec.channels.items()}
    rec.raw = {k: [(t + dt, b) for t, b in v] for k, v in rec.raw.items()}
    return rec


def test_first_message_time_of_a_recording(sample_log):
    rec = read_recording(SAMPLE)
    first = min(t for k, v in rec.channels.items() if k not in ("config", "control_settings")
                for t, _ in v)
    assert sample_log.t_first_s == first == sample_log.states[0][0]
    assert sample_log.t_s[0] - first > 5.0          # the planner starts well after


@pytest.mark.parametrize("dt", [0.0, 1000.0])
def test_time_axes_start_at_the_first_message(fig_of, dt):
    log = from_recording(shifted_recording(SAMPLE, dt))
    lead = float(log.t_s[0] - log.t_first_s)         # first message to first period
    end = float(log.t_s[-1] - log.t_first_s)
    for name in ("range", "view", "heading", "cross_track"):
        fig = fig_of(name, log)
        for ax in fig.axes:
            lo, hi = ax.get_xlim()
            assert lo == 0.0 and hi == pytest.approx(end, abs=1e-6), (name, dt)
        assert "s from the recording's first message" in fig.axes[-1].get_xlabel()
    # the plotted range starts where the first period was, counted from the first message
    ax = fig_of("range", log).axes[1]
    line = next(ln for ln in ax.get_lines() if ln.get_label().startswith("range to"))
    assert float(line.get_xdata()[0]) == pytest.approx(lead, abs=1e-6)
    assert 5.0 < lead < 10.0
    # the HTML lists the states and events on the same clock: the first state at 0
    page = render_html(log, {})
    assert "t (s from the first message)" in page
    first_row = re.search(r"<th>detail</th></tr>\s*<tr><td class='num'>([0-9.]+)</td>", page)
    assert first_row and float(first_row.group(1)) == 0.0


def test_time_axis_of_a_simulation_starts_at_zero(fig_of):
    from planner.models import get_profile
    from t3p_mission.simrun import Case, simulate_case
    result, _, _ = simulate_case(Case("lgvf", "multicopter", scenario="turn", duration_s=20.0),
                                 keep_statuses=True)
    log = from_simulation(result, get_profile("multicopter"), planner="lgvf", title="t")
    log = dataclasses.replace(log, t_s=log.t_s + 500.0, t_first_s=log.t_first_s + 500.0)
    fig = fig_of("range", log)
    assert fig.axes[1].get_xlim()[0] == 0.0
    assert "first control period" in fig.axes[1].get_xlabel()


def phase_labels(labels):
    return sorted(lbl for lbl in labels if lbl.startswith(("planner phase:", "mission state:")))


def test_legends_list_only_what_occurred(sample_log, fig_of):
    modes = set(sample_log.mode)
    assert modes == {"acquire", "circle", "transfer"}
    # a state that begins after the last control period is not drawn, so not listed
    t_end = sample_log.t_s[-1]
    want = sorted({f"planner phase: {m}" for m in modes} |
                  {f"mission state: {s}" for t, s, _ in sample_log.states if t < t_end})
    for name in ("range", "view", "heading", "cross_track"):
        labels = R.legend_labels(fig_of(name, sample_log))
        assert phase_labels(labels) == want, name
        assert "planner phase: standoff" not in labels
        assert ("mission event (listed below)" in labels) == bool(sample_log.events)
    # the same flight with one mode throughout, no states and no events
    one = dataclasses.replace(sample_log, mode=np.array(["standoff"] * len(sample_log.t_s),
                                                        dtype=object), states=(), events=())
    labels = R.legend_labels(fig_of("range", one))
    assert phase_labels(labels) == ["planner phase: standoff"]
    assert not any("event" in lbl for lbl in labels)
    # trajectory: no transfer or switching entries for a flight without them
    bare = dataclasses.replace(sample_log, transfer_paths=(), switch_points=())
    labels = R.legend_labels(fig_of("trajectory", bare))
    assert not any("transfer" in lbl or "switching" in lbl or "joins" in lbl for lbl in labels)
    labels = R.legend_labels(fig_of("trajectory", sample_log))
    assert any("transfer path" in lbl for lbl in labels)
    assert any("leaves a circle" in lbl for lbl in labels)


def _grey(hex_colour: str) -> bool:
    """Near-neutral: the channels differ by less than 15 % of the range."""
    r, g, b = mcolors.to_rgb(hex_colour)
    return max(r, g, b) - min(r, g, b) < 0.15


def _hexes(artist) -> set[str]:
    fc = artist.get_facecolor()
    arr = np.atleast_2d(fc)
    return {mcolors.to_hex(c[:3]) for c in arr if len(c) >= 3 and (len(c) < 4 or c[3] > 0)}


def test_band_and_phases_are_told_apart(sample_log, fig_of):
    # the band is a neutral grey; every phase and state colour is a hue, far from it
    assert _grey(R.BAND_FILL) and _grey(R.BAND_EDGE)
    phase_colours = {**R.MODE_COLOURS, "other": R.OTHER_MODE_COLOUR}
    state_colours = {**R.STATE_COLOURS, "other": R.OTHER_STATE_COLOUR}
    for name, c in {**phase_colours, **state_colours}.items():
        assert not _grey(c), name
    mode_hex = set(phase_colours.values())
    assert len(mode_hex) == len(phase_colours)               # phases distinct from each other
    fig = fig_of("range", sample_log)
    strip, ax = fig.axes[0], fig.axes[1]
    # the plot is not shaded by phase: no phase or state colour among its patches/fills
    drawn = set()
    for a in list(ax.patches) + list(ax.collections):
        drawn |= _hexes(a)
    assert drawn.isdisjoint(mode_hex | set(state_colours.values())), drawn
    assert mcolors.to_hex(R.BAND_FILL) in drawn                # the band is there, grey
    dashed = [ln for ln in ax.get_lines() if ln.get_linestyle() == "--"
              and mcolors.to_hex(ln.get_color()) == mcolors.to_hex(R.BAND_EDGE)]
    assert len(dashed) == 2                                   # D_min and D_max
    # the phases are in the strip along the same time axis
    in_strip = set()
    for a in strip.collections:
        in_strip |= _hexes(a)
    assert {R.MODE_COLOURS[m] for m in set(sample_log.mode)} <= in_strip
    assert strip.get_xlim() == ax.get_xlim()
    labels = R.legend_labels(fig)
    band = [lbl for lbl in labels if lbl.startswith("distance band")]
    assert band and "grey" in band[0] and "dashed" in band[0]


def _inside(inner, outer, tol=0.5) -> bool:
    return (inner.x0 >= outer.x0 - tol and inner.x1 <= outer.x1 + tol and
            inner.y0 >= outer.y0 - tol and inner.y1 <= outer.y1 + tol)


def test_legends_fit_their_figures(sample_log, fig_of):
    for name in R.FIGURES:
        fig = fig_of(name, sample_log)
        fig.canvas.draw()
        r = fig.canvas.get_renderer()
        assert fig.legends, name
        for leg in fig.legends:
            assert _inside(leg.get_window_extent(r), fig.bbox), name


def compare_rows(planners=("lgvf", "side-vf", "ctppa"), scenarios=("turn", "u-turn")):
    keys = [k for k, *_ in R.METRIC_ROWS]
    return [{"profile": "multicopter", "scenario": s, "planner": p,
             **{k: 1.0 + i + 0.5 * j for k in keys}, "transfers": 0}
            for i, s in enumerate(scenarios) for j, p in enumerate(planners)]


def test_compare_legend_apart_from_the_title():
    fig = R.compare_figure(compare_rows(), "multicopter")
    try:
        fig.canvas.draw()
        r = fig.canvas.get_renderer()
        (leg,) = fig.legends
        lb, tb = leg.get_window_extent(r), fig._suptitle.get_window_extent(r)
        assert _inside(lb, fig.bbox) and _inside(tb, fig.bbox)
        assert not lb.overlaps(tb)
        for ax in fig.axes:                               # nor over a panel's title
            assert not lb.overlaps(ax.title.get_window_extent(r))
        assert sorted(t.get_text() for t in leg.get_texts()) == ["ctppa", "lgvf", "side-vf"]
        # an all-zero count panel starts at 0 (not a band around zero)
        ax = next(a for a in fig.axes if a.get_title(loc="left") == "transfers flown")
        assert ax.get_ylim()[0] == 0.0
    finally:
        plt.close(fig)


class _Tables(html.parser.HTMLParser):
    """Each <table>, with the classes of its enclosing elements."""

    def __init__(self):
        super().__init__()
        self.stack, self.tables, self.imgs = [], [], 0

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "table":
            self.tables.append([c for _, c in self.stack])
        if tag == "img":
            self.imgs += 1
        if tag not in ("img", "meta", "br"):
            self.stack.append((tag, a.get("class", "")))

    def handle_endtag(self, tag):
        while self.stack:
            if self.stack.pop()[0] == tag:
                break


def css_rules(page: str) -> dict[str, str]:
    css = re.search(r"<style>(.*?)</style>", page, re.S).group(1)
    return {sel.strip(): body for sel, body in re.findall(r"([^{}]+)\{([^}]*)\}", css)}


def assert_tables_fit(page: str) -> None:
    p = _Tables()
    p.feed(page)
    assert p.tables
    for parents in p.tables:
        assert parents and parents[-1] == "table-wrap", parents   # directly inside
    rules = css_rules(page)
    wrap = rules[".table-wrap"].replace(" ", "")
    assert "max-width:100%" in wrap and "overflow-x:auto" in wrap
    cells = rules["td,th"].replace(" ", "")
    assert "overflow-wrap:anywhere" in cells
    img = next(v for k, v in rules.items() if k.endswith("img"))
    assert "max-width:100%" in img.replace(" ", "")


def test_report_tables_fit_the_page(sample_log):
    page = render_html(sample_log, {})
    assert_tables_fit(page)


def test_compare_tables_fit_the_page(tmp_path):
    out = tmp_path / "c.html"
    R.write_compare_report(compare_rows(), out, title="t")
    page = out.read_text()
    assert_tables_fit(page)
    assert "<table class='runs'>" in page
    assert "font-size:.72em" in css_rules(page)["table.runs"].replace(" ", "")


# --- in a real browser, where one is installed ------------------------------------------

#: Chromium-family browsers (driven with --dump-dom) and Firefox (with --screenshot).
CHROMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable", "chrome",
           "microsoft-edge", "msedge")
FIREFOXES = ("firefox", "firefox-esr")
WINDOW = (1024, 768)

#: Injected into a copy of the report only (the report itself has no script): after
#: load, writes the checks into the DOM and paints a green (pass) or red (fail) corner
#: for browsers that can only take a screenshot.
PROBE = """<script>
window.addEventListener('load', function () {
  var imgs = Array.prototype.slice.call(document.images);
  var bad = imgs.filter(function (i) { return !(i.complete && i.naturalWidth > 0); });
  var r = {scrollWidth: document.documentElement.scrollWidth,
           innerWidth: window.innerWidth, images: imgs.length, broken: bad.length};
  r.ok = r.scrollWidth <= r.innerWidth && r.images > 0 && r.broken === 0;
  var pre = document.createElement('pre');
  pre.id = 't3p-probe'; pre.textContent = 'T3P-PROBE ' + JSON.stringify(r) + ' END';
  document.body.appendChild(pre);
  var d = document.createElement('div');
  d.style.cssText = 'position:fixed;left:0;top:0;width:40px;height:40px;z-index:99999;' +
                    'background:' + (r.ok ? '#00ff00' : '#ff0000');
  document.body.appendChild(d);
});
</script>"""


def find_browser():
    for name in CHROMES:
        path = shutil.which(name)
        if path:
            return "chrome", path
    for name in FIREFOXES:
        path = shutil.which(name)
        if path:
            return "firefox", path
    return None, None


def browser_check(kind: str, exe: str, page: Path, tmp: Path) -> dict:
    probe = tmp / (page.stem + "-probe.html")
    probe.write_text(page.read_text().replace("</body>", PROBE + "</body>"), encoding="utf-8")
    url = probe.resolve().as_uri()
    size = f"{WINDOW[0]},{WINDOW[1]}"
    if kind == "chrome":
        cmd = [exe, "--headless", "--disable-gpu", "--no-sandbox", "--no-first-run",
               f"--user-data-dir={tmp / 'profile'}", f"--window-size={size}",
               "--hide-scrollbars", "--virtual-time-budget=10000", "--dump-dom", url]
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        m = re.search(r"T3P-PROBE (\{.*?\}) END", out.stdout)
        assert m, f"no probe result from {exe}: {out.stderr[-500:]}"
        return json.loads(m.group(1))
    shot = tmp / (page.stem + ".png")
    cmd = [exe, "--headless", "--no-remote", "--profile", str(tmp / "ffprofile"),
           f"--window-size={size}", "--screenshot", str(shot), url]
    (tmp / "ffprofile").mkdir(exist_ok=True)
    subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    img = cv2.imread(str(shot))
    assert img is not None, f"{exe} took no screenshot"
    b, g, r = (int(x) for x in img[10, 10])
    assert (g > 200 and r < 60) or (r > 200 and g < 60), "probe corner not painted"
    return {"ok": g > 200, "from": "screenshot"}


def test_reports_in_a_headless_browser(sample_log, tmp_path):
    kind, exe = find_browser()
    if exe is None:
        pytest.skip("no headless browser installed (looked for "
                    + ", ".join(CHROMES + FIREFOXES) + " on PATH)")
    flight = tmp_path / "flight.html"
    write_report(sample_log, flight)
    cmp = tmp_path / "compare.html"
    R.write_compare_report(compare_rows(planners=("lgvf", "side-vf", "ctppa", "mpc", "acsvf"),
                                        scenarios=("turn", "u-turn", "stop-and-go",
                                                   "straight-fast")), cmp)
    for page in (flight, cmp):
        res = browser_check(kind, exe, page, tmp_path)
        assert res["ok"], (page.name, res)
        if "images" in res:
            assert res["images"] == (len(FIGURES) if page is flight else 1)
            assert res["broken"] == 0 and res["scrollWidth"] <= res["innerWidth"]


@pytest.mark.parametrize("side, want_deg", [("sw±30", 225.0), ("left", None), ("auto", None)])
def test_the_side_asked_is_shaded_where_the_view_is_plotted(fig_of, side, want_deg):
    """Issue 12: the view figure shades the sector of the side asked, the trajectory
    plane draws it about the target; a side without a sector (auto) draws none."""
    import dataclasses

    from planner.models import get_profile
    from t3p_mission.simrun import Case, simulate_case
    result, _, _ = simulate_case(Case("side-vf", "multicopter", scenario="straight",
                                      duration_s=30.0, side=side), keep_statuses=True)
    log = from_simulation(result, get_profile("multicopter"), planner="side-vf", title="t",
                          side=side)
    view = R.legend_labels(fig_of("view", log))
    traj = R.legend_labels(fig_of("trajectory", log))
    shaded = [lbl for lbl in view if lbl.startswith("the side asked")]
    drawn = [lbl for lbl in traj if lbl.startswith("the side asked")]
    if side == "auto":
        assert not shaded and not drawn
        return
    hw = 30.0 if side.endswith("30") else 40.0
    assert shaded == [f"the side asked: {side} (±{hw:g}°)"], view
    assert len(drawn) == 1, traj
    c = log.sector_centre_deg()
    if want_deg is not None:
        assert np.all(c == want_deg)
    else:
        # left of a target walking north (course 0°): seen from the west, 270°
        moving = c[np.isfinite(c)]
        assert len(moving) > 0.8 * len(c)
        assert np.all(np.abs((moving - 270.0 + 180.0) % 360.0 - 180.0) < 5.0), moving[:5]
    # the sector reaches the recording too: a recording's side is read back
    rec_side = dataclasses.replace(log, side="garbage!")
    assert not math.isfinite(rec_side.sector_half_width_deg())


def test_a_recordings_side_is_read_back(tmp_path):
    from t3p_mission.simrun import record_simulation
    p = tmp_path / "sw.mcap"
    record_simulation(p, profile="multicopter", planner="side-vf", scenario="straight",
                      duration_s=10.0, side="sw")
    log = from_recording(read_recording(p))
    assert log.side == "az:225" and log.sector_half_width_deg() == 40.0
    assert np.all(log.sector_centre_deg() == 225.0)
