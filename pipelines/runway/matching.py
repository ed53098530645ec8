"""Putative correspondences of §III.B of the synthetic-vision auto-land paper (see the package
docstring), and its §IV.E's SSD, plus ORB and SIFT.

NCC (the paper's method). For every corner X_i of one image and X'_j of the other, the
normalized cross-correlation of the ``patch`` x ``patch`` windows around them,

    NCC = sum (I1 - mean1)(I2 - mean2) / sqrt(sum (I1 - mean1)^2 sum (I2 - mean2)^2),

is computed for all pairs within ``radius`` pixels of each other: as one matrix product of
zero-mean, unit-norm patch vectors (N1 x P times P x N2) when the radius is large (acquisition),
or, when it is small (tracking), only for the pairs a grid of radius-sized cells proposes (one
row-wise product per pair) - the same result at a fraction of the cost. A pair is kept when
each is the other's best (mutual best: the one-to-one correspondence of §III.B(b)) and the NCC
is at least ``min_score``. Optionally (``ratio`` < 1, beyond the paper) the best must also be
distinct from the second best in its row: with the patch distance d = sqrt(2 - 2 NCC) between
unit vectors, d_best < ratio * d_second (Lowe's ratio test). SSD (§IV.E) is the same with the
mean squared grey difference per pixel as the (lower = better) score and ``max_ssd`` as the
acceptance bound; it is *not* invariant to brightness and contrast changes, which is why NCC
is the default.

Sub-pixel positions (beyond the paper, needed for sub-pixel homographies): Harris corners sit
on integer pixels, and the corners found in two images of the same point need not be the same
pixel. :func:`refine_subpixel` therefore re-centres every match by NCC of the first image's
patch against the second image, hill-climbing on 3 x 3 integer offsets (at most ``search``
steps from the matched corner); a 2-D quadratic fitted to the 3 x 3 scores around the maximum
gives the sub-pixel offset. A maximum still moving after ``search`` steps is dropped.

ORB and SIFT (beyond the paper, for large rotation and scale): OpenCV's detectors and
descriptors; ORB matched by Hamming distance with a mutual-best check, SIFT by L2 with Lowe's
ratio test (0.8) and a mutual-best check.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.lib.stride_tricks import sliding_window_view


def patch_offsets(half: int, width: int) -> np.ndarray:
    dy, dx = np.mgrid[-half : half + 1, -half : half + 1]
    return (dy * width + dx).reshape(-1)


def gather(img: np.ndarray, pts: np.ndarray, half: int) -> np.ndarray:
    """Raw patches (N, (2h+1)^2) float32 around integer points (x, y) (they must be inside)."""
    h, w = img.shape[:2]
    flat = img.reshape(-1)
    p = np.asarray(pts).reshape(-1, 2)
    xi = np.rint(p[:, 0]).astype(np.int64)
    yi = np.rint(p[:, 1]).astype(np.int64)
    idx = (yi * w + xi)[:, None] + patch_offsets(half, w)[None, :]
    return flat[idx].astype(np.float32)


def normalize(P: np.ndarray, min_std: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """Zero-mean unit-norm rows, and which rows are textured enough (std >= ``min_std`` grey levels).

    2 grey levels by measurement: on the eight whole approaches the tracking settings were chosen
    on (docs/runway.md), a floor of 6 / 8 / 12 grey levels gave 88 / 89 / 81 % of the frames within
    3 px against 92 % (2026-12-24); on the benchmark's four approaches and two of another terrain 8
    looked better (88 against 83 %), within what single approaches move by, so it stays 2."""
    P = P - P.mean(-1, keepdims=True)
    n = np.sqrt((P * P).sum(-1, keepdims=True))
    ok = (n[..., 0] / np.sqrt(P.shape[-1])) >= min_std
    return P / np.maximum(n, 1e-6), ok


def inside(pts: np.ndarray, w: int, h: int, margin: int) -> np.ndarray:
    p = np.asarray(pts).reshape(-1, 2)
    return (p[:, 0] >= margin) & (p[:, 1] >= margin) & (p[:, 0] <= w - 1 - margin) & (p[:, 1] <= h - 1 - margin)


def sample_patches(src: np.ndarray, centres: np.ndarray, Hi: np.ndarray, half: int) -> np.ndarray:
    """Patches of ``src`` *pre-warped*: the patch around integer point q of the target image is
    src sampled (bilinear) at Hi (q + offset) for every offset - what warping all of ``src`` by
    Hi^-1 and cutting the patch out would give, at a fraction of the cost. (N, P) float32."""
    n = len(centres)
    k = 2 * half + 1
    if n == 0:
        return np.zeros((0, k * k), np.float32)
    dy, dx = np.mgrid[-half : half + 1, -half : half + 1]
    q = np.asarray(centres, np.float64)
    grid = np.empty((n, k * k, 2), np.float64)
    grid[:, :, 0] = q[:, 0:1] + dx.reshape(1, -1)
    grid[:, :, 1] = q[:, 1:2] + dy.reshape(1, -1)
    m = cv2.perspectiveTransform(grid, np.asarray(Hi, np.float64)).astype(np.float32)
    out = cv2.remap(src, m, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return out.astype(np.float32).reshape(n, k * k)


def candidate_pairs(pa: np.ndarray, pb: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """All index pairs (i, j) with |pa_i - pb_j| <= radius, by hashing pb into a grid of cells
    of side 2 radius: the disc around pa_i lies in the 2 x 2 cells nearest to it."""
    cell = max(2.0 * float(radius), 1.0)
    pa = np.asarray(pa, np.float64)
    pb = np.asarray(pb, np.float64)
    if len(pa) == 0 or len(pb) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    ka = np.floor(pa / cell - 0.5).astype(np.int64)  # the lower of the two nearest cells
    kb = np.floor(pb / cell).astype(np.int64)
    lo = np.minimum(ka.min(0), kb.min(0)) - 1
    ka -= lo
    kb -= lo
    stride = int(max(ka[:, 0].max() + 1, kb[:, 0].max())) + 2
    keyb = kb[:, 1] * stride + kb[:, 0]
    order = np.argsort(keyb, kind="stable")
    sk = keyb[order]
    base = ka[:, 1] * stride + ka[:, 0]
    I, J = [], []
    for off in (0, 1, stride, stride + 1):
        key = base + off
        start = np.searchsorted(sk, key, "left")
        end = np.searchsorted(sk, key, "right")
        cnt = end - start
        tot = int(cnt.sum())
        if tot == 0:
            continue
        I.append(np.repeat(np.arange(len(pa)), cnt))
        pos = np.arange(tot) - np.repeat(np.cumsum(cnt) - cnt, cnt) + np.repeat(start, cnt)
        J.append(order[pos])
    if not I:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    ia, ib = np.concatenate(I), np.concatenate(J)
    d2 = ((pa[ia] - pb[ib]) ** 2).sum(1)
    keep = d2 <= float(radius) ** 2
    return ia[keep], ib[keep]


def _group_best(keys: np.ndarray, score: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Per key in [0, n): the index (into the pair list) of the highest score and the second
    highest score (-inf when alone); -1 where a key has no pair."""
    best = np.full(n, -1, np.int64)
    second = np.full(n, -np.inf)
    if len(keys) == 0:
        return best, second
    o = np.argsort(keys, kind="stable")
    k = keys[o]
    sc = score[o].astype(np.float64)
    starts = np.flatnonzero(np.r_[True, k[1:] != k[:-1]])
    gid = np.cumsum(np.r_[False, k[1:] != k[:-1]])
    gmax = np.maximum.reduceat(sc, starts)
    is_max = sc == gmax[gid]
    # the first maximum of each group
    pos = np.flatnonzero(is_max)
    firsts = pos[np.r_[True, gid[pos][1:] != gid[pos][:-1]]]
    best[k[firsts]] = o[firsts]
    sc2 = sc.copy()
    sc2[firsts] = -np.inf
    second[k[starts]] = np.maximum.reduceat(sc2, starts)
    return best, second


