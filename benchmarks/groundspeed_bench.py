"""``uavtune bench groundspeed``: accuracy and time of both ground-speed methods, against truth.

Every figure is measured in the same run as its baseline (OpenCV's ``lk_track.py`` way, see
pipelines/groundspeed/baseline.py), on generated flights with exact truth (uavtune.synth.nadir), and
over the public aerial images as terrain (generated motion, exact truth) and on the real Brighton
strip when ``$UAVTUNE_DATA/aerial`` is present. Times are
medians over frames with OpenCV on one thread; other load on the machine moves them, so compare
methods within one run rather than across runs.

Run with ``uavtune bench groundspeed`` or ``python -m uavtune.benchmarks.groundspeed_bench [--quick]``.
"""

from __future__ import annotations

import csv
import os
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

import uavtune.pipelines as pipelines
from uavtune.pipelines.base import Context, Frame, Telemetry
from uavtune.pipelines.camera import CameraModel
from uavtune.pipelines.groundspeed.baseline import NaiveLK
from uavtune.resources import public_data_dir

BRIGHTON = public_data_dir() / "aerial" / "brighton_beach"
#: other terrain: (label, image under $UAVTUNE_DATA/aerial, metres per image pixel, flight altitude m)
TERRAINS = (
    # the NAIP tile (5 m per pixel) stretched to 0.25 m: a smooth field, 4 frame pixels per texel
    ("NAIP field, smooth", "naip/m_4709963_se_14_1_20200831.tif", 0.25, 40.0),
    ("NAIP, sharp", "naip/m_4709963_se_14_1_20200831.tif", 0.06, 20.0),
    ("Brighton orthophoto", "brighton_beach/brighton_beach.jpg", 0.1, 40.0),
    # a survey photo at its own scale (DJI FC300S at 40 m, halved): lawn, paths, sand
    ("Brighton photo, lawn", "brighton_beach/images/DJI_0018.jpg", 0.034, 25.0),
)


def flight_set(quick: bool = False):
    """The generated flights of the accuracy benchmark: calm, yaw with motion blur, climb under
    barrel distortion, 20 px per frame, a low flight with gain drift, a high one with attitude wobble."""
    from uavtune.synth.nadir import FlightSpec

    n = 30 if quick else 60
    base = FlightSpec(width=960, height=540, fps=30.0, n_frames=n, altitude_m=40.0, speed_mps=6.0, noise_sigma=1.0)
    flights = {
        "calm": replace(base, seed=1),
        "yaw15+blur": replace(
            base, seed=2, speed_mps=10.0, course_deg=60.0, yaw_rate_dps=15.0, blur_exposure=0.3, noise_sigma=2.0
        ),
        "climb+barrel": replace(
            base, seed=3, alt_rate_mps=2.0, yaw_rate_dps=-10.0, course_deg=200.0, dist=(-0.08, 0.01, 0.0, 0.0, 0.0)
        ),
        "20px/frame": replace(
            base,
            seed=4,
            speed_mps=34.0,
            course_deg=300.0,
            yaw_rate_dps=8.0,
            blur_exposure=0.5,
            noise_sigma=3.0,
            dist=(-0.05, 0.0, 0.0, 0.0, 0.0),
        ),
        "low+gain": replace(
            base,
            seed=5,
            altitude_m=20.0,
            speed_mps=6.0,
            course_deg=135.0,
            yaw_rate_dps=15.0,
            gain_drift=0.05,
            noise_sigma=2.0,
        ),
        "high+wobble": replace(
            base,
            seed=6,
            altitude_m=100.0,
            speed_mps=15.0,
            course_deg=100.0,
            roll_amp_deg=3.0,
            pitch_amp_deg=3.0,
            attitude_period_s=3.0,
        ),
    }
    if quick:
        flights = {k: flights[k] for k in ("calm", "yaw15+blur", "20px/frame")}
    return flights


