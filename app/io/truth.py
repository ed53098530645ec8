"""Ground truth beside an estimate.

The generators' truth: the ``truth.csv`` written beside a flight (one row per frame:
``frame,t_s,...,speed_mps,heading_deg,...``), for a bundled sample or a generated flight
(:func:`read_truth`; a sample's through :func:`uavtune.session.load_truth`).

The flight log's own truth: per-frame truth rows, the automatic time offset between the video and
the log, and the error summary of a run.

Truth row of a frame at video time t (log time t + offset): the log's horizontal velocity
``vn_mps`` / ``ve_mps`` (north, east), its ``speed_mps``, and, when the log has a yaw, the same
velocity in the levelled camera's image axes of a nadir camera whose image-up is the nose:
``vx_mps = -vn sin(yaw) + ve cos(yaw)`` (right), ``vy_mps = -(vn cos(yaw) + ve sin(yaw))`` (down),
``heading_deg = atan2(vx, -vy)``; ``altitude_m`` the log's height.

Automatic offset: a nadir camera sees the ground move at speed / height (1/s) whatever height it
was given, so the estimate's speed divided by the height it used is compared with the log's speed
divided by its height (the log's speed alone when it has no height). For every lag (one frame
apart) over which the log covers the whole video, the Pearson correlation of the two series over
the frames with an estimate; the best lag is refined by a parabola through its neighbours. The
confidence is the peak correlation and the best correlation more than one second away from it
(a clear peak is high, the runner-up well below).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from uavtune.errors import UserError, check_input_file

TRUTH_FILE = "truth.csv"


def read_truth(path: str | Path) -> dict[int, dict[str, float]]:
    """{frame: {column: value}} of a truth CSV; rows without a frame number, and cells that are
    not numbers, are left out. An unreadable file gives {}."""
    out: dict[int, dict[str, float]] = {}
    try:
        with open(path, newline="") as f:
            for row in csv.DictReader(f):
                try:
                    frame = int(row["frame"])
                except (KeyError, TypeError, ValueError):
                    continue
                vals = {}
                for k, v in row.items():
                    try:
                        vals[k] = float(v)
                    except (TypeError, ValueError):
                        continue
                out[frame] = vals
    except (OSError, UnicodeDecodeError, csv.Error):
        return {}
    return out


def read_given_truth(path: str | Path, flag: str, reader=None, expected: str = "a CSV with a 'frame' column") -> dict:
    """A truth file the user named (``--truth``, a manifest's ``truth``), read by ``reader``
    (:func:`read_truth` by default); UserError (one line, starting with ``flag`` and the path)
    when it is missing, not a regular file, or holds no frame rows (``expected`` says what)."""
    check_input_file(path, flag)
    if not Path(path).is_file():
        raise UserError(f"{flag} {path}: file not found")
    rows = (reader or read_truth)(path)
    if not rows:
        raise UserError(f"{flag} {path}: no rows with a frame number (expected {expected})")
    return rows


MIN_TRUTH_SPEED_MPS = 0.5  # slower than this the relative error is left out of the summary


def truth_rows(tab, t_video: np.ndarray) -> dict[str, np.ndarray]:
    """Truth columns at video times (arrays; NaN where the log has no value)."""
    t_video = np.asarray(t_video, np.float64)
    tl = t_video + tab.offset_s
    out = {"t_log_s": tl}
    if tab.has_velocity:
        vn, ve = tab.velocity_at(tl)
        out["vn_mps"], out["ve_mps"] = vn, ve
        out["speed_mps"] = np.hypot(vn, ve)
        if "yaw_deg" in tab.columns:
            yu = getattr(tab, "_yaw_unwrapped", None)
            if yu is None:
                yu = np.degrees(np.unwrap(np.radians(tab.columns["yaw_deg"])))
            y = np.radians(np.interp(tl, tab.t, yu))
            vx = -vn * np.sin(y) + ve * np.cos(y)
            vy = -(vn * np.cos(y) + ve * np.sin(y))
            out["vx_mps"], out["vy_mps"] = vx, vy
            out["heading_deg"] = np.degrees(np.arctan2(vx, -vy))
    if "altitude_m" in tab.columns:
        inside = (tl >= tab.t[0] - 1e-9) & (tl <= tab.t[-1] + 1e-9)
        out["altitude_m"] = np.where(inside, np.interp(tl, tab.t, tab.columns["altitude_m"]), np.nan)
    return out


def truth_row(tab, t: float) -> dict[str, float]:
    """The truth of one frame (only the finite values)."""
    rows = truth_rows(tab, np.array([t]))
    return {k: float(v[0]) for k, v in rows.items() if np.isfinite(v[0])}


@dataclass
class OffsetFit:
    lag_s: float  # the log time of the video's first frame
    r: float  # Pearson correlation at the lag
    runner_up_r: float  # the best correlation more than 1 s away
    runner_up_lag_s: float
    n: int  # frames compared

    def describe(self) -> str:
        ru = (
            ""
            if not math.isfinite(self.runner_up_r)
            else (f", next best r = {self.runner_up_r:.2f} at {self.runner_up_lag_s:.2f} s")
        )
        return f"telemetry offset {self.lag_s:.3f} s (correlation r = {self.r:.2f} over {self.n} frames{ru})"


def estimate_offset(tab, t_video: np.ndarray, rate_est: np.ndarray, step_s: float) -> OffsetFit:
    """The lag maximising the correlation of ``rate_est`` (estimate speed / its height, 1/s; NaN
    where none) with the log's speed / height (module docstring). UserError when it cannot be
    found (no velocity in the log, no overlap, too few estimates, no variation)."""
    where = tab.path
    if not tab.has_velocity:
        raise UserError(f"{where}: --telemetry-offset auto needs a velocity in the log (it has none)")
    t_video = np.asarray(t_video, np.float64)
    ok = np.isfinite(rate_est)
    if ok.sum() >= 10:  # drop wild estimates (beyond 5x the median) before correlating
        med = np.median(rate_est[ok])
        ok &= rate_est <= 5.0 * med + 1e-9
    if ok.sum() < 10:
        raise UserError(f"{where}: --telemetry-offset auto: only {int(ok.sum())} frames have an estimate (need 10)")
    tv, e = t_video[ok], rate_est[ok]
    lo, hi = tab.t0 - t_video[0], tab.t1 - t_video[-1]
    if hi < lo:
        raise UserError(
            f"{where}: the log covers {tab.t1 - tab.t0:.2f} s but the video runs {t_video[-1] - t_video[0]:.2f} s: "
            "no offset lets it cover the video"
        )
    lags = lo + step_s * np.arange(int(math.floor((hi - lo) / step_s)) + 1)
    # the log's rate on a fine grid, then read at every frame for every lag
    grid = np.arange(tab.t0, tab.t1 + step_s / 4, step_s / 4)
    vn, ve = tab.velocity_at(grid)
    w = np.hypot(vn, ve)
    if "altitude_m" in tab.columns:
        h = np.interp(grid, tab.t, tab.columns["altitude_m"])
        w = np.where(h > 0.5, w / np.maximum(h, 0.5), np.nan)
    good = np.isfinite(w)
    w = np.interp(grid, grid[good], w[good]) if good.any() else w
    ec = e - e.mean()
    es = math.sqrt(float(ec @ ec))
    if es == 0:
        raise UserError(f"{where}: --telemetry-offset auto: the estimated speed does not vary, no lag stands out")
    r = np.full(len(lags), -np.inf)
    for k0 in range(0, len(lags), 256):  # blocks of lags x frames
        L = lags[k0 : k0 + 256, None] + tv[None, :]
        lw = np.interp(L, grid, w)
        lc = lw - lw.mean(axis=1, keepdims=True)
        ls = np.sqrt(np.einsum("ij,ij->i", lc, lc))
        with np.errstate(invalid="ignore", divide="ignore"):
            r[k0 : k0 + 256] = np.where(ls > 0, lc @ ec / (ls * es), -np.inf)
    k = int(np.argmax(r))
    if not math.isfinite(r[k]):
        raise UserError(f"{where}: --telemetry-offset auto: the log's speed does not vary, no lag stands out")
    lag = float(lags[k])
    if 0 < k < len(lags) - 1 and all(math.isfinite(r[j]) for j in (k - 1, k + 1)):
        a, b, c = r[k - 1], r[k], r[k + 1]
        den = a - 2 * b + c
        if den < 0:
            lag += step_s * float(np.clip(0.5 * (a - c) / den, -0.5, 0.5))
    far = np.abs(lags - lag) > 1.0
    ru_r, ru_lag = (float(r[far].max()), float(lags[far][np.argmax(r[far])])) if far.any() else (math.nan, math.nan)
    return OffsetFit(lag, float(r[k]), ru_r, ru_lag, int(ok.sum()))


@dataclass
class ErrorSummary:
    n_frames: int
    n_truth: int  # frames where the log has a truth speed of at least MIN_TRUTH_SPEED_MPS
    n_both: int  # ... and the pipeline an estimate
    median_pct: float
    p95_pct: float
    median_abs_mps: float

    def describe(self, what: str) -> str:
        if self.n_both == 0:
            return f"{what}: no frame with both an estimate and a true speed >= {MIN_TRUTH_SPEED_MPS} m/s"
        cov = 100.0 * self.n_both / max(self.n_truth, 1)
        return (
            f"{what}: speed error median {self.median_pct:.2f} % ({self.median_abs_mps:.3f} m/s), "
            f"p95 {self.p95_pct:.2f} %, coverage {cov:.0f} % ({self.n_both} of {self.n_truth} frames "
            f"with a true speed >= {MIN_TRUTH_SPEED_MPS} m/s)"
        )


def error_summary(est: np.ndarray, truth: np.ndarray) -> ErrorSummary:
    est, truth = np.asarray(est, np.float64), np.asarray(truth, np.float64)
    has_t = np.isfinite(truth) & (truth >= MIN_TRUTH_SPEED_MPS)
    both = has_t & np.isfinite(est)
    if not both.any():
        return ErrorSummary(len(est), int(has_t.sum()), 0, math.nan, math.nan, math.nan)
    err = np.abs(est[both] - truth[both])
    rel = 100.0 * err / truth[both]
    return ErrorSummary(
        len(est),
        int(has_t.sum()),
        int(both.sum()),
        float(np.median(rel)),
        float(np.percentile(rel, 95)),
        float(np.median(err)),
    )
