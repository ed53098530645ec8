"""The ground-speed family (``groundspeed.*``): overlay, CSV rows, Rerun logging and readouts of
a :class:`~uavtune.pipelines.groundspeed.common.GroundSpeedResult`.

Overlay (in the style of Fig. 8 of Kochan, Ważny and Falkowski, "The concept of determining
ground speed with limited access to GNSS signal on UAV"): tracked points are red dots, their track tails green
lines, points that failed tracking (lost) a cyan cross at their last position, RANSAC outliers a
hollow orange ring; the vehicle's velocity is a blue arrow on the left side of the image whose
length is proportional to the speed (``arrow_px_per_mps``; a fixed scale, so lengths compare
across frames and between A and B), labelled with the speed in m/s and the heading. The edges
method adds its regions (thin yellow boxes) and the matched region pairs (previous -> current
centre; green = inlier of the motion fit, orange = rejected).

CSV columns ``frame,t_s,vx_mps,vy_mps,speed_mps,heading_deg,quality,n_points``: velocity cells
empty when there is no estimate; ``quality`` 0..255 as PX4Flow reports it. The bundled samples'
truth is ground speed, so the readouts and the plot show it beside the estimate.
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np

from uavtune.families.base import Family
from uavtune.families.draw import (
    BLUE,
    CYAN,
    GREEN,
    ORANGE,
    RED,
    WHITE,
    YELLOW,
    Style,
    font_scale,
    hud,
    line_width,
    text_box,
)
from uavtune.io.csvnum import num as _num
from uavtune.pipelines.groundspeed.common import Tails
from uavtune.record.columns import (
    _EMPTY2,
    FrameContext,
    _rr,
    deferred_colors,
    deferred_ids,
    deferred_strips,
    tail_track_ids,
    velocity_arrow_px,
)
from uavtune.record.entities import (
    ARROW_COLOR,
    CLASS_INLIER,
    CLASS_LOST,
    CLASS_MATCH,
    CLASS_OUTLIER,
    CLASS_REGION,
    E_LOST,
    E_MATCHES,
    E_POINTS,
    E_REGIONS,
    E_TRACKS,
    E_VELOCITY,
)


def record(ctx: FrameContext, res) -> None:
    """Overlay, metrics and motion of a GroundSpeedResult (entity layout: docs/recording.md)."""
    rr = _rr()
    cam = ctx.camera
    # velocity arrow: every frame (empty without an estimate)
    alt = res.altitude_m if getattr(res, "altitude_m", None) else ctx.altitude_m
    if res.ok and alt:
        vec = velocity_arrow_px(res.vx_mps, res.vy_mps, cam.f_px, alt, ctx.arrow_seconds)
        ctx.add(
            E_VELOCITY,
            rr.Arrows2D,
            vectors=np.array([vec], np.float32),
            origins=np.array([[cam.cx, cam.cy]], np.float32),
            colors=np.array([ARROW_COLOR], np.uint8),
            radii=np.array([max(1.5, cam.width / 400)], np.float32),
            labels=[f"{res.speed_mps:.2f} m/s, {res.heading_deg:.0f}°"],
        )
    else:
        ctx.add(E_VELOCITY, rr.Arrows2D, vectors=_EMPTY2)

    pts = np.asarray(res.points, np.float32).reshape(-1, 2)
    inl = np.asarray(res.inliers, bool).reshape(-1)
    cls = np.where(inl, CLASS_INLIER, CLASS_OUTLIER) if len(inl) == len(pts) else np.full(len(pts), CLASS_OUTLIER)
    r_pt = np.array([max(1.0, cam.width / 480)], np.float32)
    ctx.overlay(E_POINTS, rr.Points2D, "positions", positions=pts, class_ids=cls.astype(np.uint16), radii=r_pt)
    lost = np.asarray(res.lost, np.float32).reshape(-1, 2)
    ctx.overlay(
        E_LOST, rr.Points2D, "positions", positions=lost, class_ids=np.array([CLASS_LOST], np.uint16), radii=r_pt
    )

    tails = res.tails or []
    if isinstance(tails, Tails):  # TailStore's: all in one block, converted at flush
        kept = tails.counts >= 2
        keep = np.flatnonzero(kept)
        strips: Any = deferred_strips(tails.block, tails.counts, kept)
    else:  # a plain list (another pipeline's): packed here
        lens = np.fromiter(map(len, tails), np.int64, len(tails))
        kept = lens >= 2
        keep = np.flatnonzero(kept)
        block = np.zeros((len(tails), int(lens.max(initial=0)), 2), np.float32)
        for k in keep:
            block[k, : lens[k]] = np.asarray(tails[k], np.float32).reshape(-1, 2)
        strips = deferred_strips(block, lens, kept)
    kw: dict[str, Any] = {}
    if len(keep):
        ids = tail_track_ids(res)
        kw = {"radii": np.array([max(0.75, cam.width / 960)], np.float32), "show_labels": np.array([False])}
        if ids is not None:
            kid = ids[keep]
            kw.update(labels=deferred_ids(kid), colors=deferred_colors(kid))
    ctx.overlay(E_TRACKS, rr.LineStrips2D, "strips", strips=strips, **kw)

    regions = np.asarray(res.regions, np.float32).reshape(-1, 4)
    half = regions[:, 2:] / 2
    ctx.overlay(
        E_REGIONS,
        rr.Boxes2D,
        "half_sizes",
        half_sizes=half,
        centers=regions[:, :2] + half,
        class_ids=np.array([CLASS_REGION], np.uint16),
    )
    matches = np.asarray(res.matches, np.float32).reshape(-1, 2, 2)
    ctx.overlay(
        E_MATCHES,
        rr.LineStrips2D,
        "strips",
        strips=deferred_strips(matches, np.full(len(matches), 2)),
        class_ids=np.array([CLASS_MATCH], np.uint16),
    )

    # metrics
    if res.ok:
        ctx.add("metrics/speed_mps", rr.Scalars, scalars=np.array([res.speed_mps]))
        ctx.add("metrics/heading_deg", rr.Scalars, scalars=np.array([res.heading_deg]))
        climb = res.climb_mps or 0.0
        ctx.motion.update(v_level=np.array([res.vx_mps, res.vy_mps, -climb]), dt_s=res.dt_s)
    ctx.add("metrics/quality", rr.Scalars, scalars=np.array([float(res.quality)]))
    ctx.add("metrics/n_points", rr.Scalars, scalars=np.array([float(res.n_points)]))
    if res.yaw_rate_dps is not None and res.dt_s:
        ctx.motion.update(yaw_rate_dps=res.yaw_rate_dps, dt_s=res.dt_s)


def record_views() -> list:
    import rerun.blueprint as rrb

    return [
        # the estimate with the flight log's truth (metrics/truth/speed_mps) when there is one
        rrb.TimeSeriesView(
            origin="metrics", contents=["$origin/speed_mps", "$origin/truth/speed_mps"], name="speed (m/s)"
        ),
        rrb.TimeSeriesView(origin="metrics/heading_deg", name="heading (deg)"),
        rrb.TimeSeriesView(origin="metrics", contents=["$origin/quality", "$origin/n_points"], name="quality / points"),
    ]


# -- ground speed ------------------------------------------------------------------------------
def draw_groundspeed(img: np.ndarray, res: Any, style: Style | None = None) -> np.ndarray:
    """The paper's Fig. 8: red points, green tails, blue velocity arrow scaled to the speed."""
    st = style or Style()
    out = img
    t = line_width(out)
    H, W = out.shape[:2]
    r = max(2, t + 1)

    regions = np.asarray(getattr(res, "regions", np.zeros((0, 4))), np.float32).reshape(-1, 4)
    if st.regions and len(regions):
        for x, y, w, h in regions:
            cv2.rectangle(
                out, (int(round(x)), int(round(y))), (int(round(x + w - 1)), int(round(y + h - 1))), YELLOW, 1
            )

    inl = np.asarray(getattr(res, "inliers", np.zeros(0, bool)), bool).reshape(-1)
    matches = np.asarray(getattr(res, "matches", np.zeros((0, 4))), np.float32).reshape(-1, 4)
    if st.matches and len(matches):
        ok = inl if len(inl) == len(matches) else np.ones(len(matches), bool)
        for (x0, y0, x1, y1), good in zip(matches, ok):
            c = GREEN if good else ORANGE
            p0, p1 = (int(round(x0)), int(round(y0))), (int(round(x1)), int(round(y1)))
            cv2.line(out, p0, p1, c, t, cv2.LINE_AA)
            cv2.circle(out, p1, r, c, -1, cv2.LINE_AA)

    if st.tails:
        tails = [
            np.round(np.asarray(tl, np.float32).reshape(-1, 2)).astype(np.int32)
            for tl in (getattr(res, "tails", None) or [])
            if len(tl) >= 2
        ]
        if tails:
            cv2.polylines(out, tails, False, GREEN, t, cv2.LINE_AA)

    pts = np.asarray(getattr(res, "points", np.zeros((0, 2))), np.float32).reshape(-1, 2)
    if st.points and len(pts) and not len(matches):
        prev = np.asarray(getattr(res, "prev_points", np.zeros((0, 2))), np.float32).reshape(-1, 2)
        ok = inl if len(inl) == len(pts) else np.ones(len(pts), bool)
        if not st.tails and len(prev) == len(pts):
            segs = [np.array([a, b]).round().astype(np.int32) for a, b in zip(prev, pts)]
            cv2.polylines(out, segs, False, GREEN, t, cv2.LINE_AA)
        for (x, y), good in zip(pts, ok):
            c = (int(round(x)), int(round(y)))
            if good:
                cv2.circle(out, c, r, RED, -1, cv2.LINE_AA)
            else:
                cv2.circle(out, c, r + 1, ORANGE, 1, cv2.LINE_AA)

    lost = np.asarray(getattr(res, "lost", np.zeros((0, 2))), np.float32).reshape(-1, 2)
    if st.lost and len(lost):
        for x, y in lost:
            cv2.drawMarker(out, (int(round(x)), int(round(y))), CYAN, cv2.MARKER_TILTED_CROSS, 3 * r, t)

    if st.arrow:
        draw_velocity_arrow(out, res, st)
    if st.hud:
        lines = [groundspeed_summary(res)]
        if st.label:
            lines[0] = f"{st.label}: " + lines[0]
        note = getattr(res, "note", "")
        if note:
            lines.append(note)
        hud(out, lines, st.side)
    return out