def mutual_best(S: np.ndarray, higher_better: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j) where j is i's best and i is j's best in the score matrix S."""
    if S.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    if higher_better:
        bj = np.argmax(S, 1)
        bi = np.argmax(S, 0)
    else:
        bj = np.argmin(S, 1)
        bi = np.argmin(S, 0)
    i = np.arange(S.shape[0])
    m = bi[bj] == i
    return i[m], bj[m]


def match_patches(
    pa: np.ndarray,
    Pa: np.ndarray,
    pb: np.ndarray,
    Pb: np.ndarray,
    *,
    radius: float,
    method: str = "ncc",
    min_score: float = 0.7,
    max_ssd: float = 400.0,
    ratio: float = 1.0,
    image_area: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mutual-best matches between patch sets (raw patches Pa at points pa, Pb at pb).

    Small radii use the grid of :func:`candidate_pairs` and score only the pairs within reach;
    large ones score the dense N1 x N2 matrix (one matrix product). Same result either way.
    Returns (ia, ib, score): NCC in [-1, 1] or SSD in grey levels^2 per pixel."""
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.float32))
    if len(pa) == 0 or len(pb) == 0:
        return empty
    ssd = method == "ssd"
    if ssd:
        A, B = Pa, Pb
        oka = np.ones(len(A), bool)
        okb = np.ones(len(B), bool)
    else:
        A, oka = normalize(Pa)
        B, okb = normalize(Pb)
    P = A.shape[1]
    area = image_area or float(np.ptp(np.vstack((pa, pb)), 0).prod() + 1.0)
    sparse = np.pi * float(radius) ** 2 < 0.1 * area
    if sparse:
        ia, ib = candidate_pairs(pa, pb, radius)
        v = oka[ia] & okb[ib]
        ia, ib = ia[v], ib[v]
        if ssd:
            d = A[ia] - B[ib]
            sc = -np.einsum("ij,ij->i", d, d) / P  # higher = better
        else:
            sc = np.einsum("ij,ij->i", A[ia], B[ib])
        ba, second = _group_best(ia, sc, len(pa))
        bb, _ = _group_best(ib, sc, len(pb))
        cand = ba[ba >= 0]
        mutual = bb[ib[cand]] == cand
        cand = cand[mutual]
        mi, mj, ms = ia[cand], ib[cand], sc[cand]
        sec = second[mi]
    else:
        a64, b64 = np.asarray(pa, np.float64), np.asarray(pb, np.float64)
        d2 = (a64 * a64).sum(1)[:, None] + (b64 * b64).sum(1)[None, :] - 2.0 * (a64 @ b64.T)
        far = d2 > float(radius) ** 2
        if ssd:
            na = (A * A).sum(1)
            nb = (B * B).sum(1)
            S = -(na[:, None] + nb[None, :] - 2.0 * (A @ B.T)) / P
            S[far] = -np.inf
        else:
            S = A @ B.T
            S[far] = -2.0
            S[~oka, :] = -2.0
            S[:, ~okb] = -2.0
        mi, mj = mutual_best(S, higher_better=True)
        ms = S[mi, mj]
        valid = ms > (-np.inf if ssd else -2.0)
        mi, mj, ms = mi[valid], mj[valid], ms[valid]
        row = S[mi]
        row[np.arange(len(mi)), mj] = -np.inf
        sec = row.max(1) if row.shape[1] > 1 else np.full(len(mi), -np.inf)
    if ssd:
        keep = -ms <= max_ssd
        return mi[keep], mj[keep], (-ms[keep]).astype(np.float32)
    keep = ms >= min_score
    if ratio < 1.0:
        # distinctiveness: the patch distance sqrt(2 - 2 NCC) of the best candidate must be
        # below ``ratio`` times that of the second best (Lowe's test on unit vectors)
        d1 = np.sqrt(np.maximum(0.0, 2.0 - 2.0 * ms))
        d2s = np.sqrt(np.maximum(0.0, 2.0 - 2.0 * np.maximum(sec, -1.0)))
        keep &= d1 < ratio * d2s
    return mi[keep], mj[keep], ms[keep].astype(np.float32)


