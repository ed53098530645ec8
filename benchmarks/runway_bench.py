"""Benchmark of the ``runway`` pipeline: Oxford pairs, generated approaches, the bundled sample.

1. Oxford sequences (``$UAVTUNE_DATA/homography/oxford``: graf, boat, leuven; img1 -> img2..img6
   with the ground-truth H1toNp). Each pair runs exactly as ``uavtune run imgN --pipeline runway
   --reference img1`` does (uavtune.session builds the pipeline and loads the reference), for three
   methods side by side: ``ncc`` (Harris + NCC + own RANSAC / normalized DLT, the defaults),
   ``orb`` (ORB features + own RANSAC, then one pre-warped NCC pass: the default ``refine_ncc``),
   ``orb (pure)`` (without that pass) and the reference ``sift`` + OpenCV's USAC_MAGSAC.
   Error = mean distance of the four image corners of img1 mapped by the estimate and by the
   truth (px); a pair without an estimate counts as a failure (infinite error).
2. Generated approaches (uavtune.synth.approach, 960 x 540, 3 deg glide path): clips whose camera stays
   within 2 deg attitude and 10 m position of the reference's nominal pose, for several runways
   of the LARD database (dimensions stored in the specs), reference distances and seeds; the
   default ``ncc`` matcher with tracking. Error = mean distance of the four runway corners of
   the runway JSON mapped by the estimate and by the truth (px, frame pixels). Time per frame
   (wall clock of ``pipeline.step``) at 960 x 540.
3. The bundled sample (samples/approach, the mp4 video: 120 m along the glide path, so far more
   motion than 10 m) with and without tracking, when it is present.
4. Whole approaches (uavtune.synth.approach.whole_approach: from 500-1000 m to 60-100 m before
   the aim point on one reference rendered at the start, over the seed's terrain and runway,
   with navigation error and noise) for ncc, ssd, orb and sift side by side: the error of the
   visible runway outline (:func:`runway_error`) by distance bin and the share of frames with an
   estimate. The seeds are not those the defaults were chosen on.

Run with ``uavtune bench runway`` or
``python -m uavtune.benchmarks.runway_bench [--quick] [--skip-oxford] [--skip-approach] [--skip-whole]``.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import math
import os
import sys
import time

import numpy as np

from uavtune.resources import bundled_samples_dir, public_data_dir  # noqa: E402

OXFORD = public_data_dir() / "homography" / "oxford"
METHODS = [
    ("ncc", {}),
    ("orb", {"matcher": "orb"}),
    ("orb (pure)", {"matcher": "orb", "refine_ncc": "false"}),
    ("sift+magsac", {"matcher": "sift", "estimator": "magsac", "refine_ncc": "false"}),
]


def _session_pipeline(image: str, reference: str, overrides: dict):
    from uavtune.session import Inputs, build_session

    sess = build_session(
        Inputs(
            source=image,
            pipeline="runway",
            overrides=[f"{k}={v}" for k, v in overrides.items()],
            files={"reference": reference},
        )
    )
    return sess, sess.make_pipeline()


def oxford() -> int:
    import cv2

    from uavtune.pipelines.runway.homography import corner_error

    if not (OXFORD / "graf" / "img1.png").is_file():
        print(f"Oxford data not found at {OXFORD}: skipped (set UAVTUNE_DATA)")
        return 0
    errs: dict[str, list[float]] = {m: [] for m, _ in METHODS}
    times: dict[str, list[float]] = {m: [] for m, _ in METHODS}
    pairs = []
    print("Oxford img1 -> imgN: mean corner error (px), inliers/matches; '-' = no estimate")
    print(f"{'pair':12s}" + "".join(f"{m:>24s}" for m, _ in METHODS))
    for seq in ("graf", "boat", "leuven"):
        ref = str(OXFORD / seq / "img1.png")
        h, w = cv2.imread(ref).shape[:2]
        corners = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], float)
        for n in range(2, 7):
            img = str(OXFORD / seq / f"img{n}.png")
            Ht = np.loadtxt(OXFORD / seq / f"H1to{n}p")
            cells = []
            for m, over in METHODS:
                sess, pipe = _session_pipeline(img, ref, over)
                frame = next(iter(sess.frames(prefetch=0)))
                t = time.perf_counter()
                res = pipe.step(frame)
                times[m].append((time.perf_counter() - t) * 1e3)
                e = corner_error(res.H, Ht, corners) if res.ok else math.inf
                errs[m].append(e)
                cells.append(
                    f"{e:9.2f} ({res.n_inliers:4d}/{res.n_matches:4d})"
                    if math.isfinite(e)
                    else f"{'-':>9s} ({res.n_inliers:4d}/{res.n_matches:4d})"
                )
                sess.source.close()
            pairs.append((seq, n))
            print(f"{seq + ' 1->' + str(n):12s}" + "".join(f"{c:>24s}" for c in cells))
    print()
    print(
        f"{'method':14s}{'estimated':>10s}{'mean err':>10s}{'median':>9s}"
        f"{'<1px':>7s}{'<3px':>7s}{'<5px':>7s}{'ms/pair':>9s}"
    )
    for m, _ in METHODS:
        e = np.array(errs[m])
        fin = e[np.isfinite(e)]
        print(
            f"{m:14s}{len(fin):>6d}/{len(e):<3d}{(fin.mean() if len(fin) else math.nan):>10.2f}"
            f"{np.median(e):>9.2f}{np.mean(e < 1):>7.0%}{np.mean(e < 3):>7.0%}{np.mean(e < 5):>7.0%}"
            f"{np.median(times[m]):>9.0f}"
        )
    print("(mean err over the pairs with an estimate; the shares count failures as misses)")
    # the pipeline's accuracy targets
    idx = {p: i for i, p in enumerate(pairs)}
    ok_ncc = all(errs["ncc"][idx[(s, n)]] <= 3 for s, n in (("leuven", 2), ("leuven", 3), ("graf", 2)))
    orb_ok = all(
        errs["orb"][idx[(s, n)]] <= 5
        for s in ("graf", "boat", "leuven")
        for n in (2, 3, 4)
        if errs["sift+magsac"][idx[(s, n)]] <= 5
    )
    print(f"target ncc <= 3 px on leuven 1->2, 1->3 and graf 1->2: {'met' if ok_ncc else 'NOT met'}")
    print(f"target orb <= 5 px on every 1->2..4 pair where SIFT+MAGSAC is: {'met' if orb_ok else 'NOT met'}")
    return 0


# -- generated approaches --------------------------------------------------------------------------
from uavtune.synth.approach import RUNWAYS  # noqa: E402


def approach_specs(quick: bool):
    from uavtune.synth.approach import ApproachSpec

    specs = []
    dists = (500.0, 700.0, 900.0, 1100.0)
    n = 2 if quick else 6
    for k in range(n):
        ap, rwid, L, wid = RUNWAYS[k % len(RUNWAYS)]
        d = dists[k % len(dists)]
        # <= 4 m along the glide path + <= 6 m navigation error: <= 10 m from the reference pose
        specs.append(
            ApproachSpec(
                n_frames=15 if quick else 30,
                airport=ap,
                runway_id=rwid,
                runway_length_m=L,
                runway_width_m=wid,
                ref_distance_m=d,
                start_m=d + 4.0,
                end_m=d - 4.0,
                att_err_deg=2.0,
                pos_err_m=6.0,
                seed=10 + k,
            )
        )
    return specs


def approaches(quick: bool) -> int:
    import cv2

    import uavtune.pipelines as pipelines
    from uavtune.io.runway import runway_from_dict
    from uavtune.pipelines.base import Context, Frame
    from uavtune.pipelines.runway.homography import corner_error
    from uavtune.synth.approach import ApproachRenderer

    print("Generated approaches (960 x 540, ncc + own RANSAC/DLT + tracking): runway corner error (px)")
    print(
        f"{'runway':8s}{'ref dist':>9s}{'frames':>7s}{'max pos':>8s}{'max att':>8s}"
        f"{'median':>8s}{'<1px':>7s}{'<3px':>7s}"
        f"{'ms med':>8s}{'ms p90':>8s}"
    )
    all_e, all_t, all_c = [], [], []
    for spec in approach_specs(quick):
        r = ApproachRenderer(spec)
        ref = r.reference()
        rw = runway_from_dict(r.runway_json())
        pipe = pipelines.get_pipeline("runway")({}, Context(camera=r.camera, extra={"reference": ref, "runway": rw}))
        errs, times, cpus, pos, att = [], [], [], [], []
        for i in range(spec.n_frames):
            img = r.render(i)
            row = r.truth_row(i)
            pos.append(row["pos_err_m"])
            att.append(row["att_err_deg"])
            t, c = time.perf_counter(), time.thread_time()
            res = pipe.step(Frame(i, i / spec.fps, img))
            dt = (time.perf_counter() - t) * 1e3
            if res.mode == "track":
                times.append(dt)
                cpus.append((time.thread_time() - c) * 1e3)
            errs.append(corner_error(res.H, r.truth_h(i), rw.corners) if res.ok else math.inf)
        e = np.array(errs)
        all_e += errs
        all_t += times
        all_c += cpus
        print(
            f"{spec.airport + ' ' + spec.runway_id:8s}{spec.ref_distance_m:>8.0f}m{spec.n_frames:>7d}{max(pos):>7.1f}m"
            f"{max(att):>7.2f}d{np.median(e):>8.3f}{np.mean(e < 1):>7.0%}{np.mean(e < 3):>7.0%}"
            f"{np.median(times):>8.1f}{np.percentile(times, 90):>8.1f}"
        )
    e = np.array(all_e)
    print(
        f"{'all':8s}{'':>9s}{len(e):>7d}{'':>16s}{np.median(e):>8.3f}{np.mean(e < 1):>7.0%}{np.mean(e < 3):>7.0%}"
        f"{np.median(all_t):>8.1f}{np.percentile(all_t, 90):>8.1f}"
    )
    print(
        f"time per tracked frame: wall median {np.median(all_t):.1f} ms, CPU (this thread; OpenCV threads "
        f"{cv2.getNumThreads()}) median {np.median(all_c):.1f} ms; load average {os.getloadavg()[0]:.1f} on "
        f"{os.cpu_count()} CPUs"
    )
    print(
        f"targets: median <= 1 px: {'met' if np.median(e) <= 1 else 'NOT met'}; >= 95 % within 3 px: "
        f"{'met' if np.mean(e < 3) >= 0.95 else 'NOT met'}; <= 15 ms per tracked frame (wall median): "
        f"{'met' if np.median(all_t) <= 15 else 'NOT met'}"
    )
    return 0


# -- whole approaches ------------------------------------------------------------------------------
WHOLE_MATCHERS = ("ncc", "ssd", "orb", "sift")
# the same run without what the defaults add (the figures the pipeline's choices rest on)
WHOLE_VARIANTS = (
    ("ncc, no key-frames", {"keyframes": False}),
    ("ncc, no drift check", {"drift_check": False}),
    ("ncc, predict last H", {"predict": "last"}),
    ("ncc, tracking as acq.", {"track_patch": 11, "track_median_kernel": 3}),
)
DISTANCE_BINS = (
    (600.0, math.inf, "> 600 m"),
    (300.0, 600.0, "300-600"),
    (150.0, 300.0, "150-300"),
    (0.0, 150.0, "< 150 m"),
)


def visible_runway(Ht: np.ndarray, corners: np.ndarray, w: int, h: int) -> np.ndarray:
    """The runway outline the frame shows (frame px): the quadrilateral mapped by the truth and
    clipped to the half-space in front of the camera and to the image
    (uavtune.pipelines.runway.geometry.visible_polygon). Near the end of an approach the
    threshold is behind the camera; the far corners and the points where the runway's edges
    leave the image stand in for it."""
    from uavtune.pipelines.runway.geometry import visible_polygon

    return visible_polygon(Ht, corners, w, h)


def runway_error(H: np.ndarray | None, Ht: np.ndarray, corners: np.ndarray, w: int, h: int) -> float:
    """Mean distance (frame px) between the visible runway outline's vertices and where the
    estimate puts the reference points they show; inf without an estimate, nan when no runway
    is in view."""
    from uavtune.pipelines.runway.homography import transfer

    if H is None:
        return math.inf
    x = visible_runway(Ht, corners, w, h)
    if len(x) == 0:
        return math.nan
    return float(np.linalg.norm(transfer(H, transfer(np.linalg.inv(Ht), x)) - x, axis=1).mean())


def outline_scale(Ht: np.ndarray, corners: np.ndarray, w: int, h: int) -> float:
    """How many frame px one reference px becomes at the visible runway outline (the mean of
    the truth's linear scale at its vertices; nan when no runway is in view): 3 px of the
    outline's error there is 3 / this many reference px."""
    from uavtune.pipelines.runway.anchors import local_scale
    from uavtune.pipelines.runway.homography import transfer

    x = visible_runway(Ht, corners, w, h)
    if len(x) == 0:
        return math.nan
    return float(np.mean([local_scale(Ht, q) for q in transfer(np.linalg.inv(Ht), x)]))


def outline_offset(H: np.ndarray | None, Ht: np.ndarray, corners: np.ndarray, w: int, h: int) -> float:
    """How far the outline the overlay draws lies from the runway's true outline in the frame
    (frame px): each visible polygon's vertices against the other's runway edges (the image
    border's edges of a clipped polygon left out), the larger of the two means. Unlike
    :func:`runway_error` it does not count a slide of the near ground along the runway's own
    edges, which leaves the drawn outline where it was; inf without an estimate, nan when no
    runway is in view."""
    from uavtune.pipelines.runway.geometry import visible_polygon

    if H is None:
        return math.inf
    t = visible_polygon(Ht, corners, w, h)
    if len(t) == 0:
        return math.nan
    e = visible_polygon(H, corners, w, h)
    if len(e) < 3:
        return math.inf

    def runway_edges(poly):
        """The edges that are the runway's (not the image border's), and the vertices on them (a
        corner of the frame the clipped outline fills is no place on the runway)."""
        a, b = poly, np.roll(poly, -1, axis=0)
        tol = 1e-6
        on_border = np.zeros(len(poly), bool)
        for k, edge in ((0, 0.0), (0, w - 1.0), (1, 0.0), (1, h - 1.0)):
            on_border |= (np.abs(a[:, k] - edge) < tol) & (np.abs(b[:, k] - edge) < tol)
        keep = ~on_border
        return a[keep], b[keep], poly[keep | np.roll(keep, 1)]

    def mean_to(poly_from, poly):
        pts = runway_edges(poly_from)[2]
        a, b, _ = runway_edges(poly)
        if not len(a) or not len(pts):
            return math.inf
        ab = b - a
        f = np.einsum("pij,ij->pi", pts[:, None, :] - a[None], ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
        q = a[None] + np.clip(f, 0, 1)[..., None] * ab[None]
        return float(np.linalg.norm(pts[:, None, :] - q, axis=2).min(axis=1).mean())

    return max(mean_to(t, e), mean_to(e, t))


def corners_in_view(
    H: np.ndarray | None, Ht: np.ndarray, corners: np.ndarray, w: int, h: int, beyond: int = 0
) -> float:
    """Mean distance (frame px) between where the estimate and the truth put the runway's own
    four corners, over those the truth puts in the image (in front of the camera; with ``beyond``
    px, also those that far outside it); inf without an estimate, nan when none is in view. Past
    the threshold only the far corners count."""
    from uavtune.pipelines.runway.homography import transfer
    from uavtune.pipelines.runway.matching import inside

    c = np.asarray(corners, np.float64).reshape(-1, 2)
    c = c[c @ Ht[2, :2] + Ht[2, 2] > 1e-9]  # in front of the camera
    x = transfer(Ht, c)
    seen = inside(x, w, h, -int(beyond))
    if not seen.any():
        return math.nan
    if H is None:
        return math.inf
    return float(np.linalg.norm(transfer(H, c[seen]) - x[seen], axis=1).mean())


def aim_error(H: np.ndarray | None, Ht: np.ndarray, touchdown: np.ndarray) -> float:
    """Distance (frame px) between where the estimate and the truth put the touchdown aim point;
    inf without an estimate."""
    from uavtune.pipelines.runway.homography import transfer

    if H is None:
        return math.inf
    x = np.asarray(touchdown, np.float64).reshape(1, 2)
    return float(np.linalg.norm(transfer(H, x) - transfer(Ht, x)))


def _bin_medians(v: np.ndarray, d: np.ndarray, fmt: str) -> str:
    """The median of ``v`` in each of DISTANCE_BINS (by the distances ``d``), formatted; '-' for an
    empty bin."""
    out = ""
    for lo, hi, _ in DISTANCE_BINS:
        b = (d >= lo) & (d < hi)
        out += fmt.format(np.median(v[b])) if b.any() else f"{'-':>15s}"
    return out


def _binned_table(rows: dict, key: str, title: str, note: str) -> None:
    """Print one per-frame error ``key`` of ncc and orb by distance bin, the share within 3 px and
    the median (frames where it is undefined left out), then ``note``."""
    print(f"{title:30s}" + "".join(f"{b[2]:>15s}" for b in DISTANCE_BINS) + f"{'<3px':>8s}{'median':>8s}")
    for m in ("ncc", "orb"):
        v, d = np.array(rows[m][key]), np.array(rows[m]["d"])
        keep = ~np.isnan(v)
        line = f"{'  ' + m:30s}" + _bin_medians(v[keep], d[keep], "{:>15.2f}")
        print(line + f"{np.mean(v[keep] < 3):>8.0%}{np.median(v[keep]):>8.2f}")
    print(note)


def whole(
    quick: bool,
    seeds=None,
    frames: int | None = None,
    start: float | None = None,
    size=(960, 540),
    terrain: str = "farmland",
) -> int:
    import cv2

    import uavtune.pipelines as pipelines
    from uavtune.io.runway import runway_from_dict
    from uavtune.pipelines.base import Context, Frame
    from uavtune.synth.approach import ApproachRenderer, whole_approach

    seeds = seeds or ((201,) if quick else (201, 202, 203, 204))
    n = frames or (90 if quick else 180)
    width, height = size  # not H: that name holds each frame's estimate below
    configs = [(m, {"matcher": m}) for m in WHOLE_MATCHERS] + list(WHOLE_VARIANTS)
    rows = {m: {"e": [], "d": [], "t": [], "m": [], "a": [], "o": [], "c": [], "c2": []} for m, _ in configs}
    scales, scale_d = [], []
    print(
        f"Whole approaches ({width} x {height}, {n} frames each, {terrain}, one reference at the start; "
        "default settings)"
    )
    print("  (each approach rendered once; every configuration runs on the same frames)")
    for sd in seeds:
        spec = whole_approach(sd, n_frames=n, width=width, height=height, terrain=terrain)
        if start is not None:  # first sight (and the reference) farther out or nearer
            spec = dataclasses.replace(spec, start_m=start, ref_distance_m=start)
        r = ApproachRenderer(spec)
        ref, rw = r.reference(), runway_from_dict(r.runway_json())
        imgs = [r.render(i) for i in range(n)]
        dist = [spec.aim_m - p.C[0] for p in r.poses]
        truths = [r.truth_h(i) for i in range(n)]
        scales += [outline_scale(Ht, rw.corners, spec.width, spec.height) for Ht in truths]
        scale_d += dist
        print(
            f"  seed {sd}: {spec.airport} {spec.runway_id}, {spec.start_m:.0f} -> {spec.end_m:.0f} m, navigation error "
            f"{spec.att_err_deg:g} deg / {spec.pos_err_m:g} m, noise {spec.noise_sigma:g}, "
            f"visibility {spec.visibility_m:.0f} m"
        )
        for m, over in configs:
            pipe = pipelines.get_pipeline("runway")(
                over, Context(camera=r.camera, extra={"reference": ref, "runway": rw})
            )
            for i, img in enumerate(imgs):
                t = time.perf_counter()
                res = pipe.step(Frame(i, i / spec.fps, img))
                rows[m]["t"].append((time.perf_counter() - t) * 1e3)
                H = res.H if res.ok else None
                e = runway_error(H, truths[i], rw.corners, spec.width, spec.height)
                rows[m]["e"].append(e)
                rows[m]["d"].append(dist[i])
                rows[m]["a"].append(aim_error(H, truths[i], rw.touchdown))
                rows[m]["o"].append(outline_offset(H, truths[i], rw.corners, spec.width, spec.height))
                rows[m]["c"].append(corners_in_view(H, truths[i], rw.corners, spec.width, spec.height))
                rows[m]["c2"].append(
                    corners_in_view(H, truths[i], rw.corners, spec.width, spec.height, beyond=spec.height // 2)
                )
                if res.ok and res.keyframe_H is not None:
                    # the matching's own error: the estimate with its key-frame's H replaced by the truth
                    Hm = res.H @ np.linalg.inv(res.keyframe_H) @ truths[res.keyframe]
                    e = runway_error(Hm, truths[i], rw.corners, spec.width, spec.height)
                rows[m]["m"].append(e)
    head = f"{'matcher':21s}{'estimate':>9s}{'median':>8s}{'<1px':>6s}{'<3px':>6s}"
    head += "".join(f"{b[2]:>15s}" for b in DISTANCE_BINS) + f"{'ms med':>8s}"
    print(head)
    print(f"{'':44s}" + "".join(f"{'median (est.)':>15s}" for _ in DISTANCE_BINS))
    for m, _ in configs:
        e, d = np.array(rows[m]["e"]), np.array(rows[m]["d"])
        keep = ~np.isnan(e)
        e, d = e[keep], d[keep]
        line = f"{m:21s}{np.isfinite(e).mean():>9.1%}{np.median(e):>8.2f}{np.mean(e < 1):>6.0%}{np.mean(e < 3):>6.0%}"
        for lo, hi, _ in DISTANCE_BINS:
            b = (d >= lo) & (d < hi)
            line += f"{np.median(e[b]):>8.2f} ({np.isfinite(e[b]).mean():>4.0%})" if b.any() else f"{'-':>15s}"
        print(line + f"{np.median(rows[m]['t']):>8.1f}")
        if m in WHOLE_MATCHERS:
            em = np.array(rows[m]["m"])[keep]
            line = f"{'  matching alone':30s}{np.median(em):>8.2f}{np.mean(em < 1):>6.0%}{np.mean(em < 3):>6.0%}"
            print(line + _bin_medians(em, d, "{:>8.2f}       "))
    # the aim point (what a landing guidance reads) and how hard the outline's 3 px are
    print(f"{'aim point error, px':30s}" + "".join(f"{b[2]:>15s}" for b in DISTANCE_BINS) + f"{'<3px':>8s}")
    for m in ("ncc", "orb"):
        a_, d = np.array(rows[m]["a"]), np.array(rows[m]["d"])
        print(f"{'  ' + m:30s}" + _bin_medians(a_, d, "{:>15.2f}") + f"{np.mean(a_ < 3):>8.0%}")
    _binned_table(
        rows,
        "o",
        "drawn outline offset, px",
        "  (the outline the overlay draws against the true one: vertices to the other's edges; a slide along "
        "the runway's own edges does not count)",
    )
    _binned_table(
        rows,
        "c",
        "runway corners in view, px",
        "  (the runway's own four corners where the frame shows them; past the threshold the far corners)",
    )
    _binned_table(
        rows,
        "c2",
        "runway corners near the view, px",
        "  (the same, with the corners in front of the camera up to half a frame height outside the frame)",
    )
    sc, sd_ = np.array(scales), np.array(scale_d)
    print(f"{'frame px per reference px':30s}" + _bin_medians(sc[~np.isnan(sc)], sd_[~np.isnan(sc)], "{:>15.1f}"))
    print(
        "  (the truth's scale at the visible outline's vertices: 3 px of outline error there is 3 / this "
        "many reference px)"
    )
    print(
        "error: the visible runway outline's vertices (frame px); a frame without an estimate counts as a miss; "
        f"OpenCV threads {cv2.getNumThreads()}"
    )
    print(
        "matching alone: the same with the key-frame's own H replaced by the truth (what the frame's matches "
        "against its key-frame add; the rest is the key-frame chain's)"
    )
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    print("targets (ncc, orb): runway-corner error median <= 0.5 px, >= 98 % within 3 px, an estimate on >= 99 %")
    for m in ("ncc", "orb"):
        c, e = np.array(rows[m]["c"]), np.array(rows[m]["e"])
        c, est = c[~np.isnan(c)], np.isfinite(e[~np.isnan(e)]).mean()
        met = np.median(c) <= 0.5 and np.mean(c < 3) >= 0.98 and est >= 0.99
        v = e[~np.isnan(e)]
        print(
            f"  {m}: runway corners in view median {np.median(c):.2f} px, {np.mean(c < 3):.0%} within 3 px, "
            f"estimate {est:.0%}: {'met' if met else 'NOT met'} (outline vertices: median {np.median(v):.2f} px, "
            f"{np.mean(v < 3):.0%} within 3 px)"
        )
    return 0


def sample() -> int:
    import uavtune.pipelines as pipelines  # noqa: F401
    from uavtune.pipelines.runway.homography import corner_error
    from uavtune.session import Inputs, build_session

    d = bundled_samples_dir() / "approach"
    if not (d / "sample.json").is_file():
        print("samples/approach not generated (uavtune samples --regenerate): skipped")
        return 0
    import json

    truth = list(csv.DictReader(open(d / "truth.csv")))
    corners = np.array(json.loads((d / "runway.json").read_text())["corners"])
    print("Bundled sample (samples/approach/flight.mp4, mp4v): runway corner error (px)")
    for label, over in (("tracking", []), ("no tracking", ["tracking=false"])):
        sess = build_session(Inputs(source="sample:approach", overrides=over))
        pipe = sess.make_pipeline()
        errs, times = [], []
        for fr, t in zip(sess.frames(prefetch=0), truth):
            t0 = time.perf_counter()
            res = pipe.step(fr)
            times.append((time.perf_counter() - t0) * 1e3)
            Ht = np.array([float(t[f"h{i}{j}"]) for i in range(3) for j in range(3)]).reshape(3, 3)
            errs.append(corner_error(res.H, Ht, corners) if res.ok else math.inf)
        sess.source.close()
        e = np.array(errs)
        print(
            f"  {label:12s} frames {len(e)}  estimated {np.isfinite(e).sum()}  median {np.median(e):.3f}  "
            f"<1px {np.mean(e < 1):.0%}  <3px {np.mean(e < 3):.0%}  max {e.max():.2f}  ms/frame {np.median(times):.1f}"
        )
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer and shorter generated approaches")
    ap.add_argument("--skip-oxford", action="store_true")
    ap.add_argument("--skip-approach", action="store_true")
    ap.add_argument("--skip-whole", action="store_true", help="skip the whole approaches")
    ap.add_argument("--seeds", help="whole approaches: these seeds of whole_approach (comma-separated) instead")
    ap.add_argument("--frames", type=int, help="whole approaches: frames per approach (default 180)")
    ap.add_argument("--start", type=float, metavar="M", help="whole approaches: first sight M metres out")
    ap.add_argument("--size", default="960x540", metavar="WxH", help="whole approaches: frame size (default 960x540)")
    ap.add_argument(
        "--terrain",
        default="farmland",
        help="whole approaches: the terrain (farmland, arid, snow), several comma-separated, or all",
    )
    ap.add_argument(
        "--threads",
        type=int,
        default=1,
        help="OpenCV threads (default 1: the per-frame time is then the CPU cost of one core)",
    )
    a = ap.parse_args(argv)
    # every whole-approach option is checked before anything runs (the Oxford table takes minutes)
    from uavtune.synth.airfield import TERRAINS
    from uavtune.synth.approach import parse_size

    seeds = None
    if a.seeds:
        try:
            seeds = tuple(int(x) for x in a.seeds.split(","))
        except ValueError:
            print(f"error: --seeds {a.seeds!r}: expected comma-separated integers", file=sys.stderr)
            return 2
    try:
        size = parse_size(a.size)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if a.frames is not None and a.frames < 2:
        print(f"error: --frames {a.frames}: expected 2 or more", file=sys.stderr)
        return 2
    if a.start is not None and not a.start > 100:
        print(f"error: --start {a.start:g}: expected a first sight beyond 100 m", file=sys.stderr)
        return 2
    terrains = list(TERRAINS) if a.terrain == "all" else [t.strip() for t in a.terrain.split(",")]
    for t in terrains:
        if t not in TERRAINS:
            print(f"error: --terrain {t!r}: expected one of {', '.join(TERRAINS)}, or all", file=sys.stderr)
            return 2
    import cv2

    cv2.setNumThreads(a.threads)
    if not a.skip_oxford:
        oxford()
        print()
    if not a.skip_approach:
        approaches(a.quick)
        print()
        sample()
        print()
    if not a.skip_whole:
        for k, t in enumerate(terrains):
            if k:
                print()
            whole(a.quick, seeds, a.frames, a.start, size, t)
    return 0


if __name__ == "__main__":
    sys.exit(main())