def groundspeed_summary(res: Any) -> str:
    sp = getattr(res, "speed_mps", None)
    if sp is None:
        return f"frame {res.frame}: no estimate  q {int(res.quality)}  n {int(res.n_points)}"
    return (
        f"frame {res.frame}: {sp:.2f} m/s  hdg {res.heading_deg:.0f} deg  q {int(res.quality)}  n {int(res.n_points)}"
    )


def arrow_scale(img: np.ndarray, style: Style) -> float:
    return style.arrow_px_per_mps if style.arrow_px_per_mps else 0.025 * img.shape[0]


def draw_velocity_arrow(img: np.ndarray, res: Any, style: Style) -> None:
    """The blue arrow of Fig. 8: from an anchor on the left side, along (vx, vy) in image axes
    (the vehicle's motion, not the scene flow), ``speed * arrow_px_per_mps`` pixels long."""
    H, W = img.shape[:2]
    t = line_width(img)
    anchor = (int(W * (0.84 if style.side == "right" else 0.16)), int(H * 0.55))
    k = arrow_scale(img, style)
    cv2.circle(img, anchor, 3 * t + 2, BLUE, -1, cv2.LINE_AA)
    vx, vy = getattr(res, "vx_mps", None), getattr(res, "vy_mps", None)
    if vx is None or vy is None:
        text_box(img, "no estimate", (anchor[0] + 8, anchor[1] + 8), color=(200, 200, 200))
        return
    dx, dy = vx * k, vy * k
    # keep the arrow inside the image (a wild estimate must not draw off-screen)
    L = math.hypot(dx, dy)
    Lmax = 0.9 * min(W, H)
    if L > Lmax:
        dx, dy = dx * Lmax / L, dy * Lmax / L
        L = Lmax
    tip = (int(round(anchor[0] + dx)), int(round(anchor[1] + dy)))
    if L >= 2:
        cv2.arrowedLine(img, anchor, tip, WHITE, 3 * t + 3, cv2.LINE_AA, tipLength=min(0.35, 18 * t / max(L, 1)))
        cv2.arrowedLine(img, anchor, tip, BLUE, 3 * t, cv2.LINE_AA, tipLength=min(0.35, 18 * t / max(L, 1)))
    sp = math.hypot(vx, vy)
    label = f"{sp:.1f} m/s"
    # label beyond the tip, on the side away from the arrow
    ox = 10 if dx >= 0 else -10
    oy = 10 if dy >= 0 else -30
    x = tip[0] + ox
    (tw, _), _ = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, font_scale(img), 2)
    if dx < 0:
        x -= tw + 10
    x = min(max(0, x), W - tw - 12)
    y = min(max(0, tip[1] + oy), H - 30)
    text_box(img, label, (x, y), color=(255, 235, 200))


