"""The parameters of the ``neighbours`` pipeline (:data:`PARAMS`), stage by stage: detect, track,
locate and follow. Section numbers are those of the CTU Prague thesis (see the package docstring).
"""

from __future__ import annotations

from ..params import Bool, Enum, File, Float, Int, ParamError, Str, stage
from .tracking import VERIFY_STATS


def parse_classes(text: str | None, where: str = "classes") -> list[int] | None:
    """ "" -> None (every class); "4" -> [4]; "0, 4" -> [0, 4]."""
    s = (text or "").strip()
    if not s:
        return None
    out = []
    for part in s.replace(";", ",").split(","):
        part = part.strip()
        if not part:
            continue
        if not part.isdigit():
            raise ParamError(f"{where} = {text!r} is not valid: expected comma-separated class ids, e.g. 4 or 0,4")
        out.append(int(part))
    return sorted(set(out)) or None


PARAMS = [
    *stage(
        "detect",
        File("model", None, extensions=(".onnx",), help="the YOLO-family ONNX detector (--model F.onnx)"),
        File(
            "verifier",
            None,
            extensions=(".onnx",),
            help="the patch verifier that gives each box a P(UAV) (runs only when verify > 0)",
        ),
        Str(
            "classes",
            "",
            help="class ids counted as UAV, comma-separated; empty = the model's own uav_classes (its other "
            "classes, e.g. birds, compete with them), else all (COCO models: 4 = aeroplane)",
            check=parse_classes,
        ),
        Float(
            "confidence",
            0.3,
            0.01,
            1.0,
            step=0.01,
            help="detection score threshold (Kalman: the high stage)",
            resets=False,
        ),
        Float(
            "nms_iou",
            0.45,
            0.05,
            1.0,
            step=0.05,
            help="non-maximum suppression: IoU above which the weaker box goes",
            resets=False,
        ),
        Int(
            "input_size",
            0,
            0,
            2048,
            step=32,
            unit="px",
            help="network input side; 0 = the model's own (a fixed model takes only its own)",
        ),
        Float(
            "tile_scale",
            0.0,
            0.0,
            8.0,
            step=0.5,
            unit="x",
            help="frame px per network input px: a frame larger than the input times this is also detected in "
            "overlapping tiles of that size, so small UAVs keep their pixels (0 = the whole frame, scaled to fit)",
            resets=False,
        ),
        Int("threads", 2, 1, 16, step=1, help="onnxruntime intra-op threads", resets=False),
    ),
    *stage(
        "track",
        Enum(
            "tracker",
            "kalman",
            choices=("kalman", "seed"),
            help="seed = §4.2 nearest UAV within the gate; "
            "kalman = constant-velocity Kalman, Hungarian, ByteTrack two-stage",
        ),
        Int(
            "max_uavs",
            5,
            1,
            50,
            step=1,
            unit="UAVs",
            help="at most this many UAVs; further new boxes are ignored (§4.2)",
        ),
        Float(
            "gate_px",
            60.0,
            1.0,
            2000.0,
            step=1.0,
            unit="px",
            help="a box farther than this from a UAV (its last box / prediction) cannot be it",
        ),
        Float(
            "lost_timeout_s",
            1.0,
            0.0,
            30.0,
            step=0.1,
            unit="s",
            help="a UAV unseen this long is dropped (paper: 1 s, 4 s onboard)",
        ),
        Float(
            "low_confidence",
            0.1,
            0.01,
            1.0,
            step=0.01,
            help="Kalman: boxes from this score up continue tracks (second stage)",
        ),
        Int(
            "min_hits",
            2,
            1,
            30,
            step=1,
            unit="frames",
            help="detections before a track is reported (paper: 1 = at once)",
        ),
        Int(
            "confirm_window",
            0,
            0,
            120,
            step=1,
            unit="frames",
            help="a new track needs min_hits detections within its first this many frames "
            "(M of N; 0 = min_hits: no miss allowed)",
        ),
        Float(
            "track_confidence",
            0.0,
            0.0,
            1.0,
            step=0.01,
            help="a track is reported only when the mean score of its detections reaches this (0 = off)",
        ),
        Float(
            "verify",
            0.0,
            0.0,
            1.0,
            step=0.01,
            resets=False,
            help="a track is reported only when the verifier's P(UAV) over its detections (verify_stat) "
            "reaches this (0 = off; needs a verifier)",
        ),
        Enum(
            "verify_stat",
            "mean",
            choices=VERIFY_STATS,
            resets=False,
            help="what of a track's P(UAV) is compared with verify: their mean, or their median (a few "
            "doubtful frames do not hold a drone back)",
        ),
        Int(
            "verify_hold_after",
            0,
            0,
            300,
            step=1,
            unit="detections",
            resets=False,
            help="a track that reached verify over at least this many detections stays reported while its "
            "P(UAV) stays at or above verify_hold (0 = no hold)",
        ),
        Float(
            "verify_hold",
            0.3,
            0.0,
            1.0,
            step=0.01,
            resets=False,
            help="the P(UAV) a held track must keep to stay reported (used with verify_hold_after)",
        ),
    ),
    *stage(
        "locate",
        Float(
            "object_width_m",
            0.5,
            0.01,
            50.0,
            step=0.01,
            unit="m",
            help="the UAV's real width L (d = f L / l)",
            resets=False,
        ),
        Enum(
            "range_from",
            "extent",
            choices=("extent", "box"),
            resets=False,
            help="the width the range is read from: extent = the UAV's own outline inside its box, found by "
            "its contrast where the background is plain (sky), else the box (a loose box reads the UAV nearer)",
        ),
        Float(
            "extent_contrast",
            5.0,
            2.0,
            20.0,
            step=0.5,
            unit="x noise",
            resets=False,
            help="extent: how far a pixel must differ from the background around the box, times its noise",
        ),
        Enum(
            "ranging",
            "angular",
            choices=("angular", "seed"),
            resets=False,
            help="seed = d = f L / l (§4.3); angular = angle between the undistorted box edges (exact off axis)",
        ),
        Float(
            "camera_yaw_deg",
            0.0,
            -180.0,
            180.0,
            step=1.0,
            unit="deg",
            help="camera yaw on the UAV (§4.3.3), positive = to the left",
            resets=False,
        ),
    ),
    *stage(
        "follow",
        Bool("follow", True, help="compute the §5.2 leader-follower command", resets=False),
        Int("leader", 0, 0, 1_000_000, step=1, help="leader track id; 0 = the lowest id in view", resets=False),
        Float(
            "follow_sigma_x", 0.5, 0.01, 10.0, step=0.01, help="Sigma_m: std of x~ (half image widths)", resets=False
        ),
        Float(
            "follow_sigma_y", 0.5, 0.01, 10.0, step=0.01, help="Sigma_m: std of y~ (half image heights)", resets=False
        ),
        Float(
            "follow_speed_mps", 1.0, 0.0, 20.0, step=0.1, unit="m/s", help="speed at thrust gain m = 1", resets=False
        ),
        Float(
            "follow_period_s",
            0.5,
            0.01,
            10.0,
            step=0.01,
            unit="s",
            help="sampling period dk of the setpoint update (eq. 5.3)",
            resets=False,
        ),
    ),
]
