"""Target detectors: frame in, `Detection` (box, centre, confidence, time) or "no target".

- `ArucoDetector` (default): an ArUco or AprilTag marker on the target, OpenCV's `aruco`
  (any predefined dictionary: `DICT_4X4_50` by default, `DICT_APRILTAG_36h11`, ...).
  Corners are refined to sub-pixel; the centre is the intersection of the diagonals,
  which is the exact image of the marker's centre under perspective (the mean of the
  corners is not). After a detection, the next frame is searched first in a window
  around it (`roi_scale` times the marker's box), then in the whole frame.
- `ColourBlobDetector`: the largest connected region inside an HSV range (hue may wrap
  through 0 for red); centre = the region's centroid.
- `vision.tracking.CorrelationTracker` (`dcf`, the default tracker for a target without a
  marker): KCF translation + DSST scale, with a confidence that drops when the target is
  lost and re-detection; started from a box, or by an `acquire` detector.
- `TrackerDetector`: OpenCV's MIL tracker started from a box (the baseline `dcf` beats on
  real footage: `track-eval`). CSRT and KCF are not offered: they live only in
  `opencv-contrib-python-headless`, which replaces this OpenCV rather than adding to it,
  and measured worse than `dcf` (README, "Vision on real footage").

No detector raises on a bad frame: OpenCV errors become `Detection.none(reason)`.
"""

from __future__ import annotations

import logging
import math
from typing import Protocol, runtime_checkable

import cv2
import numpy as np

from planner.errors import BadInputError
from vision.tracking import CorrelationTracker
from vision.types import Detection, Frame, frame_bgr

log = logging.getLogger(__name__)


@runtime_checkable
class Detector(Protocol):
    name: str

    def detect(self, frame: Frame) -> Detection: ...

    def reset(self) -> None: ...


def diagonal_intersection(corners: np.ndarray) -> tuple[float, float]:
    """Intersection of the diagonals 0-2 and 1-3 of a quadrilateral (4x2 pixels); the
    image of a planar square's centre. Falls back to the mean of the corners if the
    diagonals are parallel (degenerate quadrilateral)."""
    p0, p1, p2, p3 = (corners[i].astype(np.float64) for i in range(4))
    d1, d2 = p2 - p0, p3 - p1
    den = d1[0] * d2[1] - d1[1] * d2[0]
    if abs(den) < 1e-12:
        m = corners.mean(axis=0)
        return float(m[0]), float(m[1])
    s = ((p1[0] - p0[0]) * d2[1] - (p1[1] - p0[1]) * d2[0]) / den
    c = p0 + s * d1
    return float(c[0]), float(c[1])


