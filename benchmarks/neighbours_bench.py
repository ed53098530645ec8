"""Benchmark of the ``neighbours`` pipeline: time per frame, ranging, ID switches, real videos.

Run with ``uavtune bench neighbours`` or

    python -m uavtune.benchmarks.neighbours_bench [--quick] [--json OUT] [--data DIR]

(``--data``: the public data folder, default ``$UAVTUNE_DATA``).

1. Time per frame, split by stage (pre-processing, inference, decoding incl. NMS, tracking,
   localisation, follower), for FastestDet and YOLOX-nano at 1 and 2 onnxruntime threads, through
   the whole pipeline on a real 640x512 video (V_DRONE_001). Medians over frames after a warm-up.
   Other load on the machine moves the times: compare numbers within one run.
2. Ranging (uavtune.benchmarks.neighbours_ranging) on generated formation scenes
   (uavtune.synth.formation, exact truth), for two airframes: the round one that §4.3 of the CTU
   Prague bachelor thesis "Implementation of a computer vision algorithm for onboard detection of
   unmanned aircraft" assumes ("our UAVs have relatively round
   shape, their orientation has minimal influence on the width of their bounding boxes": a
   quadcopter inside a guard ring, ``guard="ring"``) and an open X / + quadcopter whose box width
   changes by about +-10 % with its yaw (the neighbours' yaw is random over +-180 deg). With truth
   boxes, for both ranging methods (``seed`` d = f L / l, ``angular``) and three widths L (the true
   apparent width of the model at that pose; the nominal width a user would set: the ring's
   diameter, or the open frame's tip-to-tip span D + 2 r; a calibrated L, the median apparent width
   over random poses from a separate scene); range error |d / d_true - 1| and direction error (angle
   between the estimated and the true position). Only neighbours wholly in the image and not
   overlapped by a nearer one count. Then with detections (the project's own detector,
   samples/uav_detector.onnx, and YOLOX-nano / FastestDet with classes aeroplane/bird/kite; matched
   to truth at IoU >= 0.3): recall and the same errors with the calibrated width.
3. ID switches of both trackers (``seed`` §4.2 and ``kalman``) on the generated scenes, fed (a) a
   simulated detector (truth boxes with jitter, misses, low-score stretches, duplicates and false
   positives; seeded) and (b) the detections of YOLOX-nano and of the project's own detector (open
   airframe). Tracks are matched to truth per frame (Hungarian, IoU >= 0.3); an ID switch is a truth
   neighbour matched to another track id than the last time it was matched (CLEAR-MOT). Also:
   coverage (truth boxes matched by a track) and false track-frames (tracks matched to nothing).
4. The real CC0 videos (``$UAVTUNE_DATA/drones/svanstrom``) with YOLOX-nano, class 4 "aeroplane" as
   UAV (COCO has no drone class): per video recall and precision of the detections at IoU 0.3
   against the labels (label row k = the k-th decoded frame, as ``$UAVTUNE_DATA/drones/SOURCES.md``
   says; shifting by one frame changes the mean IoU by < 0.01 on V_DRONE_001/002/013, whose drones
   move slowly); V_BIRD_001 has no drone: every class-4 detection there is a false alarm. Labels are
   MATLAB 1-based top-left corners: x - 1, y - 1 in pixel-centre coordinates. A baseline for
   UAV-specific models such as the project's own.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from uavtune.benchmarks.neighbours_ranging import (  # noqa: E402
    AIRFRAMES,
    UAV_LIKE,
    WIDTHS,
    calibrated_width,
    match_boxes,
    med,
    pct,
    ranging_detections,
    ranging_loose,
    ranging_tracks,
    ranging_truth,
    render_and_detect,
    scenes,
)
from uavtune.io.labels import read_drone_labels  # noqa: E402
from uavtune.pipelines.base import Frame  # noqa: E402
from uavtune.pipelines.neighbours import Detections, Neighbours  # noqa: E402
from uavtune.pipelines.neighbours.detector import Detector  # noqa: E402
from uavtune.pipelines.neighbours.tracking import make_tracker  # noqa: E402
from uavtune.resources import bundled_samples_dir, public_data_dir  # noqa: E402
from uavtune.synth.formation import FormationScene, truth_rows  # noqa: E402


# -- 1. timing ----------------------------------------------------------------------------------------
def bench_timing(models: dict[str, Path], video: Path, n_frames: int) -> list[dict]:
    cap = cv2.VideoCapture(str(video))
    frames = []
    while len(frames) < n_frames:
        ok, img = cap.read()
        if not ok:
            break
        frames.append(img)
    cap.release()
    fps = 30.0
    out = []
    for name, path in models.items():
        for threads in (1, 2):
            p = Neighbours({"model": str(path), "threads": threads, "classes": "4"})
            stages: dict[str, list[float]] = {}
            totals = []
            for k in range(2):  # warm-up
                p.step(Frame(k, k / fps, frames[k]))
            p.reset()
            for i, img in enumerate(frames):
                t0 = time.perf_counter()
                res = p.step(Frame(i, i / fps, img))
                totals.append((time.perf_counter() - t0) * 1e3)
                for k, v in res.timings_ms.items():
                    stages.setdefault(k, []).append(v)
            row = {
                "model": name,
                "threads": threads,
                "frames": len(frames),
                **{k: med(v) for k, v in stages.items()},
                "total_ms": med(totals),
            }
            row["post_ms"] = med(
                [
                    sum(stages[k][i] for k in ("decode", "tracking", "localisation", "follow"))
                    for i in range(len(frames))
                ]
            )
            row["fps"] = 1000.0 / row["total_ms"]
            out.append(row)
    return out


# -- 3. ID switches ---------------------------------------------------------------------------------------
def simulated_detections(rows, rng) -> Detections:
    boxes, scores = [], []
    for q in rows:
        if q["x1"] is None:
            continue
        p_miss = 0.1 + 0.6 * q["occluded"]
        if rng.random() < p_miss:
            continue
        w, h = q["x2"] - q["x1"], q["y2"] - q["y1"]
        b = np.array([q["x1"], q["y1"], q["x2"], q["y2"]]) + rng.normal(0, 1, 4) * [
            0.04 * w,
            0.04 * h,
            0.04 * w,
            0.04 * h,
        ]
        s = rng.uniform(0.12, 0.3) if rng.random() < 0.2 else rng.uniform(0.35, 0.95)
        boxes.append(b)
        scores.append(s)
        if rng.random() < 0.05:  # a duplicate box (the thesis' Fig. 5.7)
            boxes.append(b + rng.normal(0, 0.15 * w, 4))
            scores.append(s * 0.8)
    for _ in range(rng.poisson(0.5)):  # false positives
        x, y = rng.uniform(0, 620), rng.uniform(0, 460)
        s_ = rng.uniform(8, 40)
        boxes.append([x, y, x + s_, y + s_ * 0.6])
        scores.append(rng.uniform(0.1, 0.5))
    b = np.array(boxes, float).reshape(-1, 4)
    return Detections(b, np.array(scores, float), np.zeros(len(b), np.int64))


def _pipeline_defaults() -> dict:
    d = Neighbours.param_set().defaults()
    return dict(
        max_uavs=8,
        gate_px=d["gate_px"],
        lost_timeout_s=d["lost_timeout_s"],
        min_hits=d["min_hits"],
        high=d["confidence"],
        low=d["low_confidence"],
    )


#: the pipeline's defaults, with room for the 6-neighbour scene
TRACK_PARAMS = _pipeline_defaults()


def id_switches(frames_dets, fps: float, kind: str, **over) -> dict:
    """frames_dets: list of (truth rows, Detections). Returns switches, coverage, false track-frames."""
    kw = dict(TRACK_PARAMS, **over)
    tr = make_tracker(kind, **kw)
    last: dict[int, int] = {}
    sw = cov = n_truth = fp = 0
    for i, (rows, det) in enumerate(frames_dets):
        if kind == "seed":
            det = det.subset(det.scores >= kw["high"])
        tracks = [t for t in tr.update(det.boxes, det.scores, i / fps) if t.seen]
        good = [q for q in rows if q["x1"] is not None]
        n_truth += len(good)
        m = match_boxes([[q["x1"], q["y1"], q["x2"], q["y2"]] for q in good], [t.box for t in tracks])
        cov += len(m)
        fp += len(tracks) - len(m)
        for a, b in m:
            tid, did = tracks[b].track_id, good[a]["drone_id"]
            if did in last and last[did] != tid:
                sw += 1
            last[did] = tid
    return {"switches": sw, "coverage": 100.0 * cov / max(n_truth, 1), "false_track_frames": fp, "truth": n_truth}


# -- 4. real videos ---------------------------------------------------------------------------------------
def real_videos(drones: Path, yolox: Path, conf: float, quick: bool) -> dict:
    det = Detector(yolox, threads=2)
    res = {}
    videos = sorted((drones / "videos").glob("*.mp4"))
    for v in videos:
        labels = read_drone_labels(drones / "labels" / (v.stem + ".csv"))
        cap = cv2.VideoCapture(str(v))
        dets = []
        while True:
            ok, img = cap.read()
            if not ok:
                break
            dets.append(det.detect(img, confidence=conf, classes=[4], nms_iou=0.45))
            if quick and len(dets) >= 120:
                break
        cap.release()
        tp = fn = fp = 0
        for i, d in enumerate(dets):
            lab = labels.get(i + 1)  # label row k belongs to decoded frame k (1-based)
            if lab is None:
                fp += len(d)
                continue
            m = match_boxes([lab], d.boxes) if len(d) else []
            tp += len(m)
            fn += 1 - len(m)
            fp += len(d) - len(m)
        documented = {
            "frames": len(dets),
            "labelled": tp + fn,
            "tp": tp,
            "fn": fn,
            "fp": fp,
            "recall": 100.0 * tp / max(tp + fn, 1),
            "precision": 100.0 * tp / max(tp + fp, 1),
        }
        res[v.stem] = documented
    return res


# -- report ---------------------------------------------------------------------------------------------------
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer frames and scenes")
    ap.add_argument("--json", help="write every figure to this JSON file")
    ap.add_argument("--data", default=str(public_data_dir()), help="the public data folder (default: $UAVTUNE_DATA)")
    a = ap.parse_args(argv)
    data = Path(a.data)
    models = {
        "FastestDet": data / "models" / "fastestdet" / "FastestDet.onnx",
        "YOLOX-nano": data / "models" / "yolox_nano" / "yolox_nano.onnx",
    }
    drones = data / "drones" / "svanstrom"
    have_models = all(p.is_file() for p in models.values())
    have_videos = (drones / "videos").is_dir()
    report: dict = {}
    cv2.setNumThreads(1)

    print("# neighbours benchmark" + (" (quick)" if a.quick else ""))
    if have_models and have_videos:
        print("\n## 1. time per frame (ms, medians; V_DRONE_001 640x512, classes=4, tracker kalman)\n")
        rows = bench_timing(models, drones / "videos" / "V_DRONE_001.mp4", 60 if a.quick else 150)
        report["timing"] = rows
        print(
            "| model | threads | preprocess | inference | decode+NMS | tracking | localisation | follow | "
            "decode..follow | total | frames/s |"
        )
        print("|---|---|---|---|---|---|---|---|---|---|---|")
        for r in rows:
            print(
                f"| {r['model']} | {r['threads']} | {r['preprocess']:.2f} | {r['inference']:.2f} | {r['decode']:.3f} | "
                f"{r['tracking']:.3f} | {r['localisation']:.3f} | {r['follow']:.3f} | {r['post_ms']:.3f} | "
                f"{r['total_ms']:.2f} | {r['fps']:.1f} |"
            )
    else:
        print(f"\n(skipped timing and real videos: {data} has no models / drone videos)")

    specs = scenes(a.quick)
    print("\n## 2. ranging on generated scenes\n")
    print(
        "With truth boxes (neighbours wholly in view, not overlapped). Median range error (p90) for "
        "d = f L / l (seed) and the angular width (angular), with L = the true apparent width at that pose, "
        "the nominal width (ring: its diameter; open frame: tip-to-tip D + 2 r), and a calibrated L (the "
        "median apparent width of this airframe over random poses, from a separate scene); direction error "
        "of the angular method."
    )
    report["widths_m"], report["ranging_truth"], report["ranging_truth_all"] = {}, {}, {}
    report["direction_truth_all_deg"] = {}
    L_cals = {}
    by_airframe = {
        af: {k: dataclasses.replace(v, guard=guard) for k, v in specs.items()} for af, guard in AIRFRAMES.items()
    }
    for airframe, af_specs in by_airframe.items():
        L_cal = L_cals[airframe] = calibrated_width(next(iter(af_specs.values())))
        L_nom = next(iter(af_specs.values())).object_width_m
        print(f"\n### {airframe}: nominal L = {L_nom:.3f} m, calibrated L = {L_cal:.3f} m\n")
        report["widths_m"][airframe] = {"nominal": L_nom, "calibrated": L_cal}
        rt = ranging_truth(af_specs, L_cal)
        report["ranging_truth"][airframe] = {
            s: {
                f"{k[0]}/{k[1]}": {
                    "median_range_pct": med(v["range"]),
                    "p90_range_pct": pct(v["range"], 90),
                    "median_dir_deg": med(v["dir"]),
                    "n": len(v["range"]),
                }
                for k, v in acc.items()
            }
            for s, acc in rt.items()
        }
        KEYS = [(m, w) for w in WIDTHS for m in ("seed", "angular")]
        print(
            "| scene | n | " + " | ".join(f"{m}, {w.split()[0]} L" for m, w in KEYS) + " | direction (median / p90) |"
        )
        print("|---|---|" + "---|" * len(KEYS) + "---|")
        allacc: dict = {}
        for s, acc in rt.items():
            cells = []
            for key in KEYS:
                v = acc[key]["range"]
                allacc.setdefault(key, []).extend(v)
                cells.append(f"{med(v):.2f} % (p90 {pct(v, 90):.1f})")
            d = acc[("angular", "true width")]["dir"]
            allacc.setdefault("dir", []).extend(d)
            print(
                f"| {s} | {len(acc[('seed', 'true width')]['range'])} | "
                + " | ".join(cells)
                + f" | {med(d):.3f} / {pct(d, 90):.3f} deg |"
            )
        cells = [f"{med(allacc[k]):.2f} % (p90 {pct(allacc[k], 90):.1f})" for k in KEYS]
        print(
            f"| **all** | {len(allacc['dir'])} | "
            + " | ".join(cells)
            + f" | {med(allacc['dir']):.3f} / {pct(allacc['dir'], 90):.3f} deg |"
        )
        report["ranging_truth_all"][airframe] = {f"{k[0]}/{k[1]}": med(v) for k, v in allacc.items() if k != "dir"}
        report["direction_truth_all_deg"][airframe] = med(allacc["dir"])

    rendered = None
    dets: dict = {}
    own = bundled_samples_dir() / "uav_detector.onnx"
    if own.is_file():
        dets["uav_detector (own)"] = (Detector(own, threads=2), None)
    if have_models:
        dets.update({m: (Detector(p, threads=2), UAV_LIKE) for m, p in models.items()})
    if dets:
        print(
            "\nWith detections (own detector: its one class; COCO models: classes 4,14,33 = aeroplane, bird, kite; "
            "confidence 0.3; matched at IoU >= 0.3; angular, the calibrated L):\n"
        )
        report["ranging_detections"] = {}
        print(
            "| airframe | detector | truth boxes | recall | detections | median range error | signed (median) | "
            "direction median | from the outline (found) |"
        )
        print("|---|---|---|---|---|---|---|---|---|")
        t0 = time.perf_counter()
        for airframe, af_specs in by_airframe.items():
            rend = render_and_detect(af_specs, dets)
            if AIRFRAMES[airframe] == "none":
                rendered = rend  # the ID-switch section uses the open airframe
            rd = ranging_detections(rend, L_cals[airframe])
            for m, v in rd.items():
                rec = 100.0 * v["hit"] / max(v["truth"], 1)
                report["ranging_detections"][f"{airframe}/{m}"] = {
                    "recall_pct": rec,
                    "median_range_pct": med(v["range"]),
                    "median_signed_pct": med(v["signed"]),
                    "median_dir_deg": med(v["dir"]),
                    "matched": v["hit"],
                    "truth": v["truth"],
                    "detections": v["det"],
                    "median_range_outline_pct": med(v["outline"]),
                    "outline_found_pct": 100.0 * v["found"] / max(v["hit"], 1),
                }
                print(
                    f"| {airframe} | {m} | {v['truth']} | {rec:.1f} % | {v['det']} | {med(v['range']):.1f} % | "
                    f"{med(v['signed']):+.1f} % | {med(v['dir']):.2f} deg | {med(v['outline']):.1f} % "
                    f"({100.0 * v['found'] / max(v['hit'], 1):.0f} %) |"
                )
        print(f"\n(rendering and detection: {time.perf_counter() - t0:.0f} s)")

    af = next(a for a, g in AIRFRAMES.items() if g == "none")
    ver = bundled_samples_dir() / "uav_verifier.onnx"
    if own.is_file() and ver.is_file():
        from uavtune.session import DEFAULT_FILE_PARAMS

        app = dict(DEFAULT_FILE_PARAMS[("neighbours", "model")], model=str(own), verifier=str(ver), follow=False)
        print(f"\nThe pipeline's tracks with the shipped detector and verifier at the app's settings ({af}):\n")
        print("| scene | tracks matched | median range error, from the box (p90) | from the outline (p90) |")
        print("|---|---|---|---|")
        report["ranging_tracks"] = {}
        tot: dict = {"box": [], "extent": []}
        for sname, v in ranging_tracks(by_airframe[af], L_cals[af], app).items():
            for m in tot:
                tot[m] += v[m]
            report["ranging_tracks"][sname] = {m: med(v[m]) for m in v}
            print(
                f"| {sname} | {len(v['box'])} | {med(v['box']):.1f} % ({pct(v['box'], 90):.1f}) | "
                f"{med(v['extent']):.1f} % ({pct(v['extent'], 90):.1f}) |"
            )
        print(
            f"| **all** | {len(tot['box'])} | {med(tot['box']):.1f} % ({pct(tot['box'], 90):.1f}) | "
            f"{med(tot['extent']):.1f} % ({pct(tot['extent'], 90):.1f}) |"
        )
    print(
        f"\nBoxes drawn as loosely as the real clips' labels ({af}, the calibrated L; where no outline is found, "
        "the box):\n"
    )
    print(
        "| scene | boxes | median range error, from the box | from the outline | outline found | "
        "tracks, from the box | tracks, from the outline (range_from = extent) |"
    )
    print("|---|---|---|---|---|---|---|")
    report["ranging_loose"] = {}
    for sname, v in ranging_loose(by_airframe[af], L_cals[af]).items():
        n = len(v["box"])
        report["ranging_loose"][sname] = {
            "box_pct": med(v["box"]),
            "outline_pct": med(v["outline"]),
            "found_pct": 100.0 * v["found"] / max(n, 1),
            "tracks_box_pct": med(v["track box"]),
            "tracks_outline_pct": med(v["track outline"]),
        }
        found = 100.0 * v["found"] / max(n, 1)
        print(
            f"| {sname} | {n} | {med(v['box']):.1f} % | {med(v['outline']):.1f} % | {found:.0f} % | "
            f"{med(v['track box']):.1f} % | {med(v['track outline']):.1f} % |"
        )

    tp = TRACK_PARAMS
    print(
        f"\n## 3. ID switches (the pipeline's defaults: gate {tp['gate_px']:g} px, timeout {tp['lost_timeout_s']:g} s, "
        f"min_hits {tp['min_hits']}, thresholds {tp['high']:g} / low {tp['low']:g}; max 8 UAVs)\n"
    )
    rng = np.random.default_rng(2024)
    report["id_switches"] = {}
    print("| scene | detections | tracker | ID switches | coverage | false track-frames |")
    print("|---|---|---|---|---|---|")
    tot: dict = {}
    for sname, spec in specs.items():
        sc = FormationScene(spec)
        truth = [truth_rows(sc, i) for i in range(spec.n_frames)]
        sources = {"simulated": [(rows, simulated_detections(rows, rng)) for rows in truth]}
        if rendered is not None:
            for m in ("YOLOX-nano", "uav_detector (own)"):
                if m in rendered[sname][2][0][1]:
                    sources[m] = [(rows, d[m]) for rows, d in rendered[sname][2]]
        for src, fd in sources.items():
            for kind in ("seed", "kalman"):
                r = id_switches(fd, spec.fps, kind)
                report["id_switches"][f"{sname}/{src}/{kind}"] = r
                t = tot.setdefault((src, kind), {"switches": 0, "cov": [], "fp": 0})
                t["switches"] += r["switches"]
                t["cov"].append(r["coverage"])
                t["fp"] += r["false_track_frames"]
                print(
                    f"| {sname} | {src} | {kind} | {r['switches']} | {r['coverage']:.1f} % | "
                    f"{r['false_track_frames']} |"
                )
    for (src, kind), t in tot.items():
        print(f"| **all** | {src} | {kind} | {t['switches']} | {np.mean(t['cov']):.1f} % | {t['fp']} |")
    report["id_switches_total"] = {f"{s}/{k}": t["switches"] for (s, k), t in tot.items()}

    if have_models and have_videos:
        print("\n## 4. real CC0 videos: YOLOX-nano, class 4 (aeroplane) as UAV, confidence 0.3, IoU >= 0.3\n")
        rv = real_videos(drones, models["YOLOX-nano"], 0.3, a.quick)
        report["real_videos"] = rv
        print("| video | frames | labelled | TP | FN | FP | recall | precision |")
        print("|---|---|---|---|---|---|---|---|")
        T = {"tp": 0, "fn": 0, "fp": 0}
        for name, r in rv.items():
            print(
                f"| {name} | {r['frames']} | {r['labelled']} | {r['tp']} | {r['fn']} | {r['fp']} | "
                f"{r['recall']:.1f} % | "
                f"{r['precision']:.1f} % |"
            )
            if not name.startswith("V_BIRD"):
                for k in T:
                    T[k] += r[k]
        rec = 100.0 * T["tp"] / max(T["tp"] + T["fn"], 1)
        prec = 100.0 * T["tp"] / max(T["tp"] + T["fp"], 1)
        report["real_videos_drones_total"] = {"recall_pct": rec, "precision_pct": prec, **T}
        print(f"| **drone videos** | | | {T['tp']} | {T['fn']} | {T['fp']} | {rec:.1f} % | {prec:.1f} % |")
        bird = rv.get("V_BIRD_001")
        if bird:
            print(
                f"\nV_BIRD_001 (a bird, no drone): {bird['tp'] + bird['fp']} class-4 detections in "
                f"{bird['frames']} frames "
                f"({bird['tp']} of them on the bird)."
            )
    if a.json:
        Path(a.json).write_text(json.dumps(report, indent=2, default=float) + "\n")
        print(f"\nJSON: {a.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
