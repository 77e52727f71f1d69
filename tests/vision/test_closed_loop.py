"""Closed loop on pixels: the synthetic camera renders a marker at a known place, the real
ArUco detector finds it, the projector turns it into range and bearing; the errors must
be consistent with the stated covariance (normalised error squared, chi-square bounds)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2

from vision.camera import CameraMount, Intrinsics
from vision.detectors import ArucoDetector, ColourBlobDetector
from vision.pose import VehiclePose
from vision.projection import ProjectionNoise, Projector
from vision.synthetic import SceneSnapshot, SyntheticRenderer, SyntheticSource
from vision.types import Frame

INTR = Intrinsics.d435i_colour(640, 480)
INTR_DIST = Intrinsics(640, 480, 470.0, 470.0, 318.0, 243.0, (-0.15, 0.03, 0.0005, -0.0005, 0.0))


def _random_case(rng: np.random.Generator, proj: Projector):
    """A pose and mount with the target placed where a random central pixel looks."""
    while True:
        pose = VehiclePose(rng.uniform(-50, 50), rng.uniform(-50, 50), rng.uniform(6.0, 25.0),
                           math.radians(rng.uniform(-10, 10)), math.radians(rng.uniform(-10, 10)),
                           rng.uniform(-math.pi, math.pi))
        mount = CameraMount.from_deg(rng.uniform(-30, 30), rng.uniform(-90, -35), 0.0,
                                     stabilised=bool(rng.integers(2)))
        u, v = rng.uniform(120, 520), rng.uniform(100, 380)
        gp = proj.ground_point(u, v, pose, mount)
        if isinstance(gp, tuple) and math.hypot(gp[0] - pose.east_m, gp[1] - pose.north_m) < 40:
            return pose, mount, gp


@pytest.mark.parametrize("intr", [INTR, INTR_DIST], ids=["pinhole", "distorted"])
def test_marker_range_bearing_within_stated_covariance(intr: Intrinsics) -> None:
    rng = np.random.default_rng(2024)
    noise = ProjectionNoise()            # the defaults the mission uses
    proj = Projector(intr, noise)
    renderer = SyntheticRenderer(intr, np.random.default_rng(5), marker_size_m=1.5,
                                 noise_std=3.0, blur_sigma_px=0.6)
    det = ArucoDetector(roi_scale=0)
    nees, pix_err, misses = [], [], 0
    n_cases = 150
    for i in range(n_cases):
        pose, mount, (te, tn) = _random_case(rng, proj)
        snap = SceneSnapshot(float(i), pose, mount, te, tn, rng.uniform(-math.pi, math.pi))
        d = det.detect(Frame(snap.t_s, renderer.render(snap), "synthetic", i))
        if not d.found:
            misses += 1
            continue
        true_px = renderer.project_enu(np.array([[te, tn, 0.0]]), pose, mount)[0][0]
        pix_err.append(math.hypot(d.centre_u_px - true_px[0], d.centre_v_px - true_px[1]))
        # what the autopilot reports: the true attitude and height plus their stated noise
        noisy = VehiclePose(pose.east_m, pose.north_m,
                            pose.up_m + rng.normal(0, noise.height_std_m),
                            pose.roll_rad + rng.normal(0, noise.roll_std_rad),
                            pose.pitch_rad + rng.normal(0, noise.pitch_std_rad),
                            pose.yaw_rad + rng.normal(0, noise.yaw_std_rad))
        res = proj.project_detection(d, noisy, mount)
        assert res.valid, f"case {i}: {snap} -> {res}"
        true_l = math.hypot(te - pose.east_m, tn - pose.north_m)
        true_b = math.atan2(te - pose.east_m, tn - pose.north_m)
        e = np.array([res.range_m - true_l, math.remainder(res.bearing_rad - true_b, 2 * math.pi)])
        nees.append(float(e @ np.linalg.solve(res.cov_matrix(), e)))
    n = len(nees)
    assert misses <= 0.05 * n_cases, f"marker missed in {misses} of {n_cases} frames"
    mean = float(np.mean(nees))
    lo, hi = chi2.ppf(0.005, 2 * n) / n, chi2.ppf(0.995, 2 * n) / n
    rms_px = float(np.sqrt(np.mean(np.square(pix_err))))
    print(f"{intr}: n={n} mean NEES={mean:.3f} (99% band [{lo:.3f}, {hi:.3f}]), "
          f"centre error rms={rms_px:.3f} px max={max(pix_err):.3f} px")
    # the detector's centre error must be inside the stated pixel noise...
    assert rms_px <= noise.pixel_std_px, f"detector centre rms {rms_px:.3f} px > stated"
    # ...and the whole error consistent with the stated covariance
    assert lo <= mean <= hi, f"mean NEES {mean:.3f} outside [{lo:.3f}, {hi:.3f}]"


def test_synthetic_source_frames_and_blob_detector() -> None:
    """A moving coloured body, streamed through SyntheticSource, seen by the blob detector:
    the projected centroid stays near the truth (a box is not flat: bias below its height)."""
    intr = Intrinsics.d435i_colour(640, 480)
    t = [0.0]

    def scene() -> SceneSnapshot:
        t[0] += 0.05
        return SceneSnapshot(t[0], VehiclePose(0.0, 0.0, 30.0), CameraMount.from_deg(0, -80),
                             2.0 * t[0], 5.0, 0.3)

    renderer = SyntheticRenderer(intr, np.random.default_rng(1), target_kind="body",
                                 body_size_m=(2.0, 1.0, 0.5))
    proj = Projector(intr)
    blob = ColourBlobDetector()
    with SyntheticSource(renderer, scene) as src:
        for k in range(20):
            f = src.read()
            assert isinstance(f, Frame) and f.seq == k and f.t_s == pytest.approx(0.05 * (k + 1))
            d = blob.detect(f)
            assert d.found, d.reason
            m = proj.project_detection(d, src.last_snapshot.pose, src.last_snapshot.mount).measurement()
            true_l = math.hypot(2.0 * f.t_s, 5.0)
            assert m.valid and abs(m.range_m - true_l) < 0.5, (k, m, true_l)
    assert not isinstance(src.read(), Frame)           # closed: no frame


def test_observer_from_frame_to_measurement() -> None:
    from vision.observer import TargetObserver

    snap = SceneSnapshot(3.5, VehiclePose(10.0, -4.0, 15.0, 0.02, -0.03, 2.0),
                         CameraMount.from_deg(0, -60), 10.0 + 12.0 * math.sin(2.0),
                         -4.0 + 12.0 * math.cos(2.0), 1.0)
    renderer = SyntheticRenderer(INTR, np.random.default_rng(9), marker_size_m=1.5)
    obs = TargetObserver(ArucoDetector(), Projector(INTR))
    o = obs.observe(Frame(snap.t_s, renderer.render(snap), "synthetic", 0), snap.pose, snap.mount)
    m = o.measurement
    assert o.detection.found and m.valid and m.t_s == 3.5
    assert m.range_m == pytest.approx(12.0, abs=3 * math.sqrt(m.range_var_m2))
    assert m.bearing_rad == pytest.approx(2.0, abs=3 * math.sqrt(m.bearing_var_rad2))
    blank = Frame(3.6, np.full((480, 640, 3), 128, np.uint8), "synthetic", 1)
    m2 = obs.observe(blank, snap.pose, snap.mount).measurement
    assert not m2.valid and m2.reason == "no marker" and m2.t_s == 3.6


def test_window_search_finds_the_same_corners_as_the_whole_frame() -> None:
    """The window search after a hit (with its perimeter floor, which keeps the textured
    ground's specks out of the candidates) finds exactly the corners a search of the
    whole frame finds, frame after frame, and follows a marker moving in the image."""
    rng = np.random.default_rng(11)
    proj = Projector(INTR, ProjectionNoise())
    renderer = SyntheticRenderer(INTR, np.random.default_rng(6), marker_size_m=1.5,
                                 noise_std=3.0, blur_sigma_px=0.6)
    windowed, whole = ArucoDetector(), ArucoDetector(roi_scale=0)
    pose, mount, (te, tn) = _random_case(rng, proj)
    hits = 0
    for i in range(12):
        # the target walks 0.3 m a frame, the vehicle stands
        snap = SceneSnapshot(float(i), pose, mount, te + 0.3 * i, tn, 0.0)
        frame = Frame(snap.t_s, renderer.render(snap), "synthetic", i)
        a, b = windowed.detect(frame), whole.detect(frame)
        assert a.found == b.found, i
        if a.found:
            hits += 1
            assert np.abs(windowed.last_corners - whole.last_corners).max() < 1e-3, i
    assert hits >= 10
    assert windowed._last_box is not None     # the last searches were in the window