class ArucoDetector:
    """Finds marker `marker_id` (or, with None, the largest marker) of `dictionary`.

    roi_scale: search window after a hit, in marker box sizes (3: the marker may move a
      full box size between frames); 0 disables the window search.
    roi_min_perimeter_frac: in the window, only candidates whose perimeter is at least
      this fraction of the last hit's box perimeter are examined (0.3: the marker cannot
      shrink to a third between frames). OpenCV's own floor is 3 % of the image's larger
      side, which in a 150 px window is a 5 px perimeter: every speck of a textured
      ground is then a candidate, and the window search took 8 ms where it takes 1 ms
      with the floor (measured on the synthetic camera's frames, one thread). The
      full-frame search keeps OpenCV's floor.
    """

    name = "aruco"

    def __init__(self, dictionary: str = "DICT_4X4_50", marker_id: int | None = 0, *,
                 roi_scale: float = 3.0, subpixel: bool = True,
                 roi_min_perimeter_frac: float = 0.3) -> None:
        value = getattr(cv2.aruco, dictionary, None)
        if not dictionary.startswith("DICT_") or not isinstance(value, int):
            raise BadInputError(f"unknown ArUco dictionary {dictionary!r} (e.g. DICT_4X4_50)")
        def make_params():
            params = cv2.aruco.DetectorParameters()
            if subpixel:
                params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
            return params

        params = make_params()
        self._det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(value), params)
        self._min_perimeter_rate0 = params.minMarkerPerimeterRate
        # the window's detector: the same parameters, its perimeter floor set per search
        self._roi_params = make_params()
        self._roi_det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(value),
                                                self._roi_params)
        self.roi_min_perimeter_frac = roi_min_perimeter_frac
        self.dictionary = dictionary
        self.marker_id = marker_id
        self.roi_scale = roi_scale
        self._last_box: tuple[float, float, float, float] | None = None
        self.last_corners: np.ndarray | None = None

    def reset(self) -> None:
        self._last_box = None
        self.last_corners = None

    def _find(self, gray: np.ndarray, ox: int, oy: int,
              min_perimeter_px: float = 0.0) -> tuple[np.ndarray, int] | None:
        det = self._det
        if min_perimeter_px > 0.0:
            # OpenCV's floor is a rate of the image's larger side
            self._roi_params.minMarkerPerimeterRate = max(
                self._min_perimeter_rate0, min_perimeter_px / max(gray.shape))
            self._roi_det.setDetectorParameters(self._roi_params)
            det = self._roi_det
        corners, ids, _ = det.detectMarkers(gray)
        if ids is None or len(ids) == 0:
            return None
        best = None
        for quad, mid in zip(corners, ids.ravel()):
            if self.marker_id is not None and int(mid) != self.marker_id:
                continue
            q = quad.reshape(4, 2).astype(np.float64) + (ox, oy)
            area = cv2.contourArea(q.astype(np.float32))
            if best is None or area > best[0]:
                best = (area, q, int(mid))
        return None if best is None else (best[1], best[2])

    def detect(self, frame: Frame) -> Detection:
        t_s = getattr(frame, "t_s", math.nan)
        img = frame_bgr(frame)
        if img is None:
            return Detection.none(t_s, "bad frame", self.name)
        try:
            gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
            hit = None
            if self._last_box is not None and self.roi_scale > 0:
                x, y, w, h = self._last_box
                cx, cy = x + w / 2, y + h / 2
                half = 0.5 * self.roi_scale * max(w, h, 8.0)
                x0, y0 = max(int(cx - half), 0), max(int(cy - half), 0)
                x1, y1 = min(int(cx + half) + 1, gray.shape[1]), min(int(cy + half) + 1, gray.shape[0])
                if x1 - x0 >= 16 and y1 - y0 >= 16:
                    hit = self._find(gray[y0:y1, x0:x1], x0, y0,
                                     self.roi_min_perimeter_frac * 2.0 * (w + h))
            if hit is None:
                hit = self._find(gray, 0, 0)
        except cv2.error as exc:
            log.debug("aruco failed on frame: %s", exc)
            return Detection.none(t_s, f"detector error: {exc.err}", self.name)
        if hit is None:
            self._last_box = None
            self.last_corners = None
            return Detection.none(t_s, "no marker", self.name)
        quad, mid = hit
        x0, y0 = quad.min(axis=0)
        x1, y1 = quad.max(axis=0)
        box = (float(x0), float(y0), float(x1 - x0), float(y1 - y0))
        self._last_box = box
        self.last_corners = quad
        return Detection.from_box(t_s, box, 1.0, self.name, mid, diagonal_intersection(quad))


class ColourBlobDetector:
    """The largest region with hue in [h_lo, h_hi] (OpenCV hue 0-179; h_lo > h_hi wraps
    through 0), saturation >= s_min and value >= v_min, of at least `min_area_px`.
    Confidence: the region's fill of its bounding box (1 for a solid rectangle)."""

    name = "blob"

    def __init__(self, h_lo: int = 170, h_hi: int = 10, s_min: int = 120, v_min: int = 70,
                 min_area_px: int = 12) -> None:
        if not (0 <= h_lo <= 179 and 0 <= h_hi <= 179 and 0 <= s_min <= 255 and 0 <= v_min <= 255):
            raise BadInputError("blob HSV bounds: hue 0-179, saturation and value 0-255")
        self.h_lo, self.h_hi, self.s_min, self.v_min = h_lo, h_hi, s_min, v_min
        self.min_area_px = min_area_px

    def reset(self) -> None:
        pass

    def detect(self, frame: Frame) -> Detection:
        t_s = getattr(frame, "t_s", math.nan)
        img = frame_bgr(frame)
        if img is None:
            return Detection.none(t_s, "bad frame", self.name)
        try:
            hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
            if self.h_lo <= self.h_hi:
                mask = cv2.inRange(hsv, (self.h_lo, self.s_min, self.v_min), (self.h_hi, 255, 255))
            else:
                mask = cv2.inRange(hsv, (self.h_lo, self.s_min, self.v_min), (179, 255, 255)) \
                    | cv2.inRange(hsv, (0, self.s_min, self.v_min), (self.h_hi, 255, 255))
            n, _, stats, cents = cv2.connectedComponentsWithStats(mask, connectivity=8)
        except cv2.error as exc:
            return Detection.none(t_s, f"detector error: {exc.err}", self.name)
        if n <= 1:
            return Detection.none(t_s, "no blob", self.name)
        i = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        x, y, w, h, area = (int(v) for v in stats[i])
        if area < self.min_area_px:
            return Detection.none(t_s, f"largest blob {area} px < {self.min_area_px} px", self.name)
        return Detection.from_box(t_s, (x, y, w, h), area / float(w * h), self.name,
                                  centre=(float(cents[i][0]), float(cents[i][1])))


