"""What a tuning trial measures: a parameter set run over a source with truth.

:class:`Evaluator` decodes the source once (frames kept in memory, ``max_frames`` at most, evenly
spaced when the source is longer; their memory, frames x width x height x 3 bytes, is checked against
:data:`FRAME_BUDGET_BYTES` before decoding) and scores a parameter set by the pipeline family's per-frame
error against the truth (``Family.frame_error``: ground speed in % of the true speed, runway in
pixels of the reference corners). A frame without an estimate counts as the family's
``error_cap``, so a set that gives up on hard frames does not look better than one that tries.
The scores: the median and the 95th percentile of the per-frame errors, the share of frames with
an estimate, and the pipeline's own time per frame (median, ms).

Worker processes of one study share one decoded copy: :func:`save_frames` writes the kept frames to
one uncompressed ``.npy`` file, which every worker maps (:func:`load_frames`, copy-on-write), so the
operating system holds the pixels once whatever the number of workers, and no worker decodes.
"""

from __future__ import annotations

import json
import math
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from uavtune.errors import UserError
from uavtune.families import family_for
from uavtune.io.truth import TRUTH_FILE, read_given_truth, read_truth
from uavtune.pipelines.base import Frame
from uavtune.session import sample_info

#: frames a trial scores by default (a longer source: spread-out runs of RUN frames)
DEFAULT_MAX_FRAMES = 300
RUN = 15  # frames per run when a long source is scored on spread-out runs
#: the most memory the kept frames of a study may take (one copy, shared by its worker processes):
#: 300 frames at 1920x1080 take 1.9 GB
FRAME_BUDGET_BYTES = 2 << 30


@dataclass
class Score:
    error_median: float
    error_p95: float
    coverage: float
    ms_per_frame: float
    frames: int
    pipeline_s: float = 0.0  # the pipeline's own time over all frames (the rest of a trial is overhead)
    #: the objective: ``error_p95``, or for a family that finds objects 100 - F1 (%) pooled over the frames
    error: float = math.nan
    recall: float = math.nan  # families that find objects: hits / truth boxes, pooled
    precision: float = math.nan  # hits / reported boxes, pooled

    def __post_init__(self) -> None:
        if math.isnan(self.error):
            self.error = self.error_p95

    def as_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in self.__dict__.items()}


def _p95(xs: list[float]) -> float:
    s = sorted(xs)
    k = (len(s) - 1) * 0.95
    lo, hi = math.floor(k), math.ceil(k)
    return s[lo] + (s[hi] - s[lo]) * (k - lo)


def find_truth(source: str, truth: str | None, family=None) -> dict[int, Any]:
    """The truth of a source: ``truth`` when given, a bundled sample's, or the ``truth.csv`` the
    generators write beside a video, read by the family's reader (``Family.truth_reader``; the
    generators' one row per frame by default); UserError saying what is needed when there is none."""
    reader = getattr(family, "truth_reader", None) or read_truth
    if truth:
        what = (
            "a generated flight's truth.csv or a drone video's labels (frame,x,y,w,h)"
            if reader is not read_truth
            else "a CSV with a 'frame' column"
        )
        return read_given_truth(truth, "--truth", reader, what)
    rows = {}
    if source.startswith("sample:"):
        try:
            info = sample_info(source)
        except UserError:
            info = None
        if info and info[1].get("truth"):
            rows = reader(info[0] / info[1]["truth"])
    else:
        beside = Path(source).parent / TRUTH_FILE if Path(source).is_file() else Path(source) / TRUTH_FILE
        rows = reader(beside) if beside.is_file() else {}
    if not rows:
        raise UserError(
            f"{source}: tuning needs ground truth per frame: a bundled sample, a generated flight "
            f"(its {TRUTH_FILE} beside the video), or --truth FILE"
        )
    return rows


