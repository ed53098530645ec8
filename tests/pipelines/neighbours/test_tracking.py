"""The track filters of pipelines/neighbours/tracking.py on scripted box sequences.

The nearest-UAV filter of §4.2 of the CTU Prague bachelor thesis "Implementation of a computer
vision algorithm for onboard detection of unmanned aircraft": at most max_uavs UAVs; a box goes to
the nearest known UAV within the gate, else it becomes a new UAV, and is ignored when the maximum
is reached; a UAV is dropped after lost_timeout_s. Then the Kalman tracker's additions (prediction
through a gap, ByteTrack's low stage, tentative tracks, crossing targets).
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("scipy")
from uavtune.pipelines.neighbours.tracking import KalmanTracker, SeedFilter, make_tracker  # noqa: E402


def box(cx, cy, w=20.0, h=12.0):
    return [cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2]


def step(tr, t, boxes, scores=None):
    b = np.array(boxes, float).reshape(-1, 4)
    s = np.array(scores if scores is not None else [0.9] * len(b), float)
    return {x.track_id: x for x in tr.update(b, s, t)}


# -- seed filter ---------------------------------------------------------------------------------------
def test_seed_max_count_ignores_new_boxes():
    f = SeedFilter(max_uavs=2, gate_px=50, lost_timeout_s=1.0)
    out = step(f, 0.0, [box(100, 100), box(300, 100), box(500, 100)], [0.5, 0.9, 0.7])
    # the two best boxes become UAVs (best first: 300 -> id 1, 500 -> id 2); the third is ignored
    assert sorted(out) == [1, 2]
    assert out[1].centre[0] == pytest.approx(300) and out[2].centre[0] == pytest.approx(500)
    assert f.ignored == 1
    out = step(f, 0.1, [box(102, 100), box(303, 101), box(497, 99)])
    assert sorted(out) == [1, 2] and f.ignored == 1
    assert out[1].centre[0] == pytest.approx(303)


def test_seed_gate_and_nearest():
    f = SeedFilter(max_uavs=5, gate_px=60, lost_timeout_s=1.0)
    step(f, 0.0, [box(100, 100), box(200, 100)])
    # a box 45 px right of UAV 1 and 55 px left of UAV 2: the nearest is UAV 1
    out = step(f, 0.1, [box(145, 100)])
    assert out[1].seen and out[1].centre[0] == pytest.approx(145)
    assert not out[2].seen  # held at its last position
    # a box farther than the gate from every UAV is a new UAV
    out = step(f, 0.2, [box(145 + 61, 300)])
    assert 3 in out and out[3].seen
    # a box just inside the gate of UAV 2 (last seen at 200,100)
    out = step(f, 0.3, [box(200, 159)])
    assert out[2].seen and len(out) == 3


def test_seed_timeout_frees_a_slot():
    f = SeedFilter(max_uavs=1, gate_px=40, lost_timeout_s=1.0)
    step(f, 0.0, [box(100, 100)])
    out = step(f, 0.5, [box(400, 300)])  # full: ignored, UAV 1 still held
    assert list(out) == [1] and not out[1].seen and f.ignored == 1
    out = step(f, 1.0, [box(400, 300)])  # unseen for exactly 1.0 s: still kept
    assert list(out) == [1] and f.ignored == 1
    out = step(f, 1.05, [box(400, 300)])  # > 1 s: dropped, the new box is UAV 2
    assert list(out) == [2] and out[2].seen
    out = step(f, 1.2, [])
    assert list(out) == [2]
    assert step(f, 2.3, []) == {}


def test_seed_multiple_boxes_of_one_uav_merge():
    f = SeedFilter(max_uavs=3, gate_px=50)
    step(f, 0.0, [box(100, 100)])
    out = step(f, 0.1, [box(104, 100, 26, 14), box(98, 102)], [0.6, 0.8])
    assert list(out) == [1] and f.merged == 1
    assert out[1].score == pytest.approx(0.8) and out[1].centre[0] == pytest.approx(98)
    # duplicates of a brand-new UAV in its first frame are merged too
    out = step(f, 0.2, [box(98, 100), box(400, 400), box(405, 402)], [0.9, 0.7, 0.6])
    assert sorted(out) == [1, 2] and f.merged == 1


def test_seed_min_hits_delays_ids():
    f = SeedFilter(max_uavs=3, gate_px=50, min_hits=3)
    assert step(f, 0.0, [box(100, 100)]) == {}
    assert step(f, 0.1, [box(101, 100)]) == {}
    out = step(f, 0.2, [box(102, 100)])
    assert list(out) == [1] and out[1].hits == 3


# -- Kalman tracker ------------------------------------------------------------------------------------
def test_kalman_predicts_through_a_gap():
    """10 px per frame; 3 missed frames; it reappears 40 px beyond its last box. A 25 px gate
    around the last box (the seed filter) loses it; the prediction keeps the id."""
    dt = 1 / 30
    xs = [100 + 10 * k for k in range(12)]
    seen = [True] * 6 + [False] * 3 + [True] * 3
    k_ids, s_ids = [], []
    kf = KalmanTracker(max_uavs=5, gate_px=25, lost_timeout_s=1.0, high=0.5, low=0.1)
    sf = SeedFilter(max_uavs=5, gate_px=25, lost_timeout_s=1.0)
    for i, (x, s) in enumerate(zip(xs, seen)):
        b = [box(x, 200)] if s else []
        ko = step(kf, i * dt, b)
        so = step(sf, i * dt, b)
        if s:
            k_ids.append([t for t in ko if ko[t].seen])
            s_ids.append([t for t in so if so[t].seen])
    assert all(ids == [1] for ids in k_ids)
    assert s_ids[-1] == [2]  # the seed filter started a new UAV
    # the coasting track's box followed the motion
    kf2 = KalmanTracker(max_uavs=5, gate_px=25, lost_timeout_s=1.0)
    for i in range(6):
        step(kf2, i * dt, [box(100 + 10 * i, 200)])
    out = step(kf2, 6 * dt, [])
    assert not out[1].seen and out[1].centre[0] == pytest.approx(160, abs=3)


def test_kalman_low_scores_continue_but_never_start():
    kf = KalmanTracker(max_uavs=5, gate_px=30, lost_timeout_s=1.0, high=0.5, low=0.1)
    step(kf, 0.0, [box(100, 100)], [0.9])
    out = step(kf, 0.1, [box(103, 100), box(400, 300)], [0.2, 0.3])
    assert list(out) == [1] and out[1].seen and out[1].score == pytest.approx(0.2)
    # a low box with no track nearby stays unassigned; below ``low`` nothing is used
    out = step(kf, 0.2, [box(106, 100)], [0.05])
    assert not out[1].seen


def test_kalman_tentative_tracks_and_max_count():
    kf = KalmanTracker(max_uavs=2, gate_px=30, lost_timeout_s=1.0, min_hits=2)
    assert step(kf, 0.0, [box(100, 100), box(300, 100), box(500, 100)], [0.9, 0.8, 0.7]) == {}
    assert kf.ignored == 1  # the third box: two tracks already exist
    out = step(kf, 0.1, [box(101, 100), box(301, 100)], [0.9, 0.8])
    assert sorted(out) == [1, 2]
    # a one-frame false positive never gets an id (and does not use up the count: max reached)
    kf3 = KalmanTracker(max_uavs=3, gate_px=30, lost_timeout_s=1.0, min_hits=2)
    step(kf3, 0.0, [box(100, 100), box(250, 250)])
    out = step(kf3, 0.1, [box(101, 100)])
    assert list(out) == [1] and len(kf3.tracks) == 1


def test_kalman_keeps_ids_of_crossing_targets():
    """Two targets cross at the same height at 12 px/frame; the seed filter (nearest to the last
    box) swaps or breaks them at the crossing, the constant-velocity prediction does not."""
    dt = 1 / 30
    kf = make_tracker("kalman", max_uavs=4, gate_px=30, lost_timeout_s=1.0, high=0.5, low=0.1)
    sf = make_tracker("seed", max_uavs=4, gate_px=30, lost_timeout_s=1.0)
    k_hist, s_hist = [], []
    for i in range(30):
        a, b = 100 + 12 * i, 448 - 12 * i
        boxes = [box(a, 200), box(b, 203)]
        for tr, hist in ((kf, k_hist), (sf, s_hist)):
            out = tr.update(np.array(boxes, float), np.array([0.9, 0.9]), i * dt)
            m = {}
            for t in out:
                if t.seen and t.det_index >= 0:
                    m[t.det_index] = t.track_id
            hist.append((m.get(0), m.get(1)))
    assert all(h == k_hist[0] for h in k_hist) and None not in k_hist[0]
    assert any(h != s_hist[0] for h in s_hist)


def test_make_tracker_rejects_unknown():
    with pytest.raises(ValueError):
        make_tracker("sort")


# -- the temporal rule: M of N confirmation and the track score ---------------------------------------
@pytest.mark.parametrize("kind", ["kalman", "seed"])
def test_a_flickering_blob_is_never_confirmed(kind):
    # found every other frame (the typical speck of cloud or a bird's wing catching the light)
    tr = make_tracker(kind, max_uavs=5, gate_px=40, lost_timeout_s=1.0, min_hits=3, confirm_window=4)
    reported = set()
    for k in range(60):
        boxes = [box(100 + 0.5 * k, 80)] if k % 2 == 0 else []
        reported |= set(step(tr, k / 30, boxes))
    assert reported == set()


@pytest.mark.parametrize("kind", ["kalman", "seed"])
def test_a_steady_target_is_confirmed_on_its_min_hits_th_frame(kind):
    tr = make_tracker(kind, max_uavs=5, gate_px=40, lost_timeout_s=1.0, min_hits=3, confirm_window=4)
    first = None
    for k in range(10):
        if step(tr, k / 30, [box(100 + 2 * k, 80)]) and first is None:
            first = k
    assert first == 2  # frames 0, 1, 2: three detections


def test_m_of_n_lets_a_target_miss_a_frame_before_it_is_confirmed():
    # 3 detections within 4 frames with a miss between: confirmed with the window, dropped without
    seq = [[box(100, 80)], [], [box(102, 80)], [box(104, 80)], [box(106, 80)]]
    with_window = KalmanTracker(max_uavs=5, gate_px=40, min_hits=3, confirm_window=4)
    strict = KalmanTracker(max_uavs=5, gate_px=40, min_hits=3)
    got = [(bool(step(with_window, k / 30, b)), bool(step(strict, k / 30, b))) for k, b in enumerate(seq)]
    assert [g[0] for g in got] == [False, False, False, True, True]  # 3rd hit on frame 3
    # without a window the track dies at its miss; the one started on frame 2 has its 3rd hit on frame 4
    assert [g[1] for g in got] == [False, False, False, False, True]


@pytest.mark.parametrize("kind", ["kalman", "seed"])
def test_track_confidence_keeps_weak_tracks_out_and_sure_ones_in(kind):
    tr = make_tracker(kind, max_uavs=5, gate_px=40, min_hits=3, confirm_window=5, track_confidence=0.55)
    weak, sure = box(100, 80), box(300, 200)
    out = {}
    for k in range(20):
        # the weak one scores just above the detection threshold, the sure one well above
        out = step(tr, k / 30, [weak, sure], [0.45, 0.8])
    assert len(out) == 1
    (only,) = out.values()
    assert abs(only.centre[0] - 300) < 3 and abs(only.centre[1] - 200) < 3


def test_without_the_temporal_rule_the_tracker_behaves_as_before():
    # confirm_window 0 (= min_hits) and track_confidence 0: a tentative track dies at its first miss
    tr = KalmanTracker(max_uavs=5, gate_px=40, min_hits=2)
    assert not step(tr, 0.0, [box(100, 80)])
    assert not step(tr, 1 / 30, [])
    assert not step(tr, 2 / 30, [box(100, 80)])  # a new tentative track, not the old one's 2nd hit
    assert step(tr, 3 / 30, [box(100, 80)])


def test_a_track_living_on_weak_boxes_is_hidden_and_comes_back_with_its_id():
    # Kalman's low stage keeps a confirmed track alive on boxes below confidence; the track score
    # hides it while they last and shows it again, same id, once the detector is sure again
    tr = KalmanTracker(max_uavs=5, gate_px=40, min_hits=2, track_confidence=0.5, high=0.4, low=0.1)
    shown = []
    for k in range(40):
        s = 0.8 if k < 10 or k >= 25 else 0.2
        shown.append(step(tr, k / 30, [box(100 + k, 80)], [s]))
    assert all(len(x) == 1 for x in shown[1:10])
    first_id = next(iter(shown[5]))
    hidden = [k for k in range(10, 25) if not shown[k]]
    assert hidden and hidden[0] <= 13 and hidden[-1] == 24  # hidden within a few weak boxes, until they end
    assert set(shown[-1]) == {first_id}  # back, the same UAV


# -- the verifier's probabilities ------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["kalman", "seed"])
def test_a_track_is_reported_only_while_its_mean_verifier_probability_reaches_verify(kind):
    """Two steady tracks, one the verifier calls a UAV (P 0.9 each frame), one it does not (P 0.2):
    with verify 0.6 only the first is ever reported; the second neither confirms nor shows. The
    mean is over the track's detections: after enough low frames the first is hidden too."""
    tr = make_tracker(kind, max_uavs=5, gate_px=50, lost_timeout_s=1.0, min_hits=2, verify=0.6, high=0.5, low=0.1)
    b = [box(100, 100), box(400, 100)]
    seen = set()
    for k in range(10):
        out = tr.update(np.array(b, float), np.array([0.9, 0.9]), k / 30, verify=[0.9, 0.2])
        seen |= {round(x.centre[0]) for x in out}
    assert seen == {100}
    (t1,) = [x for x in tr.tracks if x.track_id]  # the other is confirmed but held back: no id
    assert t1.verify_mean == pytest.approx(0.9) and t1.verify_n == 10
    # P 0.1 from now on: after n detections the mean is (9 + 0.1 (n - 10)) / n, 0.6 at n = 16, under it after
    shown = []
    for k in range(10, 20):
        out = tr.update(np.array(b, float), np.array([0.9, 0.9]), k / 30, verify=[0.1, 0.2])
        shown.append(any(round(x.centre[0]) == 100 for x in out))
    assert shown == [True] * 6 + [False] * 4


