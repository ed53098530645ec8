"""Track filters for neighbour UAVs: the nearest-UAV filter of §4.2 of the thesis "Implementation of
a computer vision algorithm for onboard detection of unmanned aircraft", and a Kalman tracker.

Both take per frame the detections (x1, y1, x2, y2 in frame pixels, score) and the frame time, and
keep at most ``max_uavs`` UAVs with stable integer ids (1, 2, ... in order of confirmation).

``SeedFilter`` — the thesis' §4.2, as written:

* each box goes to the UAV *closest* to it among the UAVs known from previous frames (centre
  distance to the UAV's last box), when that distance is within ``gate_px`` (the thesis says
  "closest" without a gate; an unbounded gate would glue every box to the first UAV);
* several boxes may go to the same UAV in one frame ("multiple detections of the same UAV are all
  assigned to this UAV"); the UAV takes the best-scoring of them, the others are merged away;
* a box near no UAV becomes a new UAV, unless ``max_uavs`` are known: then it is ignored until a
  UAV is cleared;
* a UAV not seen for more than ``lost_timeout_s`` is cleared (1 s in the paper, 4 s on the slow
  onboard computer); until then its last known position is kept (``seen`` = False).

``KalmanTracker`` — beyond the thesis: a constant-velocity Kalman filter per UAV on the box
(cx, cy, w, h and their rates; noise scaled with the box size as ByteTrack does), Hungarian
assignment (scipy's ``linear_sum_assignment``) on a gated cost, and ByteTrack's two stages:
boxes scoring at least ``high`` are matched first against every track; the remaining tracks are
then matched against the low boxes (``low`` <= score < ``high``), which can continue a track but
never start one. Cost = centre distance / gate_px + 0.5 |log(w_det / w_pred)|; pairs farther than
``gate_px`` from the prediction or whose widths differ by more than 2x are not allowed. A new
track is tentative until ``min_hits`` detections; a tentative track that misses a frame is dropped
(as in ByteTrack), a confirmed one coasts on its prediction until ``lost_timeout_s``. An unmatched
box overlapping a track's box of this frame or its prediction (IoU >= 0.3, or its centre inside that
box) is a duplicate detection and starts nothing (the thesis' "multiple detections of the same
UAV"); two tracks whose boxes overlap at IoU > 0.7 are one UAV: the one with fewer hits goes.
``min_hits`` applies to the thesis' filter too (1 = the thesis: a UAV counts from its first box).

The temporal cue (both filters; beyond the thesis). A single frame does not tell a bird, a speck of
cloud or a bush from a drone a few pixels across; what a track does over a few frames does:

* **M of N confirmation** (the classic radar rule): a new track is reported once it has ``min_hits``
  detections within its first ``confirm_window`` frames. Clutter that flickers (found in one frame,
  lost in the next) never collects them; a steady target is reported from its ``min_hits``-th
  frame. A tentative Kalman track that can no longer reach ``min_hits`` in its window is dropped
  (``confirm_window = min_hits``: dropped at its first miss, as in ByteTrack).
* **A track score**: a running mean of the track's detection scores (exponential, weight
  ``TRACK_SCORE_WEIGHT`` = 0.25 on the newest: about the last four detections). A track is
  confirmed, and a confirmed one reported, only while its score reaches ``track_confidence``. The
  Kalman tracker's second stage keeps a track alive on boxes below ``confidence``; a false alarm
  (a cloud, a bush, a bird) lives mostly on such boxes, while a drone the detector is sure of in
  most frames keeps a high score. A confirmed track whose score falls below is hidden, not
  dropped: it keeps its id and is reported again when its score recovers. A tentative track whose
  window ends below the score is dropped and may start again.
* **The verifier's verdict** (verifier.py): with ``verify`` > 0 every box comes with the patch
  verifier's P(UAV), and a track is reported only while a statistic of it over all its
  detections (``verify_stat``: their mean, or their median) reaches ``verify``. Over the whole
  track, not a running window: a bird or an aircraft the verifier sees well on most frames stays
  out however the detector scores it, and one drone-like frame does not let it in. The median
  also keeps a drone in that the verifier doubts on a minority of its frames (a far drone against
  the sky: sure on most frames, P near 0 on some), which the mean holds back for as long as
  those frames weigh on it. A track held back this way lives on as any other (``rejected``:
  drawn as "not a UAV") and gets its public id only when it is first reported.
* **The verifier's hold** (``verify_hold_after``, ``verify_hold``; off by default): a track whose
  statistic has reached ``verify`` over at least ``verify_hold_after`` detections stays reported
  while it stays at or above ``verify_hold``, and is let go under it (reported again when it
  reaches ``verify``). What a track is does not change from frame to frame, but the verifier's
  view of it does: a far drone it was sure of turns doubtful for a stretch (smaller, against a
  cloud edge, blurred by a pan), and the whole-track mean, dragged under ``verify``, drops a leader
  the follower had for seconds. The hold keeps such a track and still lets go of one the verifier
  has turned against. It only adds frames to tracks that were reported once, so a clip without a
  false UAV gets none; but a false UAV that was reported once is kept as long as a drone is.
  Measured with the shipped detector (docs/detector.md, "The verifier's hold"): on clips the
  verifier never saw it gives back whole far-drone clips, and on the test split it kept a
  helicopter for its whole clip; the app does not use it.

On the validation split of the CC0 clips (uavtune.benchmarks.detector_tracks --split val --grid),
with the detector the app ships, reporting by the score (not only confirming by it) is what
removes the false UAVs that the low stage keeps alive: see docs/detector.md for the figures.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

import numpy as np

from .layouts import iou_matrix

#: weight of the newest detection in the track score (an exponential running mean)
TRACK_SCORE_WEIGHT = 0.25
#: the verifier's mean over a track: the plain mean of its first VERIFY_MEMORY detections, then an
#: exponential running mean with weight 1 / VERIFY_MEMORY; 0 = the plain mean over the whole track.
#: 0 by measurement: on the validation split of the CC0 clips (confidence 0.3, min_hits 2, verify
#: 0.7) the whole-track mean gave drone recall 0.941 and 0.000 / 0.125 / 0.087 false UAVs per frame
#: (bird / aeroplane / helicopter), a memory of 30 detections 0.921 and 0.006 / 0.168 / 0.067, of 90
#: 0.924 and 0.000 / 0.130 / 0.071: forgetting lets a drone the verifier doubted at first in sooner,
#: but hides a drone whose patches turn doubtful later, and lets an aircraft in on a drone-like stretch
VERIFY_MEMORY = 0
#: the boxes whose verifier probability counts: all that join a track (True), or only those at or
#: above the Kalman tracker's ``high`` threshold (False). True by measurement (validation split,
#: confidence 0.3, min_hits 2, verify 0.7): all boxes gave recall 0.941, precision 0.997 and
#: 0.000 / 0.125 / 0.087 false UAVs per frame, the high boxes only 0.941, 0.982 and 0.000 / 0.146 / 0.114
VERIFY_LOW_BOXES = True
#: the statistics of a track's P(UAV) that ``verify`` can be compared with (``verify_stat``)
VERIFY_STATS = ("mean", "median")


@dataclass(eq=False)  # compared by identity (the fields hold arrays)
class Track:
    """One UAV as a tracker knows it. ``box`` x1, y1, x2, y2 in frame pixels."""

    track_id: int  # 0 while tentative (no public id yet)
    box: np.ndarray
    score: float
    first_t: float
    last_t: float
    hits: int = 1
    seen: bool = True  # updated by a detection in the current frame
    det_index: int = -1  # index of that detection in the frame's list, else -1
    confirmed: bool = False
    frames: int = 1  # frames the track has lived through (its first included)
    track_score: float = 0.0  # running mean of its detections' scores (TRACK_SCORE_WEIGHT)
    verify_avg: float = 0.0  # the mean of its detections' verifier probabilities P(UAV) (VERIFY_MEMORY)
    verify_n: int = 0  # detections that had one
    verify_sorted: list[float] = field(default_factory=list)  # those probabilities, sorted (the median)
    held: bool = False  # verified once and still held by verify_hold (the verifier's hold)
    # Kalman state (KalmanTracker only)
    x: np.ndarray | None = None
    P: np.ndarray | None = None

    @property
    def centre(self) -> np.ndarray:
        return np.array([(self.box[0] + self.box[2]) / 2, (self.box[1] + self.box[3]) / 2])

    @property
    def verify_mean(self) -> float:
        """The mean verifier probability of its detections (1 when none had one)."""
        return self.verify_avg if self.verify_n else 1.0

    @property
    def verify_median(self) -> float:
        """The median verifier probability of its detections (1 when none had one)."""
        s, n = self.verify_sorted, len(self.verify_sorted)
        if not n:
            return 1.0
        return s[n // 2] if n % 2 else 0.5 * (s[n // 2 - 1] + s[n // 2])

    def verify_level(self, stat: str) -> float:
        """The track's verifier verdict: the ``stat`` (VERIFY_STATS) of its detections' P(UAV)."""
        return self.verify_median if stat == "median" else self.verify_mean


def _centres(boxes: np.ndarray) -> np.ndarray:
    b = np.asarray(boxes, np.float64).reshape(-1, 4)
    return np.column_stack(((b[:, 0] + b[:, 2]) / 2, (b[:, 1] + b[:, 3]) / 2))


class _Base:
    def __init__(
        self,
        *,
        max_uavs: int = 5,
        gate_px: float = 60.0,
        lost_timeout_s: float = 1.0,
        min_hits: int = 1,
        confirm_window: int = 0,
        track_confidence: float = 0.0,
        verify: float = 0.0,
        verify_stat: str = "mean",
        verify_hold: float = 0.0,
        verify_hold_after: int = 0,
    ):
        self.max_uavs = int(max_uavs)
        self.gate_px = float(gate_px)
        self.lost_timeout_s = float(lost_timeout_s)
        self.min_hits = max(1, int(min_hits))
        #: frames within which a new track needs ``min_hits`` detections (at least min_hits)
        self.confirm_window = max(self.min_hits, int(confirm_window))
        self.track_confidence = float(track_confidence)
        self.verify = float(verify)
        if verify_stat not in VERIFY_STATS:
            raise ValueError(f"verify_stat {verify_stat!r}: expected one of {', '.join(VERIFY_STATS)}")
        self.verify_stat = verify_stat
        #: the verifier's hold: a track whose statistic reached ``verify`` over at least
        #: ``verify_hold_after`` detections is reported while it stays at or above ``verify_hold``
        #: (0 detections = no hold; module docstring)
        self.verify_hold = float(verify_hold)
        self.verify_hold_after = int(verify_hold_after)
        self._p = None  # this frame's verifier probabilities: per box, or a callable of box indices
        self._pending: list[tuple[Track, int]] = []
        self._boxes_n = 0
        self.reset()

    def reset(self) -> None:
        self.tracks: list[Track] = []
        self._next_id = 1
        self.ignored = 0  # boxes ignored because max_uavs UAVs were known (last frame)
        self.merged = 0  # extra boxes merged into a UAV that already had one (last frame)

    def _confirm(self, tr: Track) -> None:
        if (
            not tr.confirmed
            and tr.hits >= self.min_hits
            and tr.frames <= self.confirm_window
            and tr.track_score >= self.track_confidence - 1e-12
        ):
            tr.confirmed = True

    def _name(self, tr: Track) -> None:
        """A confirmed track gets its public id when it is first reported: at once, or, held back by
        the verifier, once the verifier passes it (:meth:`_passes`; ids count reported UAVs only)."""
        if tr.confirmed and not tr.track_id and self._passes(tr):
            tr.track_id = self._next_id
            self._next_id += 1

    def _reaches(self, tr: Track) -> bool:
        """Whether the track's statistic reaches ``verify`` (always, with the verifier off)."""
        return tr.verify_level(self.verify_stat) >= self.verify - 1e-12

    def _passes(self, tr: Track) -> bool:
        """The verifier's verdict on a track: its statistic reaches ``verify``, or it is held."""
        return self._reaches(tr) or (tr.held and self.verify_hold_after > 0)

    def held_only(self, tr: Track) -> bool:
        """Whether the verifier's hold alone passes the track (its statistic is under ``verify``)."""
        return self._passes(tr) and not self._reaches(tr)

    def _hold(self) -> None:
        """The verifier's hold, after a frame's probabilities: a track is held once its statistic
        reaches ``verify`` over at least ``verify_hold_after`` detections, and let go when it falls
        under ``verify_hold`` (never above ``verify``); it may be held again later."""
        if self.verify_hold_after <= 0:
            return
        low = min(self.verify_hold, self.verify) - 1e-12
        for tr in self.tracks:
            level = tr.verify_level(self.verify_stat)
            if tr.held:
                tr.held = level >= low
            else:
                tr.held = tr.verify_n >= self.verify_hold_after and self._reaches(tr)

    def _hopeless(self, tr: Track) -> bool:
        """A tentative track that can no longer be confirmed in its window (M of N, module docstring)."""
        if tr.confirmed:
            return False
        left = self.confirm_window - tr.frames
        return left <= 0 or tr.hits + left < self.min_hits

    def _expire(self, t: float) -> None:
        self.tracks = [tr for tr in self.tracks if t - tr.last_t <= self.lost_timeout_s + 1e-9]

    def confirmed(self) -> list[Track]:
        """The UAVs to report: confirmed tracks (seen this frame or held until the timeout) whose
        track score reaches ``track_confidence`` and that the verifier passes (:meth:`_passes`)."""
        lim = self.track_confidence - 1e-12
        for tr in self.tracks:
            self._name(tr)
        return sorted(
            (tr for tr in self.tracks if tr.confirmed and tr.track_score >= lim and self._passes(tr)),
            key=lambda tr: tr.track_id,
        )

    def rejected(self) -> list[Track]:
        """Tracks seen in this frame that would be reported but for the verifier: confirmed, their
        track score reaching ``track_confidence``, their P(UAV) under ``verify`` and not held (the
        overlay draws them as "not a UAV")."""
        lim = self.track_confidence - 1e-12
        return [
            tr
            for tr in self.tracks
            if tr.seen and tr.confirmed and tr.track_score >= lim and tr.verify_n and not self._passes(tr)
        ]

    def _frame(self, boxes, scores, verify) -> tuple[np.ndarray, np.ndarray]:
        """This frame's boxes and scores as arrays; where its verifier probabilities come from."""
        boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
        scores = np.asarray(scores, np.float64).reshape(-1)
        self._p = verify if (verify is None or callable(verify)) else np.asarray(verify, np.float64).reshape(-1)
        if self._p is not None and not callable(self._p) and len(self._p) != len(scores):
            raise ValueError(f"verify: {len(self._p)} probabilities for {len(scores)} boxes")
        self._pending = []
        self._boxes_n = len(scores)
        self._scores = scores
        return boxes, scores

    def _verified(self, tr: Track, i: int) -> None:
        """Box ``i`` of this frame joined the track: its verifier probability will count in the mean."""
        if self._p is not None and 0 <= i < self._boxes_n:
            if VERIFY_LOW_BOXES or self._scores[i] >= getattr(self, "high", 0.0):
                self._pending.append((tr, i))

    def _done(self) -> list[Track]:
        """The end of a frame: the verifier probabilities of the boxes that joined a track (a
        callable source is asked once, for those boxes only), then the UAVs to report."""
        if self._pending:
            idx = np.array(sorted({i for _, i in self._pending}), np.int64)
            p = np.asarray(self._p(idx) if callable(self._p) else self._p[idx], np.float64).reshape(-1)
            at = dict(zip(idx.tolist(), p.tolist(), strict=True))
            for tr, i in self._pending:
                if math.isfinite(at[i]):
                    tr.verify_n += 1
                    w = 1.0 / min(tr.verify_n, VERIFY_MEMORY) if VERIFY_MEMORY else 1.0 / tr.verify_n
                    tr.verify_avg += w * (at[i] - tr.verify_avg)
                    bisect.insort(tr.verify_sorted, at[i])
            self._pending = []
        self._hold()
        return self.confirmed()

    def _scored(self, tr: Track, score: float, i: int) -> None:
        """Detection ``i`` of score ``score`` joined the track: one more hit, the scores updated."""
        tr.hits += 1
        tr.track_score += TRACK_SCORE_WEIGHT * (float(score) - tr.track_score)
        self._verified(tr, i)