def _wrap(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


def _methods():
    return {
        "corners": pipelines.get_pipeline("groundspeed.corners"),
        "edges": pipelines.get_pipeline("groundspeed.edges"),
        "naive (lk_track)": NaiveLK,
    }


def accuracy(quick: bool = False) -> dict:
    from uavtune.synth.nadir import camera_for, render_flight

    methods = _methods()
    stats = {m: {"speed_err": [], "heading_err": [], "n": 0, "est": 0, "ms": []} for m in methods}
    per_flight = []
    for fname, spec in flight_set(quick).items():
        frames = list(render_flight(spec))
        cam = camera_for(spec)
        row = {"flight": fname}
        for mname, cls in methods.items():
            pipe = cls({}, Context(camera=cam))
            errs = []
            for fr, truth in frames:
                t0 = time.perf_counter()
                r = pipe.step(fr)
                dt_ms = (time.perf_counter() - t0) * 1e3
                if fr.index == 0:
                    continue
                st = stats[mname]
                st["n"] += 1
                st["ms"].append(dt_ms)
                if r.ok:
                    st["est"] += 1
                    ts = truth["speed_mps"]
                    e = abs(r.speed_mps - ts) / ts * 100.0
                    st["speed_err"].append(e)
                    errs.append(e)
                    st["heading_err"].append(abs(_wrap(r.heading_deg - truth["heading_deg"])))
            row[mname] = statistics.median(errs) if errs else float("nan")
        per_flight.append(row)
    return {"stats": stats, "per_flight": per_flight}


def terrains(quick: bool = False) -> list[dict] | None:
    """Generated motion over the public aerial images (straight; yawing with blur): frames with an
    estimate and the speed error of each method, and of the edges method with fixed Canny
    thresholds (``canny_adaptive`` off) as its baseline. None when the images are not there."""
    from uavtune.synth.nadir import FlightSpec, camera_for, render_flight

    root = public_data_dir() / "aerial"
    todo = [t for t in TERRAINS if (root / t[1]).exists()]
    if not todo:
        return None
    methods = {
        "corners": ("groundspeed.corners", {}),
        "edges": ("groundspeed.edges", {}),
        "edges, fixed Canny": ("groundspeed.edges", {"canny_adaptive": False}),
    }
    rows = []
    for label, rel, mpp, alt in todo[:2] if quick else todo:
        base = FlightSpec(
            n_frames=20 if quick else 45,
            altitude_m=alt,
            speed_mps=6.0,
            course_deg=35.0,
            noise_sigma=1.5,
            texture=str(root / rel),
            texture_mpp=mpp,
            seed=3,
        )
        for motion, spec in (
            ("straight", base),
            ("yaw+blur", replace(base, speed_mps=9.0, course_deg=250.0, yaw_rate_dps=12.0, blur_exposure=0.4, seed=4)),
        ):
            frames = list(render_flight(spec))
            row = {"terrain": label, "motion": motion}
            for mname, (pname, params) in methods.items():
                pipe = pipelines.get_pipeline(pname)(params, Context(camera=camera_for(spec)))
                errs = []
                for fr, truth in frames:
                    r = pipe.step(fr)
                    if fr.index and r.ok:
                        errs.append(abs(r.speed_mps - truth["speed_mps"]) / truth["speed_mps"] * 100.0)
                row[mname] = (len(errs), len(frames) - 1, statistics.median(errs) if errs else float("nan"))
            rows.append(row)
    return rows


def timing(quick: bool = False) -> dict:
    """Median ms per frame, one thread, at 960x540 and from 1920x1080 input.

    Both wall time and this thread's CPU time (``time.thread_time``) are kept: on a shared,
    loaded machine the wall time includes waiting for a core, the CPU time does not."""
    from uavtune.synth.nadir import FlightSpec, camera_for, render_flight

    out = {}
    n = 30 if quick else 60
    for size in ((960, 540), (1920, 1080)):
        spec = FlightSpec(
            width=size[0], height=size[1], n_frames=n, speed_mps=8.0, yaw_rate_dps=5.0, noise_sigma=1.0, seed=11
        )
        frames = [f for f, _ in render_flight(spec)]
        cam = camera_for(spec)
        for mname, cls in _methods().items():
            pipe = cls({}, Context(camera=cam))
            ms, cpu = [], []
            for fr in frames:
                t0, c0 = time.perf_counter(), time.thread_time()
                pipe.step(fr)
                ms.append((time.perf_counter() - t0) * 1e3)
                cpu.append((time.thread_time() - c0) * 1e3)
            out[(mname, size)] = statistics.median(ms[1:])
            out[(mname, size, "cpu")] = statistics.median(cpu[1:])
    return out


def brighton() -> list[dict] | None:
    """The real strip: displacement per pair against the GPS distance between the shots."""
    if not (BRIGHTON / "exif_metadata.csv").exists():
        return None
    from uavtune.io.presets import load_preset
    from uavtune.resources import bundled_presets_dir

    rows = list(csv.DictReader(open(BRIGHTON / "exif_metadata.csv")))
    # DJI FC300S: EXIF focal length 3.61 mm on a 1/2.3" sensor 6.17 mm wide (4000 px native,
    # the 16:9 shots keep the full width); the images here are downscaled to 2000 px wide.
    # (The 35 mm equivalent, 20 mm on the 43.3 mm diagonal, gives 1156 px: 1.2 % less.)
    f = float(rows[0]["focal_mm"]) / 6.17 * 2000.0
    cam = CameraModel(2000, 1125, f, f, 999.5, 561.5)
    preset = load_preset(bundled_presets_dir() / "photo-pairs.json")
    pipe = pipelines.get_pipeline("groundspeed.corners")(preset.params, Context(camera=cam))
    out = []
    t = 0.0
    for i, r in enumerate(rows):
        img = cv2.imread(str(BRIGHTON / "images" / (Path(r["file"]).stem + ".jpg")))
        if i:
            t += float(r["dt_from_prev_s"])
        res = pipe.step(Frame(i, t, img, Telemetry(altitude_m=float(r["RelativeAltitude"]))))
        if i:
            gps = float(r["dist_from_prev_m"])
            est = res.speed_mps * res.dt_s if res.ok else None
            out.append(
                {"pair": f"{rows[i - 1]['file'][:8]}->{r['file'][:8]}", "gps_m": gps, "est_m": est, "n": res.n_points}
            )
    return out


def video_throughput(seconds: float = 4.0) -> dict:
    """`uavtune run` on a 1080p 30 fps video with groundspeed.corners: frames/s including decode."""
    from uavtune.session import Inputs, build_session
    from uavtune.synth.nadir import FlightSpec, write_flight

    tmp = Path(tempfile.mkdtemp(prefix="uavtune-bench-"))
    spec = FlightSpec(
        width=1920,
        height=1080,
        fps=30.0,
        n_frames=int(30 * seconds),
        speed_mps=8.0,
        yaw_rate_dps=5.0,
        noise_sigma=1.0,
        seed=21,
    )
    write_flight(spec, tmp / "f1080")
    sess = build_session(
        Inputs(
            source=str(tmp / "f1080" / "flight.mp4"),
            pipeline="groundspeed.corners",
            camera=str(tmp / "f1080" / "camera.json"),
            telemetry=str(tmp / "f1080" / "telemetry.csv"),
        )
    )
    # decode only
    t0 = time.perf_counter()
    n0 = sum(1 for _ in sess.source)
    t_dec = time.perf_counter() - t0
    sess = build_session(sess.inputs)
    pipe = sess.make_pipeline()
    t0 = time.perf_counter()
    n = 0
    for fr in sess.frames():
        pipe.step(fr)
        n += 1
    t_all = time.perf_counter() - t0
    return {"frames": n, "decode_fps": n0 / t_dec, "run_fps": n / t_all}


def bench_groundspeed(quick: bool = False) -> int:
    cv2.setNumThreads(1)
    print(f"# uavtune bench groundspeed ({'quick' if quick else 'full'}), OpenCV {cv2.__version__}, one thread\n")
    acc = accuracy(quick)
    print("## accuracy on generated flights (frame 0 excluded)")
    print(f"{'method':18s} {'median %':>9s} {'p95 %':>7s} {'heading med':>12s} {'coverage':>9s} {'ms/frame':>9s}")
    for m, st in acc["stats"].items():
        se = np.array(st["speed_err"])
        he = np.array(st["heading_err"])
        med = np.median(se) if len(se) else float("nan")
        p95 = np.percentile(se, 95) if len(se) else float("nan")
        hm = np.median(he) if len(he) else float("nan")
        cov = st["est"] / max(1, st["n"]) * 100
        print(f"{m:18s} {med:9.3f} {p95:7.3f} {hm:11.3f}d {cov:8.1f}% {np.median(st['ms']):9.2f}")
    print("\nper flight, median speed error %:")
    names = list(acc["stats"])
    print(f"{'flight':14s} " + " ".join(f"{n:>17s}" for n in names))
    for row in acc["per_flight"]:
        print(f"{row['flight']:14s} " + " ".join(f"{row[n]:17.3f}" for n in names))

    print("\n## time per frame (median ms, one thread; wall and CPU time of the thread)")
    tm = timing(quick)
    print(f"{'method':18s} {'960x540 wall':>13s} {'cpu':>6s} {'1920x1080 wall':>15s} {'cpu':>6s}")
    for m in names:
        print(
            f"{m:18s} {tm[(m, (960, 540))]:13.2f} {tm[(m, (960, 540), 'cpu')]:6.2f} "
            f"{tm[(m, (1920, 1080))]:15.2f} {tm[(m, (1920, 1080), 'cpu')]:6.2f}"
        )
    print(f"load average during the run: {os.getloadavg()[0]:.1f} (2 cores)")
    base = tm[("naive (lk_track)", (960, 540))]
    print("ratio to naive at 960x540: " + ", ".join(f"{m} {tm[(m, (960, 540))] / base:.2f}x" for m in names))

    print("\n## other terrain: generated motion over the public aerial images (960x540, noise 1.5)")
    tr = terrains(quick)
    if tr is None:
        print(f"skipped: {public_data_dir() / 'aerial'} is not present (set UAVTUNE_DATA)")
    else:
        ms = [k for k in tr[0] if k not in ("terrain", "motion")]
        print(f"{'terrain':22s} {'motion':9s} " + " ".join(f"{m + ': est, median %':>30s}" for m in ms))
        for row in tr:
            cells = [f"{row[m][0]:>2d}/{row[m][1]}, {row[m][2]:6.2f}" for m in ms]
            print(f"{row['terrain']:22s} {row['motion']:9s} " + " ".join(f"{c:>30s}" for c in cells))

    print("\n## Brighton strip (real nadir photos 7 s apart)")
    b = brighton()
    if b is None:
        print(f"skipped: {BRIGHTON} is not present (set UAVTUNE_DATA)")
    else:
        ratios = []
        for r in b:
            est = "none" if r["est_m"] is None else f"{r['est_m']:.2f} m"
            ratio = "" if r["est_m"] is None else f"{(r['est_m'] / r['gps_m'] - 1) * 100:+.1f} %"
            if r["est_m"] is not None:
                ratios.append(r["est_m"] / r["gps_m"])
            print(f"{r['pair']}: GPS {r['gps_m']:.2f} m, estimated {est} {ratio} ({r['n']} inliers)")
        if ratios:
            print(
                f"median estimated/GPS: {np.median(ratios):.3f} ({(np.median(ratios) - 1) * 100:+.1f} %), "
                f"{len(ratios)}/{len(b)} pairs with an estimate"
            )

    print("\n## uavtune run throughput, 1080p 30 fps mp4v video, groundspeed.corners")
    v = video_throughput(2.0 if quick else 4.0)
    print(
        f"{v['frames']} frames: decode only {v['decode_fps']:.1f} fps, decode + corners {v['run_fps']:.1f} fps "
        f"(ratio {v['run_fps'] / v['decode_fps']:.2f})"
    )
    return 0


if __name__ == "__main__":  # python -m uavtune.benchmarks.groundspeed_bench [--quick]
    import argparse

    ap = argparse.ArgumentParser(
        prog="python -m uavtune.benchmarks.groundspeed_bench", description=__doc__.splitlines()[0]
    )
    ap.add_argument("--quick", action="store_true", help="fewer and shorter flights")
    raise SystemExit(bench_groundspeed(quick=ap.parse_args().quick))