@pytest.mark.parametrize("kind", ["kalman", "seed"])
def test_with_verify_stat_median_a_few_doubtful_frames_do_not_hold_a_drone_back(kind):
    """A drone the verifier is sure of on most frames but calls "not a UAV" on every third (P 0.95,
    0.95, 0.05, ...: a far drone against the sky): the mean falls to 0.65, under verify 0.8, after
    the third frame and holds it back from then on; the median (0.95) reports it on every frame
    from its second. A track the verifier doubts on most frames (P 0.1, 0.1, 0.9, ...) is never
    reported with either. The statistics are checked against the statistics module."""
    import statistics

    seq_drone = [0.95, 0.95, 0.05] * 10
    seq_clutter = [0.1, 0.1, 0.9] * 10
    for stat in ("mean", "median"):
        tr = make_tracker(kind, max_uavs=5, gate_px=50, min_hits=2, verify=0.8, verify_stat=stat, high=0.5, low=0.1)
        b = np.array([box(100, 100), box(400, 100)], float)
        shown = []
        for k in range(30):
            out = tr.update(b, np.array([0.9, 0.9]), k / 30, verify=[seq_drone[k], seq_clutter[k]])
            xs = {round(x.centre[0]) for x in out}
            assert 400 not in xs, (stat, k)
            shown.append(100 in xs)
        if stat == "mean":
            assert shown[1] and not any(shown[3:]), shown
        else:
            assert all(shown[1:]), shown
        drone = min(tr.tracks, key=lambda t: t.centre[0])
        assert drone.verify_median == pytest.approx(statistics.median(seq_drone))
        assert drone.verify_mean == pytest.approx(statistics.mean(seq_drone))
    with pytest.raises(ValueError, match="verify_stat 'mode'"):
        make_tracker(kind, verify_stat="mode")


