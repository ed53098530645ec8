"""Putative correspondences of seeds/001 §III.B (and §IV.E's SSD), plus ORB and SIFT.

NCC (the paper's method). For every corner X_i of one image and X'_j of the other, the
normalized cross-correlation of the ``patch`` x ``patch`` windows around them,

    NCC = sum (I1 - mean1)(I2 - mean2) / sqrt(sum (I1 - mean1)^2 sum (I2 - mean2)^2),

is computed for *all* pairs at once as one matrix product of zero-mean, unit-norm patch
vectors (N1 x P times P x N2), pairs farther apart than ``radius`` pixels are excluded, and a pair
is kept when each is the other's best (mutual best: the one-to-one correspondence of §III.B(b))
and the NCC is at least ``min_score``. Optionally (``ratio`` < 1, beyond the paper) the best must
also be distinct from the second best in its row: with the patch distance d = sqrt(2 - 2 NCC)
between unit vectors, d_best < ratio * d_second (Lowe's ratio test). SSD (§IV.E) is the same with the sum of squared grey
differences per pixel as the (lower = better) score and ``max_ssd`` as the acceptance bound;
it is *not* invariant to brightness and contrast changes, which is why NCC is the default.

Sub-pixel positions (beyond the paper, needed for sub-pixel homographies): Harris corners sit
on integer pixels, and the corners found in two images of the same point need not be the same
pixel. :func:`refine_subpixel` therefore re-centres every match by NCC of the first image's
patch against the second image at integer offsets within +-``search`` px of the matched corner,
and a parabola through the best score and its neighbours in x and in y gives the sub-pixel
offset. A maximum on the border of the search square is dropped (the match is not stable).

ORB and SIFT (beyond the paper, for large rotation and scale): OpenCV's detectors and
descriptors; ORB matched by Hamming distance with a mutual-best check, SIFT by L2 with Lowe's
ratio test (0.8) and a mutual-best check.
"""
from __future__ import annotations

import cv2
import numpy as np


def patch_offsets(half: int, width: int) -> np.ndarray:
    dy, dx = np.mgrid[-half:half + 1, -half:half + 1]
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
    """Zero-mean unit-norm rows, and which rows are textured enough (std >= ``min_std`` grey levels)."""
    P = P - P.mean(-1, keepdims=True)
    n = np.sqrt((P * P).sum(-1, keepdims=True))
    ok = (n[..., 0] / np.sqrt(P.shape[-1])) >= min_std
    return P / np.maximum(n, 1e-6), ok


def inside(pts: np.ndarray, w: int, h: int, margin: int) -> np.ndarray:
    p = np.asarray(pts).reshape(-1, 2)
    return (p[:, 0] >= margin) & (p[:, 1] >= margin) & (p[:, 0] <= w - 1 - margin) & (p[:, 1] <= h - 1 - margin)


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


