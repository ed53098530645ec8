"""The fault tests' fixtures: a folder of the user's files, and that folder as the working one."""

from __future__ import annotations

import cv2
import numpy as np
import pytest


@pytest.fixture
def user(tmp_path):
    """A folder of the user's files: an image, a telemetry CSV, a camera, an earlier CSV output."""
    rng = np.random.default_rng(3)
    img = cv2.GaussianBlur((rng.random((120, 160, 3)) * 255).astype(np.uint8), (3, 3), 0)
    cv2.imwrite(str(tmp_path / "img.png"), img)
    (tmp_path / "tel.csv").write_text("t_s,altitude_m\n0,40\n100,40\n")
    (tmp_path / "old.csv").write_text("frame,t_s\n0,0\n")
    return tmp_path


@pytest.fixture
def at(user, monkeypatch):
    monkeypatch.chdir(user)
    return user