@pytest.mark.parametrize("kind", ["kalman", "seed"])
@pytest.mark.parametrize(
    "after, last_shown",
    [(0, 16), (16, 40), (17, 16)],
    ids=["no hold", "held: verified over 16 detections", "not held: under verify by its 17th"],
)
def test_the_verifiers_hold_keeps_a_verified_track_while_it_stays_above_verify_hold(kind, after, last_shown):
    """P 0.9 on the first 10 detections, then 0.1: the mean after n detections is
    (9 + 0.1 (n - 10)) / n, which is 0.6 (verify) at n = 16 and 0.3 (verify_hold) at n = 40. Without
    the hold the track is reported up to its 16th detection; held after 16 detections it stays
    reported up to its 40th; a hold after 17 never starts (the mean is under verify by then). The
    clutter track (P 0.2) is never reported, and a held track is never listed as rejected."""
    tr = make_tracker(
        kind,
        max_uavs=5,
        gate_px=50,
        min_hits=2,
        verify=0.6,
        verify_hold=0.3,
        verify_hold_after=after,
        high=0.5,
        low=0.1,
    )
    b = np.array([box(100, 100), box(400, 100)], float)
    shown = []
    for n in range(1, 61):
        out = tr.update(b, np.array([0.9, 0.9]), n / 30, verify=[0.9 if n <= 10 else 0.1, 0.2])
        xs = {round(x.centre[0]) for x in out}
        assert 400 not in xs
        shown.append(100 in xs)
        rejected = {round(x.centre[0]) for x in tr.rejected()}
        assert (100 in rejected) == (n >= 2 and 100 not in xs), n
    want = [n >= 2 and n <= last_shown for n in range(1, 61)]  # confirmed on its 2nd detection
    assert shown == want