GROUNDSPEED_COLUMNS = ["frame", "t_s", "vx_mps", "vy_mps", "speed_mps", "heading_deg", "quality", "n_points"]


def groundspeed_rows(res) -> list[list[str]]:
    return [
        [
            str(res.frame),
            _num(res.t_s),
            _num(res.vx_mps),
            _num(res.vy_mps),
            _num(res.speed_mps),
            _num(res.heading_deg, 4),
            str(int(res.quality)),
            str(int(res.n_points)),
        ]
    ]


def readouts(res) -> dict[str, Any]:
    out = {
        "speed (m/s)": _fixed(res.speed_mps, ".2f"),
        "heading (deg)": _fixed(res.heading_deg, ".1f"),
        "vx, vy (m/s)": f"{_fixed(res.vx_mps, '.2f')}, {_fixed(res.vy_mps, '.2f')}",
        "quality (0-255)": _fixed(res.quality, "d"),
        "points": _fixed(res.n_points, "d"),
        "yaw rate (deg/s)": _fixed(res.yaw_rate_dps, ".1f"),
        "altitude (m)": _fixed(res.altitude_m, ".1f"),
    }
    ct = getattr(res, "canny_thresholds", None)
    if ct is not None:  # edges: the thresholds this frame's contrast gave (canny_adaptive)
        out["Canny low / high"] = f"{ct[0]:.0f} / {ct[1]:.0f}"
    return out


