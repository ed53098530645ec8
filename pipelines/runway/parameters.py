"""The parameters of the ``runway`` pipeline (:data:`PARAMS`), stage by stage: inputs,
pre-processing, corners, matching, estimate, tracking and outputs. Section numbers are those of
the synthetic-vision auto-land paper (see the package docstring).
"""

from __future__ import annotations

from ..params import Bool, Enum, File, Float, Int, stage

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm", ".pgm", ".webp")

PARAMS = [
    *stage(
        "inputs",
        File(
            "reference",
            None,
            extensions=IMAGE_EXTENSIONS,
            help="the reference image (a rendered view from the "
            "nominal pose, or a reference frame); none: the first frame",
        ),
        File(
            "runway",
            None,
            extensions=(".json",),
            help="the runway JSON of the reference: four corners, touchdown point (reference pixels)",
        ),
    ),
    *stage(
        "preprocess",
        Int(
            "median_kernel",
            3,
            1,
            15,
            step=2,
            unit="px",
            help="median filter kernel at acquisition (odd; 1 = off) (the auto-land paper, §II.C)",
        ),
        Float(
            "canny_low",
            50.0,
            0.0,
            500.0,
            step=5.0,
            help="Canny lower hysteresis threshold (edges view, Hough)",
            resets=False,
        ),
        Float("canny_high", 150.0, 0.0, 1000.0, step=5.0, help="Canny upper hysteresis threshold", resets=False),
        Bool("hough", False, help="find the runway's edge lines by probabilistic Hough (overlay)", resets=False),
    ),
    *stage(
        "corners",
        Enum(
            "corner_response",
            "min_eig",
            choices=("min_eig", "harris"),
            help="smallest eigenvalue of G (§III.A(d)) or Harris det - k trace^2",
        ),
        Int("harris_window", 5, 3, 15, step=2, unit="px", help="window W of the structure matrix G"),
        Float("harris_k", 0.04, 0.01, 0.25, step=0.01, help="Harris k (corner_response = harris)"),
        Float("corner_threshold", 0.005, 0.0, 1.0, step=0.001, help="threshold T relative to the strongest response"),
        Int(
            "nms_radius",
            4,
            1,
            30,
            step=1,
            unit="px",
            help="uniqueness: a corner is the largest response within this radius",
        ),
        Int("max_corners", 600, 20, 5000, step=10, unit="points", help="keep at most this many corners (strongest)"),
    ),
    *stage(
        "matching",
        Enum(
            "matcher",
            "ncc",
            choices=("ncc", "ssd", "orb", "sift"),
            help="NCC of Harris patches (the paper), SSD (§IV.E), ORB or SIFT features (large rotation / scale)",
        ),
        Bool(
            "refine_ncc",
            True,
            help="orb / sift: refine their estimate by one pre-warped NCC pass (sub-pixel Harris matches)",
        ),
        Int("patch", 11, 5, 31, step=2, unit="px", help="NCC / SSD patch side at acquisition (no prediction)"),
        Float(
            "search_radius",
            24.0,
            2.0,
            400.0,
            step=1.0,
            unit="px",
            help="tracking: a match lies within this distance of its prediction",
        ),
        Float(
            "acquire_radius",
            250.0,
            5.0,
            2000.0,
            step=5.0,
            unit="px",
            help="no prediction (start, reset): search radius",
        ),
        Float("min_ncc", 0.7, -1.0, 1.0, step=0.01, help="NCC: accept a mutual-best pair from this score"),
        Float(
            "ncc_ratio",
            0.85,
            0.3,
            1.0,
            step=0.01,
            help="NCC: best patch distance below this times the second best (1 = off)",
        ),
        Float(
            "max_ssd",
            400.0,
            1.0,
            20000.0,
            step=10.0,
            unit="grey^2",
            help="SSD: accept a pair up to this mean squared difference",
        ),
        Bool("subpixel", True, help="re-centre matches to sub-pixel accuracy (NCC at 3 x 3 offsets + quadratic fit)"),
    ),
    *stage(
        "estimate",
        Enum(
            "estimator",
            "own",
            choices=("own", "opencv-ransac", "magsac"),
            help="own RANSAC + normalized DLT, or cv2.findHomography with RANSAC / USAC_MAGSAC",
        ),
        Float("ransac_px", 2.0, 0.1, 50.0, step=0.1, unit="px", help="RANSAC inlier tolerance (transfer error)"),
        Int("ransac_iters", 2000, 10, 100000, step=10, help="RANSAC: at most this many hypotheses"),
        Float(
            "confidence", 0.995, 0.5, 0.99999, step=0.001, help="RANSAC: stop when this sure of an all-inlier sample"
        ),
        Bool("refine", True, help="refine H on all inliers by the geometric (transfer) error after the DLT"),
        Int("min_inliers", 15, 4, 1000, step=1, unit="points", help="fewer inliers: no estimate, and tracking resets"),
    ),
    *stage(
        "tracking",
        Bool("tracking", True, help="pre-warp the reference by the previous H (video)"),
        Int("passes", 1, 1, 4, step=1, help="pre-warped matching passes per tracked frame"),
        Int(
            "track_patch",
            17,
            5,
            31,
            step=2,
            unit="px",
            help="NCC / SSD patch side while tracking or re-acquiring (patch: at acquisition)",
        ),
        Int(
            "track_median_kernel",
            1,
            1,
            15,
            step=2,
            unit="px",
            help="median filter kernel while tracking or re-acquiring (median_kernel: at acquisition; 1 = off)",
        ),
        Enum(
            "predict",
            "constant-velocity",
            choices=("constant-velocity", "last"),
            help="the pre-warp when tracking: the last H moved on by the last motion, or the last H",
        ),
        Bool(
            "keyframes", True, help="re-anchor on a recent well-aligned frame when the view has outgrown the reference"
        ),
        Float(
            "key_scale",
            1.3,
            1.05,
            4.0,
            step=0.05,
            help="new key-frame when the frame's scale against the anchor passes this (or its inverse)",
        ),
        Int(
            "key_inliers",
            80,
            4,
            1000,
            step=1,
            unit="points",
            help="new key-frame when the inliers against the anchor fall below this",
        ),
        Bool(
            "drift_check",
            True,
            help="a new key-frame's H also from the reference's corners matched in reference coordinates",
        ),
        Bool("reacquire", True, help="after a loss, search again around the last estimate, on the last anchor"),
        Int(
            "reacquire_frames",
            30,
            1,
            1000,
            step=1,
            unit="frames",
            help="lost this long: start over from the reference",
        ),
    ),
    *stage(
        "outputs",
        Bool("mse", True, help="compute the MSE between the warped reference and the frame", resets=False),
        Bool("epipolar", False, help="fundamental matrix between consecutive frames, epipolar lines, epipole"),
        Enum(
            "epipolar_estimator",
            "own",
            choices=("own", "magsac"),
            help="normalized 8-point in own RANSAC, or cv2 USAC_MAGSAC",
        ),
        Float("epipolar_px", 1.0, 0.1, 20.0, step=0.1, unit="px", help="fundamental matrix inlier tolerance (Sampson)"),
    ),
]
