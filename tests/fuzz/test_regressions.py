"""One plain test per bug the fuzz suite found, so that each stays fixed even if a
future hypothesis version stops generating the input that found it."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest

from planner.api import Measurement
from planner.errors import BadInputError
from planner.estimator import TargetEstimator
from planner.models import UavState
from vision.types import Detection, Frame


def test_estimator_huge_range_is_dropped_not_overflow(caplog) -> None:
    """(l cos θ)**2 raised OverflowError for l = 1.34e154 (found in ControlCore.step)."""
    est = TargetEstimator()
    caplog.set_level(logging.DEBUG, logger="planner.estimator")
    m = Measurement(0.0, 1.3407807929942597e154, 0.0, 0.0, 0.0)
    assert est.update(m, UavState(0.0, 0.0, 0.0, 0.0, 5.0)) is False
    assert est.dropped == 1 and "beyond" in caplog.text
    assert not est.estimate(0.0).valid


def test_estimator_huge_variance_is_dropped_with_its_reason(caplog) -> None:
    est = TargetEstimator()
    caplog.set_level(logging.DEBUG, logger="planner.estimator")
    assert est.update(Measurement(0.0, 100.0, 0.5, 1e308, 1e308), UavState(0.0, 0, 0, 0, 5)) is False
    assert "covariance not finite" in caplog.text


@pytest.mark.parametrize("image", [None, np.zeros((4, 4), np.uint8), np.zeros((4, 4, 3)),
                                   np.zeros((0, 4, 3), np.uint8), "frame"])
def test_frame_with_a_bad_image_is_a_project_error(image) -> None:
    """Frame raised a bare ValueError; now FrameError (a BadInputError, still a ValueError)."""
    with pytest.raises(BadInputError, match="Frame.image"):
        Frame(0.0, image, "x", 0)


@pytest.mark.parametrize("depth", [np.zeros((4, 4, 1)), np.zeros((4, 4), object),
                                   np.zeros(16), [[0.0] * 4] * 4])
def test_frame_with_a_bad_depth_is_a_project_error(depth) -> None:
    with pytest.raises(BadInputError, match="Frame.depth_m"):
        Frame(0.0, np.zeros((4, 4, 3), np.uint8), "x", 0, depth)


@pytest.mark.parametrize("t", [math.nan, math.inf, -math.inf])
def test_detection_with_a_nonfinite_time_is_not_found(t) -> None:
    d = Detection.from_box(t, (1, 2, 3, 4), 1.0, "x")
    assert not d.found and d.reason == "non-finite frame time"