#: tracker kinds and the OpenCV factory each needs
_TRACKERS = {"mil": "TrackerMIL"}
#: names once offered, and why they are not any more
_REMOVED = {
    "csrt": "needs opencv-contrib-python-headless, which replaces opencv-python-headless "
            "(one cv2 at a time), and scored below dcf on real footage; use dcf",
    "kcf": "needs opencv-contrib-python-headless, which replaces opencv-python-headless "
           "(one cv2 at a time), and lost the target on real footage; use dcf "
           "(KCF with a scale filter and re-detection)",
}


def available_trackers() -> list[str]:
    return [k for k, cls in _TRACKERS.items() if hasattr(cv2, cls)]


class TrackerDetector:
    """An OpenCV single-object tracker, started with `start(frame, box)`.

    Until started (or after it reports a loss) every frame is "no target". MIL has no
    confidence score: a tracked box has confidence 1, a lost one is "no target".
    """

    def __init__(self, kind: str = "mil") -> None:
        cls = _TRACKERS.get(kind)
        if kind in _REMOVED:
            raise BadInputError(f"tracker {kind!r} is not offered: {_REMOVED[kind]}")
        if cls is None:
            raise BadInputError(f"unknown tracker {kind!r}; choose one of: {', '.join(_TRACKERS)}")
        if not hasattr(cv2, cls):
            raise BadInputError(f"tracker {kind!r}: this OpenCV {cv2.__version__} has no {cls}")
        self.name = kind
        self._factory = getattr(cv2, cls).create
        self._tracker = None
        self._size: tuple[int, int] | None = None

    def reset(self) -> None:
        self._tracker = None
        self._size = None

    def start(self, frame: Frame, box: tuple[float, float, float, float]) -> bool:
        """Start tracking `box` (x, y, w, h px) in `frame`; False if it cannot be."""
        img = frame_bgr(frame)
        x, y, w, h = box
        if img is None or not all(math.isfinite(v) for v in box) or w < 1 or h < 1:
            self.reset()
            return False
        try:
            self._tracker = self._factory()
            self._tracker.init(img, (int(round(x)), int(round(y)), int(round(w)), int(round(h))))
        except cv2.error as exc:
            log.debug("tracker init failed: %s", exc)
            self.reset()
            return False
        self._size = (img.shape[1], img.shape[0])
        return True

    def detect(self, frame: Frame) -> Detection:
        t_s = getattr(frame, "t_s", math.nan)
        if self._tracker is None:
            return Detection.none(t_s, "tracker not started", self.name)
        img = frame_bgr(frame)
        if img is None:
            return Detection.none(t_s, "bad frame", self.name)
        if (img.shape[1], img.shape[0]) != self._size:
            return Detection.none(t_s, "frame size changed since the tracker started", self.name)
        try:
            ok, box = self._tracker.update(img)
        except cv2.error as exc:
            return Detection.none(t_s, f"tracker error: {exc.err}", self.name)
        if not ok:
            return Detection.none(t_s, "tracker lost the target", self.name)
        return Detection.from_box(t_s, tuple(float(v) for v in box), 1.0, self.name)


#: every name `make_detector` knows; trackers (started from a box) are `TRACKERS`
TRACKERS = ("dcf", *_TRACKERS)
DETECTORS = ("aruco", "blob", *TRACKERS)
#: the tracker for a target without a marker
DEFAULT_TRACKER = "dcf"


def make_detector(name: str, *, acquire: Detector | None = None):
    """A detector by name: aruco (default), blob, dcf, mil.

    `acquire` (dcf only): a detector asked on every frame while the tracker is not
    started or has lost the target; its box (re)starts the tracker.
    """
    if name in _REMOVED:
        raise BadInputError(f"detector {name!r} is not offered: {_REMOVED[name]}")
    if acquire is not None and name != "dcf":
        raise BadInputError(f"only the dcf tracker takes an acquiring detector, not {name!r}")
    if name == "aruco":
        return ArucoDetector()
    if name == "blob":
        return ColourBlobDetector()
    if name == "dcf":
        return CorrelationTracker(acquire=acquire)
    if name in _TRACKERS:
        return TrackerDetector(name)
    raise BadInputError(f"unknown detector {name!r}; choose one of: {', '.join(DETECTORS)}")