def test_a_held_track_is_let_go_under_verify_hold_and_held_again_over_verify():
    """Held once (P 0.9 on 10 detections, verify 0.6, hold after 5), let go when the mean falls under
    verify_hold 0.5 (then P 0 on 9: 9 / 19 = 0.47 on the 19th detection), reported again when the mean
    reaches verify once more (then P 1: (9 + k) / (19 + k) = 0.6 at k = 6, the 25th)."""
    tr = make_tracker("kalman", min_hits=2, verify=0.6, verify_hold=0.5, verify_hold_after=5, high=0.5, low=0.1)
    b = np.array([box(100, 100)], float)
    ps = [0.9] * 10 + [0.0] * 9 + [1.0] * 10
    shown = []
    for n, pv in enumerate(ps, 1):
        shown.append(bool(tr.update(b, np.array([0.9]), n / 30, verify=[pv])))
    mean = np.cumsum(ps) / np.arange(1, len(ps) + 1)
    assert mean[17] >= 0.5 > mean[18] and mean[23] < 0.6 <= mean[24] + 1e-12
    assert shown == [False] + [True] * 17 + [False] * 6 + [True] * 5


def test_without_verifier_probabilities_verify_lets_every_track_through():
    """A frame without probabilities (no verifier ran) leaves the mean at 1: nothing is hidden."""
    tr = make_tracker("kalman", min_hits=2, verify=0.9, high=0.5, low=0.1)
    for k in range(3):
        out = tr.update(np.array([box(100, 100)], float), np.array([0.9]), k / 30)
    assert len(out) == 1 and out[0].verify_n == 0 and out[0].verify_mean == 1.0
    with pytest.raises(ValueError, match="2 probabilities for 1 boxes"):
        tr.update(np.array([box(100, 100)], float), np.array([0.9]), 0.2, verify=[0.5, 0.5])