def truth_readouts(row: dict) -> dict[str, Any]:
    """The sample's truth row under the readouts' labels (blank where the truth has no such value)."""
    return {
        "speed (m/s)": _fixed(row.get("speed_mps"), ".2f"),
        "heading (deg)": _fixed(row.get("heading_deg"), ".1f"),
        "vx, vy (m/s)": "",
        "quality (0-255)": "",
        "points": "",
        "yaw rate (deg/s)": _fixed(row.get("yaw_rate_dps"), ".1f"),
        "altitude (m)": _fixed(row.get("altitude_m"), ".1f"),
    }


def _fixed(v, spec: str) -> str:
    return "—" if v is None else format(v, spec)


def frame_error(res, row: dict) -> float | None:
    """Relative speed error in % against the truth's ``speed_mps`` (inf without an estimate)."""
    true = row.get("speed_mps")
    if true is None or abs(true) < 1e-6:
        return None
    if res.speed_mps is None:
        return math.inf
    return abs(res.speed_mps - true) / abs(true) * 100.0


def primary(res) -> tuple[str, float | None]:
    return "speed (m/s)", res.speed_mps


FAMILY = Family(
    name="groundspeed",
    prefix="groundspeed.",
    draw=draw_groundspeed,
    csv_columns=tuple(GROUNDSPEED_COLUMNS),
    csv_rows=groundspeed_rows,
    record=record,
    record_views=record_views,
    overlay_entities=(E_VELOCITY, E_POINTS, E_LOST, E_TRACKS, E_REGIONS, E_MATCHES),
    mount="nadir",
    readouts=readouts,
    truth_readouts=truth_readouts,
    primary=primary,
    truth_primary="speed_mps",
    frame_error=frame_error,
    error_unit="% of the true speed",
    error_cap=100.0,
)