class SeedFilter(_Base):
    """The thesis' §4.2: nearest known UAV within a gate, else a new UAV (module docstring)."""

    def update(self, boxes: np.ndarray, scores: np.ndarray, t: float, verify=None) -> list[Track]:
        """One frame's boxes, scores and (optionally) verifier probabilities P(UAV): an array per
        box, or a callable ``f(box indices) -> P`` asked only for the boxes that join a track."""
        boxes, scores = self._frame(boxes, scores, verify)
        self._expire(t)
        known = list(self.tracks)  # UAVs from previous frames
        ref = _centres(np.array([tr.box for tr in known])) if known else np.zeros((0, 2))
        for tr in self.tracks:
            tr.seen = False
            tr.det_index = -1
            tr.frames += 1
        self.ignored = self.merged = 0
        order = np.lexsort((np.arange(len(scores)), -scores))  # best box first
        cen = _centres(boxes)
        for i in order:
            if len(known):
                d = np.hypot(*(ref - cen[i]).T)
                j = int(np.argmin(d))
                if d[j] <= self.gate_px:
                    tr = known[j]
                    if tr.seen:  # a second box of the same UAV this frame
                        self.merged += 1
                        continue
                    tr.box, tr.score, tr.last_t, tr.seen, tr.det_index = (
                        boxes[i].copy(),
                        float(scores[i]),
                        t,
                        True,
                        int(i),
                    )
                    self._scored(tr, scores[i], int(i))
                    self._confirm(tr)
                    continue
            # near no known UAV: a new one, or ignored at the maximum. A box close to a UAV created
            # earlier in this same frame is a duplicate of it.
            new = [tr for tr in self.tracks if tr not in known]
            if new:
                d = [math.hypot(*(tr.centre - cen[i])) for tr in new]
                if min(d) <= self.gate_px:
                    self.merged += 1
                    continue
            if len(self.tracks) >= self.max_uavs:
                self.ignored += 1
                continue
            tr = Track(0, boxes[i].copy(), float(scores[i]), t, t, det_index=int(i), track_score=float(scores[i]))
            self._verified(tr, int(i))
            self.tracks.append(tr)
            self._confirm(tr)
        self.tracks = [tr for tr in self.tracks if not self._hopeless(tr)]
        return self._done()