def test_the_verifier_mean_forgets_after_its_memory(monkeypatch):
    """A drone the verifier doubts while it is far (P 0.05 for 40 frames) and is sure of once near
    (P 0.95): the plain mean of the first VERIFY_MEMORY detections, then an exponential mean of
    weight 1 / VERIFY_MEMORY, reaches 0.7 after k high frames with 0.95 - 0.9 (1 - 1/M)^k >= 0.7."""
    import math

    from uavtune.pipelines.neighbours import tracking

    m = 30
    monkeypatch.setattr(tracking, "VERIFY_MEMORY", m)  # the app's 0 is the plain mean (test above)
    want = math.ceil(math.log(0.25 / 0.9) / math.log(1 - 1 / m))
    tr = make_tracker("kalman", min_hits=2, verify=0.7, high=0.5, low=0.1, lost_timeout_s=5.0)
    first = None
    for k in range(40 + 3 * m):
        p = 0.05 if k < 40 else 0.95
        out = tr.update(np.array([box(100, 100)], float), np.array([0.9]), k / 30, verify=[p])
        if out and first is None:
            first = k - 40 + 1  # high frames seen when it is first reported
    assert first == want


@pytest.mark.parametrize("low_boxes, want", [(True, 0.5), (False, 0.9)])
def test_the_verifier_mean_over_every_box_or_the_high_ones_only(monkeypatch, low_boxes, want):
    """A track alternating high boxes (score 0.9, P 0.9) and low ones (score 0.2, P 0.1): the mean
    over every box is 0.5; over the high ones only (VERIFY_LOW_BOXES False) 0.9."""
    from uavtune.pipelines.neighbours import tracking

    monkeypatch.setattr(tracking, "VERIFY_LOW_BOXES", low_boxes)
    tr = make_tracker("kalman", min_hits=2, verify=0.0, high=0.5, low=0.1)
    for k in range(10):
        hi = k % 2 == 0
        tr.update(np.array([box(100, 100)], float), np.array([0.9 if hi else 0.2]), k / 30, verify=[0.9 if hi else 0.1])
    (t,) = tr.tracks
    assert t.verify_mean == pytest.approx(want) and t.verify_n == (10 if low_boxes else 5)
