"""One flight of a batch, run where an engine puts it (this process, a pool worker, a Ray task).

:func:`run_flight` writes what ``uavtune run`` writes into the flight's folder
(``result.csv``, optionally ``result.rrd``, each atomically) and ``flight.json``: the summary row,
the series the report plots, and a fingerprint of the inputs. A flight whose ``flight.json`` says
ok with the same fingerprint, and whose outputs are there, is not run again: an interrupted
batch resumes where it stopped. The fingerprint covers every input file (path, size,
modification time), the pipeline, the options and the uavtune version — not the outputs.

Failures are a flight's result, not the batch's: bad input (a damaged video, a missing altitude)
is recorded with its one-line reason; anything else as ``internal error`` with the exception.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from uavtune.batch.flights import Flight
from uavtune.errors import UserError
from uavtune.io.presets import atomic_write_text

FLIGHT_FILE = "flight.json"
RESULT_CSV = "result.csv"
RESULT_RRD = "result.rrd"
PLOT_POINTS = 400  # points per plotted series in flight.json (the report's plots)


@dataclass(frozen=True)
class Job:
    """What every flight of a batch shares."""

    pipeline: str | None
    preset: str | None
    overrides: tuple[str, ...] = ()
    altitude: float | None = None  # for flights without their own altitude or telemetry
    camera: str | None = None  # for flights without their own camera file
    fps: float | None = None
    rrd: bool = False
    files: dict[str, str | None] = field(default_factory=dict)  # reference / runway / model


def _file_key(path: str | None) -> Any:
    if not path or path.startswith("sample:"):
        return path
    p = Path(path)
    try:
        if p.is_dir():
            return [str(p.resolve()), sorted((c.name, c.stat().st_size, c.stat().st_mtime_ns) for c in p.iterdir())]
        st = p.stat()
        return [str(p.resolve()), st.st_size, st.st_mtime_ns]
    except OSError:
        return [path, None]


def fingerprint(flight: Flight, job: Job) -> str:
    from uavtune import __version__

    files = [flight.source, flight.telemetry, flight.camera or job.camera, flight.preset or job.preset, flight.truth]
    files += [v for _, v in sorted(job.files.items())]
    doc = {
        "flight": asdict(flight),
        "job": {**asdict(job), "files": sorted(job.files.items())},
        "files": [_file_key(f) for f in files],
        "version": __version__,
    }
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()[:20]


def _quantile(xs: list[float], q: float) -> float | None:
    if not xs:
        return None
    s = sorted(xs)
    k = (len(s) - 1) * q
    lo, hi = math.floor(k), math.ceil(k)
    return s[lo] + (s[hi] - s[lo]) * (k - lo)


def _thin(pairs: list[tuple[int, float | None]], n: int) -> list[tuple[int, float | None]]:
    if len(pairs) <= n:
        return pairs
    step = len(pairs) / n
    return [pairs[int(i * step)] for i in range(n)]


def cached(flight: Flight, job: Job, out_dir: Path) -> dict | None:
    """The stored result of a flight that is complete and up to date, else None."""
    d = out_dir / flight.name
    try:
        doc = json.loads((d / FLIGHT_FILE).read_text())
    except (OSError, ValueError):
        return None
    if doc.get("fingerprint") != fingerprint(flight, job) or doc.get("row", {}).get("status") != "ok":
        return None
    if not (d / RESULT_CSV).is_file() or (job.rrd and not (d / RESULT_RRD).is_file()):
        return None
    return doc


def run_flight(
    flight: Flight, job: Job, out_dir: str, *, decode_ahead: bool = True, on_frame: Callable[[], None] | None = None
) -> dict:
    """Run one flight (see the module docstring); returns the flight.json document.

    ``decode_ahead``: decode on a reader thread while the pipeline runs, as ``uavtune run`` does (one
    flight then uses more than a core); a pool of workers that already fills the cores passes False,
    so that each worker stays on one core. It changes no output. ``on_frame()`` is called after
    every frame (the batch's progress bar)."""
    import cv2

    from uavtune.process import quiet_opencv

    cv2.setNumThreads(1)  # one core per flight: K workers do not fight over the cores
    quiet_opencv()

    from uavtune.io.ffmpeg_log import ffmpeg_summarised

    with ffmpeg_summarised(flight.source):  # FFmpeg's lines about a damaged video: one warning
        return _run_flight(flight, job, out_dir, decode_ahead, on_frame)


def _run_flight(flight: Flight, job: Job, out_dir: str, decode_ahead: bool, on_frame) -> dict:
    import numpy as np

    from uavtune.families import family_for
    from uavtune.io.truth import error_summary, read_given_truth
    from uavtune.logtruth import TRUTH_COLUMNS, TruthLog
    from uavtune.process import process
    from uavtune.session import Inputs, build_session, load_truth

    t0 = time.perf_counter()
    d = Path(out_dir) / flight.name
    row: dict[str, Any] = {"flight": flight.name, "source": flight.source, "status": "failed", "reason": ""}
    series: dict[str, Any] = {}
    try:
        d.mkdir(parents=True, exist_ok=True)
        inp = Inputs(
            source=flight.source,
            pipeline=job.pipeline,
            preset=flight.preset or job.preset,
            overrides=list(job.overrides),
            camera=flight.camera or job.camera,
            altitude=flight.altitude if flight.altitude is not None or flight.telemetry else job.altitude,
            telemetry=flight.telemetry,
            fps=job.fps,
            files=dict(job.files),
        )
        sess = build_session(inp)
        # a manifest's truth: read before the run, refused when it holds none
        given_truth = read_given_truth(flight.truth, "truth") if flight.truth else None
        row["pipeline"] = sess.pipeline_name
        row["frames"] = len(sess.source)
        recorder = None
        if job.rrd:
            from uavtune.record.recorder import Recorder

            recorder = Recorder(sess, d / RESULT_RRD)
        fam = family_for(sess.pipeline_name)
        log = TruthLog(sess, fam)  # a flight log's own velocity, where the telemetry has one
        stats = process(
            sess,
            csv_path=d / RESULT_CSV,
            recorder=recorder,
            on_frame=on_frame,
            on_result=log.add if log.enabled else None,
            extra_columns=TRUTH_COLUMNS if log.enabled else (),  # the log's truth cells, as `uavtune run` writes
            extra_cells=(lambda frame: log.cells(frame.t)) if log.enabled else None,
            prefetch=4 if decode_ahead else 0,
        )
        if stats.frames == 0:
            raise UserError(f"{flight.source}: no frame could be decoded")
        truth = given_truth if flight.truth else load_truth(flight.source)
        vals = [v for v in stats.values.values() if v is not None and math.isfinite(v)]
        errs = []
        tkey = fam.truth_primary
        if truth and tkey:
            for i, v in stats.values.items():
                t = truth.get(i, {}).get(tkey)
                if v is not None and t is not None and abs(t) > 1e-6:
                    errs.append(abs(v - t) / abs(t) * 100.0)
        if not truth and log.enabled and log.truth:  # the log's truth: the summary the run prints
            s = error_summary(np.array(log.est), np.array(log.truth))
            errs = []
            row["truth"] = "flight log"
            row["truth_error_median_pct"], row["truth_error_p95_pct"] = s.median_pct, s.p95_pct
        elif truth:
            row["truth"] = "truth.csv"
        row.update(
            status="ok",
            decoded=stats.frames,
            skipped=stats.skipped,
            coverage=round(stats.coverage, 4),
            quantity=stats.label,
            median=_quantile(vals, 0.5),
            p95=_quantile(vals, 0.95),
        )
        if errs:
            row.update(truth_error_median_pct=_quantile(errs, 0.5), truth_error_p95_pct=_quantile(errs, 0.95))
        pairs = sorted(stats.values.items())
        series = {
            "label": stats.label,
            "estimate": _thin(pairs, PLOT_POINTS),
            "truth": _thin([(i, truth[i].get(tkey)) for i in sorted(truth)], PLOT_POINTS)
            if truth and tkey
            else _thin(list(enumerate(log.truth)), PLOT_POINTS)
            if log.enabled
            else [],
        }
    except UserError as e:
        row["reason"] = str(e)
    except Exception as e:  # a bug: the flight says so, the batch goes on
        row["reason"] = f"internal error: {type(e).__name__}: {e}"
    row["wall_s"] = round(time.perf_counter() - t0, 3)
    doc = {"row": row, "series": series, "fingerprint": fingerprint(flight, job), "flight": asdict(flight)}
    if d.is_dir():
        atomic_write_text(d / FLIGHT_FILE, json.dumps(doc, indent=1, default=str), what="flight result")
    return doc