_QY, _QX = np.mgrid[-1:2, -1:2]
_QX, _QY = _QX.reshape(-1).astype(np.float64), _QY.reshape(-1).astype(np.float64)
_QUAD_PINV = np.linalg.pinv(np.column_stack((np.ones(9), _QX, _QY, _QX * _QX, _QX * _QY, _QY * _QY)))


def _ncc3x3(A3: np.ndarray, img_b: np.ndarray, centres: np.ndarray, half: int) -> np.ndarray:
    """NCC of unit-norm zero-mean templates A3 (N, k, k) at the 3 x 3 integer offsets around
    integer ``centres`` (N, 2) of ``img_b``: (N, 3, 3) indexed [dy + 1, dx + 1]."""
    k = 2 * half + 1
    n = len(A3)
    Wn = gather(img_b, centres, half + 1).reshape(n, k + 2, k + 2)
    V = sliding_window_view(Wn, (k, k), axis=(1, 2)).reshape(n, 9, k * k)  # (N, 9, P) copy
    num = np.matmul(V, A3.reshape(n, k * k, 1))[..., 0]
    s1 = V.sum(2)
    s2 = np.einsum("nij,nij->ni", V, V)
    var = np.maximum(s2 - s1 * s1 / float(k * k), 1e-6)
    return (num / np.sqrt(var)).reshape(n, 3, 3)