def match_patches(pa: np.ndarray, Pa: np.ndarray, pb: np.ndarray, Pb: np.ndarray, *, radius: float,
                  method: str = "ncc", min_score: float = 0.7, max_ssd: float = 400.0,
                  ratio: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mutual-best matches between patch sets (raw patches Pa at points pa, Pb at pb).

    Returns (ia, ib, score): NCC in [-1, 1] or SSD in grey levels^2 per pixel."""
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.float32))
    if len(pa) == 0 or len(pb) == 0:
        return empty
    a64, b64 = np.asarray(pa, np.float64), np.asarray(pb, np.float64)
    d2 = (a64 * a64).sum(1)[:, None] + (b64 * b64).sum(1)[None, :] - 2.0 * (a64 @ b64.T)
    far = d2 > float(radius) ** 2
    if method == "ssd":
        na = (Pa * Pa).sum(1)
        nb = (Pb * Pb).sum(1)
        S = (na[:, None] + nb[None, :] - 2.0 * (Pa @ Pb.T)) / Pa.shape[1]
        S[far] = np.inf
        ia, ib = mutual_best(S, higher_better=False)
        sc = S[ia, ib]
        keep = sc <= max_ssd
    else:
        A, oka = normalize(Pa)
        B, okb = normalize(Pb)
        S = A @ B.T
        S[far] = -2.0
        S[~oka, :] = -2.0
        S[:, ~okb] = -2.0
        ia, ib = mutual_best(S, higher_better=True)
        sc = S[ia, ib]
        keep = sc >= min_score
        if ratio < 1.0 and len(ia) and S.shape[1] > 1:
            # distinctiveness: the patch distance sqrt(2 - 2 NCC) of the best candidate must be
            # below ``ratio`` times that of the second best (Lowe's test on unit vectors)
            row = S[ia]
            row[np.arange(len(ia)), ib] = -2.0
            second = row.max(1)
            d1 = np.sqrt(np.maximum(0.0, 2.0 - 2.0 * sc))
            d2 = np.sqrt(np.maximum(0.0, 2.0 - 2.0 * second))
            keep &= d1 < ratio * d2
    return ia[keep], ib[keep], sc[keep].astype(np.float32)


def _ncc3x3(A3: np.ndarray, img_b: np.ndarray, centres: np.ndarray, half: int) -> np.ndarray:
    """NCC of unit-norm zero-mean templates A3 (N, k, k) at the 3 x 3 integer offsets around
    integer ``centres`` (N, 2) of ``img_b``: (N, 3, 3) indexed [dy + 1, dx + 1]."""
    k = 2 * half + 1
    Wn = gather(img_b, centres, half + 1).reshape(-1, k + 2, k + 2)
    W2 = Wn * Wn
    n = len(Wn)
    out = np.empty((n, 3, 3), np.float32)
    P = float(k * k)
    for dy in range(3):
        for dx in range(3):
            win = Wn[:, dy:dy + k, dx:dx + k]
            num = np.einsum("nkl,nkl->n", win, A3)
            s1 = win.sum((1, 2))
            s2 = W2[:, dy:dy + k, dx:dx + k].sum((1, 2))
            out[:, dy, dx] = num / np.sqrt(np.maximum(s2 - s1 * s1 / P, 1e-6))
    return out


def refine_subpixel(img_a: np.ndarray, pa: np.ndarray, img_b: np.ndarray, pb: np.ndarray, *,
                    half: int, search: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel positions in ``img_b`` of the patches of ``img_a`` at integer points ``pa``,
    searched around integer points ``pb`` (see the module docstring).

    The NCC maximum is found by hill climbing on 3 x 3 neighbourhoods (at most ``search`` moves
    away from ``pb``), then a parabola through it and its neighbours in x and in y gives the
    sub-pixel offset. Returns (refined pb (N, 2) float64, valid mask); a maximum that is still
    moving after ``search`` steps, or too close to the border, is invalid."""
    n = len(pa)
    if n == 0:
        return np.zeros((0, 2)), np.zeros(0, bool)
    h, w = img_b.shape[:2]
    s = int(search)
    k = 2 * half + 1
    ok = inside(pb, w, h, half + s + 2)
    A, oka = normalize(gather(img_a, pa, half))
    ok &= oka
    A3 = A.reshape(-1, k, k)
    cur = np.rint(np.asarray(pb, np.float64)).astype(np.int64)
    cur[~ok] = [half + s + 2, half + s + 2]          # any in-range point; masked below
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
    c0 = sc[:, 1, 1]

    def vertex(m1, p1):
        den = m1 - 2.0 * c0 + p1
        safe = np.where(den < -1e-9, den, -1.0)
        return np.where(den < -1e-9, 0.5 * (m1 - p1) / safe, 0.0)

    dx = vertex(sc[:, 1, 0], sc[:, 1, 2])
    dy = vertex(sc[:, 0, 1], sc[:, 2, 1])
    out = np.column_stack((cur[:, 0] + np.clip(dx, -0.5, 0.5), cur[:, 1] + np.clip(dy, -0.5, 0.5))).astype(np.float64)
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