def decode_frames(sess, max_frames: int = DEFAULT_MAX_FRAMES) -> list[Frame]:
    """The frames a trial scores: every frame, or ``max_frames`` in evenly spaced runs of RUN
    consecutive frames (tracking needs a history). UserError when they would take more than
    FRAME_BUDGET_BYTES, before anything is decoded."""
    n = len(sess.source)
    keep = None
    if max_frames and n > max_frames:
        runs = max(1, max_frames // RUN)
        step = n / runs
        keep = {int(k * step) + j for k in range(runs) for j in range(RUN)}
    w, h = sess.source.frame_size
    need = (len(keep) if keep is not None else n) * w * h * 3
    if need > FRAME_BUDGET_BYTES:
        count = len(keep) if keep is not None else n
        raise UserError(
            f"--max-frames {max_frames}: the frames a trial scores ({count} at {w}x{h}) would take "
            f"{need / 2**30:.1f} GB of memory, more than {FRAME_BUDGET_BYTES / 2**30:.0f} GB: "
            "pass a smaller --max-frames"
        )
    frames = [f for f in sess.frames() if keep is None or f.index in keep]
    sess.source.close()
    if not frames:
        raise UserError(f"{sess.inputs.source}: no frame could be decoded")
    return frames


def save_frames(frames: list[Frame], folder: Path) -> Path:
    """The frames' pixels as one ``(N, H, W, 3)`` uint8 ``frames.npy`` in ``folder`` and their
    indices and times beside it (``frames.json``); returns the folder."""
    images = np.lib.format.open_memmap(
        folder / "frames.npy", mode="w+", dtype=np.uint8, shape=(len(frames), *frames[0].image.shape)
    )
    for k, f in enumerate(frames):
        images[k] = f.image
    images.flush()
    del images
    (folder / "frames.json").write_text(json.dumps([[f.index, f.t] for f in frames]))
    return folder


def load_frames(folder: Path, sess) -> list[Frame]:
    """The frames :func:`save_frames` wrote, mapped (copy-on-write: a pipeline may draw into its
    frame), with the session's telemetry attached again."""
    images = np.load(Path(folder) / "frames.npy", mmap_mode="c")
    meta = json.loads((Path(folder) / "frames.json").read_text())
    return [sess.attach(Frame(int(i), float(t), images[k])) for k, (i, t) in enumerate(meta)]


class Evaluator:
    def __init__(
        self,
        sess,
        truth: dict[int, dict[str, float]],
        max_frames: int = DEFAULT_MAX_FRAMES,
        frames: list[Frame] | None = None,
    ):
        """``frames``: decoded already (:func:`load_frames`), else decoded here (:func:`decode_frames`)."""
        self.sess = sess
        self.family = family_for(sess.pipeline_name)
        if self.family.frame_error is None:
            raise UserError(f"pipeline {sess.pipeline_name}: no tuning objective for its family ({self.family.name})")
        if frames is None:
            frames = decode_frames(sess, max_frames)
        else:
            sess.source.close()
        self.frames = frames
        self.truth = truth
        if not any(f.index in truth for f in self.frames):
            raise UserError(f"{sess.inputs.source}: the truth has no row for any frame of the source")

    def evaluate(self, params: dict[str, Any], report: Callable[[int, float], None] | None = None) -> Score:
        """Score ``params`` (a full parameter set). ``report(step, p95_so_far)`` is called every 20
        frames (a pruner may raise there to stop a hopeless trial)."""
        fam = self.family
        pipe = self.sess.make_pipeline(params)
        errors: list[float] = []
        times: list[float] = []
        n_est = n_scored = 0
        tp = fn = fp = 0  # families that find objects: pooled over the frames
        prev_index = None
        fresh = True  # the first frame after a (re)start has nothing to compare with yet
        for k, frame in enumerate(self.frames):
            if prev_index is not None and frame.index != prev_index + 1:
                pipe.reset()  # a gap in the kept frames: the pipeline starts again
                fresh = True
            prev_index = frame.index
            t0 = time.perf_counter()
            res = pipe.step(frame)
            times.append((time.perf_counter() - t0) * 1e3)
            if not fresh:  # coverage over the frames that can have an estimate
                n_scored += 1
                n_est += bool(getattr(res, "ok", False))
            row = self.truth.get(frame.index)
            e = fam.frame_error(res, row) if row is not None else None
            if e is not None and not (fresh and math.isinf(e)):
                errors.append(min(e, fam.error_cap))
            if fam.frame_counts is not None and row is not None:
                c = fam.frame_counts(res, row)
                if c is not None:
                    tp, fn, fp = tp + c[0], fn + c[1], fp + c[2]
            fresh = False
            if report is not None and k and k % 20 == 0 and errors:
                report(k, _f1_error(tp, fn, fp) if fam.frame_counts is not None else _p95(errors))
        total_s = sum(times) / 1e3
        pooled = {}
        if fam.frame_counts is not None:
            pooled = {
                "error": _f1_error(tp, fn, fp),
                "recall": tp / (tp + fn) if tp + fn else math.nan,
                "precision": tp / (tp + fp) if tp + fp else math.nan,
            }
        if not errors:
            cap = fam.error_cap
            return Score(cap, cap, 0.0, statistics.median(times), len(self.frames), total_s, **pooled)
        return Score(
            statistics.median(errors),
            _p95(errors),
            n_est / len(self.frames),
            statistics.median(times),
            len(self.frames),
            total_s,
            **pooled,
        )


def _f1_error(tp: int, fn: int, fp: int) -> float:
    """100 - F1 in %: 0 when every truth box is found and nothing else, 100 when nothing is right."""
    return 100.0 * (fn + fp) / (2 * tp + fn + fp) if tp + fn + fp else 0.0