def refine_subpixel(
    Pa: np.ndarray, img_b: np.ndarray, pb: np.ndarray, *, half: int, search: int = 2
) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel positions in ``img_b`` of the raw template patches ``Pa`` (N, P), searched
    around integer points ``pb`` (see the module docstring).

    The NCC maximum is found by hill climbing on 3 x 3 neighbourhoods (at most ``search`` moves
    away from ``pb``), then a 2-D quadratic fitted to the 3 x 3 scores around it gives the
    sub-pixel offset. Returns (refined pb (N, 2) float64, valid mask); a maximum that is still
    moving after ``search`` steps, or too close to the border, is invalid."""
    n = len(Pa)
    if n == 0:
        return np.zeros((0, 2)), np.zeros(0, bool)
    h, w = img_b.shape[:2]
    s = int(search)
    k = 2 * half + 1
    ok = inside(pb, w, h, half + s + 2)
    A, oka = normalize(np.asarray(Pa, np.float32))
    ok &= oka
    A3 = A.reshape(-1, k, k)
    cur = np.rint(np.asarray(pb, np.float64)).astype(np.int64)
    cur[~ok] = [half + s + 2, half + s + 2]  # any in-range point; masked below
    sc = np.zeros((n, 3, 3), np.float32)
    active = np.flatnonzero(ok)
    settled = np.zeros(n, bool)
    for _ in range(s + 1):
        if len(active) == 0:
            break
        sa = _ncc3x3(A3[active], img_b, cur[active], half)
        sc[active] = sa
        best = np.argmax(sa.reshape(len(active), -1), 1)
        by, bx = np.divmod(best, 3)
        centre = (by == 1) & (bx == 1)
        settled[active[centre]] = True
        move = active[~centre]
        cur[move, 0] += bx[~centre] - 1
        cur[move, 1] += by[~centre] - 1
        active = move
    ok &= settled
    # a 2-D quadratic c + bx x + by y + axx x^2 + axy x y + ayy y^2 fitted to the 3 x 3 scores
    # (least squares), its stationary point is the sub-pixel maximum (separate 1-D parabolas
    # in x and y are biased when the peak is elongated along a diagonal)
    coef = sc.reshape(n, 9).astype(np.float64) @ _QUAD_PINV.T  # (N, 6)
    bx, by, axx, axy, ayy = coef[:, 1], coef[:, 2], coef[:, 3], coef[:, 4], coef[:, 5]
    det = 4.0 * axx * ayy - axy * axy
    good = (det > 1e-12) & (axx < 0) & (ayy < 0)  # a maximum
    safe = np.where(good, det, 1.0)
    dx = np.where(good, (-2.0 * ayy * bx + axy * by) / safe, 0.0)
    dy = np.where(good, (axy * bx - 2.0 * axx * by) / safe, 0.0)
    out = np.column_stack((cur[:, 0] + np.clip(dx, -0.75, 0.75), cur[:, 1] + np.clip(dy, -0.75, 0.75))).astype(
        np.float64
    )
    return out, ok


# -- feature matchers beyond the paper ------------------------------------------------------------
_ORB_CACHE: dict[int, cv2.ORB] = {}


def orb_features(gray: np.ndarray, n: int, mask: np.ndarray | None = None):
    orb = _ORB_CACHE.get(n)
    if orb is None:
        orb = _ORB_CACHE[n] = cv2.ORB_create(nfeatures=int(n), scaleFactor=1.2, nlevels=8, fastThreshold=10)
    kp, des = orb.detectAndCompute(gray, mask)
    pts = np.float32([k.pt for k in kp]).reshape(-1, 2)
    return pts, des


def sift_features(gray: np.ndarray, n: int, mask: np.ndarray | None = None):
    sift = cv2.SIFT_create(nfeatures=int(n))
    kp, des = sift.detectAndCompute(gray, mask)
    pts = np.float32([k.pt for k in kp]).reshape(-1, 2)
    return pts, des


def match_descriptors(da, db, kind: str, ratio: float = 0.8) -> tuple[np.ndarray, np.ndarray]:
    """Mutual-best descriptor matches (with Lowe's ratio test for SIFT): (ia, ib)."""
    if da is None or db is None or len(da) < 2 or len(db) < 2:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    if kind == "orb":
        m = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True).match(da, db)
        ia = np.array([x.queryIdx for x in m], np.int64)
        ib = np.array([x.trainIdx for x in m], np.int64)
        return ia, ib
    bf = cv2.BFMatcher(cv2.NORM_L2)
    fwd = bf.knnMatch(da, db, k=2)
    bwd = bf.match(db, da)
    back = {x.queryIdx: x.trainIdx for x in bwd}
    ia, ib = [], []
    for pair in fwd:
        if len(pair) < 2:
            continue
        a, b = pair
        if a.distance < ratio * b.distance and back.get(a.trainIdx) == a.queryIdx:
            ia.append(a.queryIdx)
            ib.append(a.trainIdx)
    return np.array(ia, np.int64), np.array(ib, np.int64)