# -- Kalman --------------------------------------------------------------------------------------
_W_POS = 1.0 / 20.0  # ByteTrack's std_weight_position
_W_VEL = 1.0 / 160.0  # ByteTrack's std_weight_velocity
_MIN_SIZE = 4.0  # px: noise floor for tiny boxes


def _duplicate(box: np.ndarray, others: np.ndarray) -> bool:
    """The box overlaps one of ``others`` (IoU >= 0.3) or its centre lies inside one."""
    if iou_matrix(box[None], others).max() >= 0.3:
        return True
    cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
    return bool(np.any((others[:, 0] <= cx) & (cx <= others[:, 2]) & (others[:, 1] <= cy) & (cy <= others[:, 3])))


_F = np.eye(8)
_DIAG4 = np.arange(4)


def _box_to_z(b: np.ndarray) -> np.ndarray:
    return np.array([(b[0] + b[2]) / 2, (b[1] + b[3]) / 2, b[2] - b[0], b[3] - b[1]], np.float64)


def _z_to_box(z: np.ndarray) -> np.ndarray:
    cx, cy, w, h = z[:4]
    return np.array([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2])


class KalmanTracker(_Base):
    """Constant-velocity Kalman + Hungarian + ByteTrack two-stage association (module docstring)."""

    def __init__(self, *, high: float = 0.5, low: float = 0.1, **kw):
        import scipy.optimize  # noqa: F401  (imported here, not on the first frame: it takes ~0.3 s)

        self.high = float(high)
        self.low = float(low)
        super().__init__(**kw)

    def reset(self) -> None:
        super().reset()
        self._t: float | None = None

    @staticmethod
    def _size(x: np.ndarray) -> float:
        return max(_MIN_SIZE, float(max(x[2], x[3])))

    def _predict(self, tr: Track, dt: float) -> None:
        F = _F.copy()
        F[_DIAG4, _DIAG4 + 4] = dt
        s = self._size(tr.x)
        # noise per second of a 30 fps frame interval, scaled to dt
        k = max(dt, 1e-3) * 30.0
        q = np.r_[np.full(4, (_W_POS * s) ** 2), np.full(4, (_W_VEL * s * 30.0) ** 2)] * k
        tr.x = F @ tr.x
        tr.x[2:4] = np.maximum(tr.x[2:4], 1.0)
        tr.P = F @ tr.P @ F.T + np.diag(q)
        tr.box = _z_to_box(tr.x)

    def _update(self, tr: Track, box: np.ndarray) -> None:
        z = _box_to_z(box)
        s = self._size(z)
        S = tr.P[:4, :4] + np.eye(4) * (_W_POS * s) ** 2  # H P H^T + R, H = [I 0]
        K = np.linalg.solve(S, tr.P[:4, :]).T  # P H^T S^-1 (S symmetric)
        tr.x = tr.x + K @ (z - tr.x[:4])
        tr.P = tr.P - K @ tr.P[:4, :]
        tr.box = _z_to_box(tr.x)

    def _new(self, box: np.ndarray, score: float, t: float, i: int) -> Track:
        z = _box_to_z(box)
        s = self._size(z)
        x = np.r_[z, np.zeros(4)]
        P = np.diag(np.r_[np.full(4, (2 * _W_POS * s) ** 2), np.full(4, (10 * _W_VEL * s * 30.0) ** 2)])
        return Track(0, box.copy(), float(score), t, t, x=x, P=P, det_index=i, track_score=float(score))

    def _cost(self, tracks: list[Track], boxes: np.ndarray) -> np.ndarray:
        if not tracks or not len(boxes):
            return np.zeros((len(tracks), len(boxes)))
        pc = np.array([tr.x[:2] for tr in tracks])
        pw = np.array([max(tr.x[2], 1.0) for tr in tracks])
        dc = _centres(boxes)
        dw = np.maximum(boxes[:, 2] - boxes[:, 0], 1.0)
        dist = np.hypot(pc[:, None, 0] - dc[None, :, 0], pc[:, None, 1] - dc[None, :, 1])
        lw = np.abs(np.log(dw[None, :] / pw[:, None]))
        cost = dist / self.gate_px + 0.5 * lw
        cost[(dist > self.gate_px) | (lw > math.log(2.0))] = np.inf
        return cost

    def _assign(self, tracks: list[Track], boxes: np.ndarray) -> tuple[list[tuple[int, int]], list[int], list[int]]:
        """Hungarian on the gated cost: (matches (track, box), unmatched tracks, unmatched boxes)."""
        nt, nb = len(tracks), len(boxes)
        if nt == 0 or nb == 0:
            return [], list(range(nt)), list(range(nb))
        from scipy.optimize import linear_sum_assignment

        cost = self._cost(tracks, boxes)
        big = 1e6
        c = np.where(np.isfinite(cost), cost, big)
        r, k = linear_sum_assignment(c)
        matches = [(int(a), int(b)) for a, b in zip(r, k) if c[a, b] < big]
        mt = {a for a, _ in matches}
        mb = {b for _, b in matches}
        return matches, [i for i in range(nt) if i not in mt], [j for j in range(nb) if j not in mb]

    def update(self, boxes: np.ndarray, scores: np.ndarray, t: float, verify=None) -> list[Track]:
        """One frame's boxes, scores and (optionally) verifier probabilities P(UAV): an array per
        box, or a callable ``f(box indices) -> P`` asked only for the boxes that join a track."""
        boxes, scores = self._frame(boxes, scores, verify)
        dt = 0.0 if self._t is None else max(0.0, t - self._t)
        self._t = t
        self._expire(t)
        self.ignored = self.merged = 0
        for tr in self.tracks:
            tr.seen = False
            tr.det_index = -1
            tr.frames += 1
            self._predict(tr, dt)
        hi = np.flatnonzero(scores >= self.high)
        lo = np.flatnonzero((scores >= self.low) & (scores < self.high))
        # stage 1: every track against the high boxes
        m1, un_t, un_b = self._assign(self.tracks, boxes[hi])
        for a, b in m1:
            self._hit(self.tracks[a], boxes[hi[b]], scores[hi[b]], t, int(hi[b]))
        # stage 2: the remaining tracks against the low boxes
        rest = [self.tracks[i] for i in un_t]
        m2, _, _ = self._assign(rest, boxes[lo])
        for a, b in m2:
            self._hit(rest[a], boxes[lo[b]], scores[lo[b]], t, int(lo[b]))
        # tentative tracks that can no longer be confirmed in their window are dropped (M of N; with
        # confirm_window = min_hits at their first miss, as in ByteTrack); the others and confirmed
        # ones coast on their prediction
        self.tracks = [tr for tr in self.tracks if not self._hopeless(tr)]
        # unmatched high boxes start tracks (best first), up to max_uavs; a box overlapping a known
        # UAV (its box of this frame or its prediction) is a duplicate detection of it (the thesis'
        # Fig. 5.7), not a new UAV
        taken = [tr.box for tr in self.tracks]
        for b in sorted(un_b, key=lambda j: (-scores[hi[j]], j)):
            i = int(hi[b])
            if taken and _duplicate(boxes[i], np.array(taken)):
                self.merged += 1
                continue
            if len(self.tracks) >= self.max_uavs:
                self.ignored += 1
                continue
            tr = self._new(boxes[i], scores[i], t, i)
            self._verified(tr, i)
            self.tracks.append(tr)
            self._confirm(tr)
            taken.append(tr.box)
        self._remove_duplicate_tracks()
        return self._done()

    def _remove_duplicate_tracks(self) -> None:
        """Two tracks on one UAV (their boxes overlap at IoU > 0.7): keep the one with more hits
        (ByteTrack's remove_duplicate_stracks keeps the older)."""
        if len(self.tracks) < 2:
            return
        b = np.array([tr.box for tr in self.tracks])
        iou = iou_matrix(b, b)
        drop = set()
        for i in range(len(self.tracks)):
            for j in range(i + 1, len(self.tracks)):
                if iou[i, j] > 0.7 and i not in drop and j not in drop:
                    a, c = self.tracks[i], self.tracks[j]
                    drop.add(j if (a.hits, -a.first_t) >= (c.hits, -c.first_t) else i)
        if drop:
            self.tracks = [tr for k, tr in enumerate(self.tracks) if k not in drop]

    def _hit(self, tr: Track, box: np.ndarray, score: float, t: float, i: int) -> None:
        self._update(tr, box)
        tr.score, tr.last_t, tr.seen, tr.det_index = float(score), t, True, i
        self._scored(tr, score, i)
        self._confirm(tr)


def make_tracker(kind: str, **kw):
    if kind == "seed":
        kw.pop("high", None)
        kw.pop("low", None)
        return SeedFilter(**kw)
    if kind == "kalman":
        return KalmanTracker(**kw)
    raise ValueError(f"tracker {kind!r}: expected seed or kalman")
