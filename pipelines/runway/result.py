"""What the ``runway`` pipeline reports per frame (:class:`RunwayResult`): the homography from
reference to frame pixels with the matches behind it, the runway mapped into the frame with the
flight-path marker and the aim point's deviation from it, and the epipolar geometry between the
previous and this frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .homography import transfer


@dataclass
class RunwayResult:
    frame: int
    t_s: float
    H: np.ndarray | None = None  # 3x3 reference px -> frame px, H[2,2] = 1
    n_matches: int = 0  # putative (mutual-best) matches
    n_inliers: int = 0
    mse: float | None = None  # grey levels^2
    ok: bool = False
    mode: str = ""  # "acquire", "track", "re-acquire" (after a loss) or "reference"
    keyframe: int = -1  # the frame the matches were made against: -1 = the reference, else a key-frame
    # that key-frame's own H (reference px -> key-frame px; None for the reference): the estimate is
    # H = (H keyframe_H^-1) keyframe_H, so its error splits into the matching's and the key-frame's
    keyframe_H: np.ndarray | None = None
    scale: float | None = None  # the frame's linear scale against the reference at the aim point
    drift_px: float | None = None  # a key-frame built this frame: how far the drift check moved its aim point (px)
    n_reference: int = 0  # ... and the reference's own corners among that check's inliers
    frame_size: tuple[int, int] = (0, 0)  # (width, height)
    reference_size: tuple[int, int] = (0, 0)
    # matched pairs: reference px and frame px, and the RANSAC verdict
    ref_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    inliers: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    scores: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    corners: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.float32))  # frame corners detected
    # the runway mapped into the frame (None without a runway description or an estimate)
    outline: np.ndarray | None = None  # (4, 2)
    threshold: np.ndarray | None = None  # (2, 2)
    centreline: np.ndarray | None = None  # (2, 2) far-end centre, threshold centre
    extended_centreline: np.ndarray | None = None  # (2, 2) threshold centre -> image border
    touchdown: np.ndarray | None = None  # (2,)
    fpm: np.ndarray | None = None  # flight-path marker (2,)
    deviation_px: tuple[float, float] | None = None  # touchdown - marker: (right, down)
    deviation_deg: tuple[float, float] | None = None  # (lateral, vertical), + = right / below
    hough_lines: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), np.float32))
    # epipolar geometry between the previous and this frame
    F: np.ndarray | None = None
    epipole: np.ndarray | None = None  # in this frame (px), None at infinity
    epipole_prev: np.ndarray | None = None
    epi_prev: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    epi_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    epi_inliers: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    f_degenerate: bool = False
    timings_ms: dict[str, float] = field(default_factory=dict)
    intermediates: dict[str, np.ndarray] = field(default_factory=dict)
    note: str = ""

    @property
    def corner_points(self) -> np.ndarray:
        """The reference image's corners mapped into the frame (Oxford metric), or None."""
        if self.H is None:
            return None
        w, h = self.reference_size
        c = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], np.float64)
        return transfer(self.H, c)
