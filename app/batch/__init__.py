"""``uavtune batch``: one preset over many flights, on this machine or a Ray cluster.

- :mod:`~uavtune.batch.flights`: which flights the inputs hold (files, folders, a manifest);
- :mod:`~uavtune.batch.work`: one flight, its outputs and its resumable result;
- :mod:`~uavtune.batch.engines`: a local process pool or Ray;
- :mod:`~uavtune.batch.report`: ``summary.csv`` and the self-contained ``report.html``.

:func:`run_batch` ties them together: flights that are complete and up to date are skipped, the
others run on the engine, and the summary covers every flight, in the order of the inputs.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
from pathlib import Path

from uavtune.batch.engines import run_local, run_ray
from uavtune.batch.flights import find_flights
from uavtune.batch.report import write_report, write_summary
from uavtune.batch.work import Job, cached
from uavtune.errors import UserError, check_output_folder, make_output_folder
from uavtune.progress import Progress


def run_batch(
    inputs: list[str],
    job: Job,
    out_dir: str,
    *,
    jobs: int = 1,
    engine: str = "local",
    address: str | None = None,
    quiet: bool = False,
) -> int:
    """Run the batch; 0 when every flight is ok, 2 when some failed (their reasons are in the
    summary, and one line each on stderr, with ``quiet`` too)."""
    out = check_output_folder(out_dir, "--out", "the batch's outputs")
    if jobs < 1:
        raise UserError(f"--jobs {jobs}: expected 1 or more worker processes")
    check_out_apart(inputs, out_dir)
    flights = find_flights(inputs, skip=out)
    if not flights:
        raise UserError("batch: no flights in the inputs")
    for f in flights:
        if f.name in ("summary.csv", "report.html", "preset.json"):
            raise UserError(f"{f.source}: its flight name {f.name!r} is taken by the batch's own files")
    out = make_output_folder(out_dir, "--out", "the batch's outputs")
    if job.preset and not _same_file(job.preset, out / "preset.json"):
        shutil.copyfile(job.preset, out / "preset.json")
    done = {f.name: doc for f in flights if (doc := cached(f, job, out)) is not None}
    todo = [f for f in flights if f.name not in done]
    bar = Progress(len(todo), label="batch", enabled=None if not quiet else False, unit="flights")
    if bar.enabled and engine == "local":
        bar.frames_total = _frame_count(todo, job.fps)
    docs = dict(done)
    try:
        if engine == "ray":
            results = run_ray(todo, job, str(out), address)
        elif engine == "local":
            results = run_local(todo, job, str(out), jobs, on_frames=bar.frames)
        else:
            raise UserError(f"--engine {engine}: expected local or ray")
        for doc in results:
            docs[doc["row"]["flight"]] = doc
            bar.update()
    finally:
        bar.close()
        ordered = [docs[f.name] for f in flights if f.name in docs]
        write_summary(out / "summary.csv", ordered)
        serve = ["--pipeline", job.pipeline] if job.pipeline else []
        serve += ["--preset", str((out / "preset.json").resolve())] if job.preset else []
        write_report(out / "report.html", ordered, f"uavtune batch: {len(flights)} flights", serve)
    n_ok = sum(1 for d in ordered if d["row"]["status"] == "ok")
    n_failed = len(ordered) - n_ok
    if not quiet:
        print(
            f"batch: {n_ok - len(done)} ok, {n_failed} failed, {len(done)} skipped (up to date); "
            f"summary: {out / 'summary.csv'}, report: {out / 'report.html'}",
            file=sys.stderr,
        )
    for d in ordered:  # a failed flight is said even under --quiet: the exit code alone names nothing
        if d["row"]["status"] != "ok":
            line = f"{d['row']['flight']}: {d['row']['reason']}"
            print(f"  {line}" if not quiet else f"batch: flight {line}", file=sys.stderr)
    return 0 if n_failed == 0 else 2


def _same_file(a, b) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def check_out_apart(inputs: list[str], out_dir: str) -> None:
    """UserError (one line) when the output folder is one of the input folders (the flight search
    skips the output folder, so it would find nothing there; a folder *inside* an input folder is
    fine), or when the batch's summary.csv would replace a manifest given as an input."""
    out = Path(out_dir)
    for spec in inputs:
        if spec.startswith("sample:"):
            continue
        p = Path(spec)
        if p.is_dir() and _same_file(p, out):
            raise UserError(
                f"--out {out_dir}: is the input folder {spec}; expected an output folder apart from the "
                "inputs (a new folder, or one inside the input folder)"
            )
        if p.is_file() and _same_file(p, out / "summary.csv"):
            raise UserError(
                f"--out {out_dir}: the batch's summary.csv would replace the manifest {spec}; "
                "choose another output folder"
            )


def _frame_count(flights: list, fps: float | None) -> int | None:
    """The frames of all ``flights`` (the progress bar's total; None when a source cannot say: the bar
    then counts frames without a total). Opening a video reads its header, not its frames."""
    from uavtune.io.sources import open_source

    total = 0
    for f in flights:
        try:
            src = open_source(f.source, fps=fps)
        except UserError:
            continue  # the flight fails with its reason when it runs
        try:
            total += len(src)
        except TypeError:
            return None
        finally:
            src.close()
    return total


def read_flight(out_dir: str, name: str) -> dict:
    """The stored document of one flight of a batch."""
    return json.loads((Path(out_dir) / name / "flight.json").read_text())
