"""The ground of a runway approach: textures of the airfield and its surroundings, mip-mapped.

Three layers, in runway axes (X along the runway from the threshold centre, Y to the left,
metres): ``terrain_map`` (1.5 m/px: fields with crop rows, hedges, trees, roads, buildings, the
mown strip, taxiway, apron and hangars around the runway, multi-octave noise), ``detail_tile`` (a
periodic fine-detail luminance tile, 0.25 m/px, 256 m period: where it would repeat within a
search radius it is blurred away by the mip-map) and ``runway_texture`` (0.25 m/px, the markings
after ICAO Annex 14, simplified, with coverage as alpha). ``MipTexture`` samples each with
trilinear filtering, so distant ground is neither aliased nor noisier than a real lens would see
it. Every texture is deterministic for its arguments (cached, read-only).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np


class MipTexture:
    """A texture with a Gaussian pyramid, sampled with trilinear filtering.

    Texel (u, v) of level 0 (pixel centres at integers) shows the ground point
    (X0 + u * mpp * ax, Y0 + v * mpp * ay) - see ``uv``; level l halves the resolution (pyrDown,
    pixel k of level l + 1 is centred on pixel 2k of level l)."""

    def __init__(
        self,
        image: np.ndarray,
        mpp: float,
        origin: tuple[float, float],
        *,
        wrap: bool = False,
        x_axis: str = "X",
        min_side: int = 4,
    ):
        self.levels = [image]
        while min(self.levels[-1].shape[:2]) > 2 * min_side:
            self.levels.append(cv2.pyrDown(self.levels[-1]))
        self.mpp = float(mpp)
        self.origin = origin
        self.wrap = wrap
        self.x_axis = x_axis
        self.channels = 1 if image.ndim == 2 else image.shape[2]

    def uv(self, gx: np.ndarray, gy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.x_axis == "X":  # texture x = ground X, texture y = -Y (right of the runway down)
            return (gx - self.origin[0]) / self.mpp, (self.origin[1] - gy) / self.mpp
        return (self.origin[1] - gy) / self.mpp, (gx - self.origin[0]) / self.mpp

    def sample(self, gx: np.ndarray, gy: np.ndarray, footprint_m: np.ndarray) -> np.ndarray:
        u, v = self.uv(gx, gy)
        lod = np.log2(np.maximum(footprint_m / self.mpp, 1.0))
        lod = np.clip(lod, 0.0, len(self.levels) - 1.0)
        l0 = np.floor(lod).astype(np.int32)
        fr = (lod - l0).astype(np.float32)
        out = np.zeros((len(u), self.channels), np.float32)
        border = cv2.BORDER_WRAP if self.wrap else cv2.BORDER_REFLECT
        for lev, img in enumerate(self.levels):
            sel0 = l0 == lev
            sel1 = (l0 + 1 == lev) & (fr > 0)
            idx = np.flatnonzero(sel0 | sel1)
            if len(idx) == 0:
                continue
            s = 0.5**lev
            mu, mv = u[idx] * s, v[idx] * s
            if self.wrap:
                mu = np.mod(mu, img.shape[1])
                mv = np.mod(mv, img.shape[0])
            else:
                mu = np.clip(mu, -4.0, img.shape[1] + 3.0)
                mv = np.clip(mv, -4.0, img.shape[0] + 3.0)
            n = len(idx)
            cols = 4096
            rows = -(-n // cols)
            m = np.zeros((rows * cols, 2), np.float32)  # remap needs < 32767 rows and columns
            m[:n, 0], m[:n, 1] = mu, mv
            val = cv2.remap(img, m.reshape(rows, cols, 2), None, cv2.INTER_LINEAR, borderMode=border)
            val = val.reshape(rows * cols, self.channels)[:n].astype(np.float32)
            wgt = np.where(sel0[idx], 1.0 - fr[idx], fr[idx]).astype(np.float32)
            out[idx] += wgt[:, None] * val
        return out


def _noise(
    rng: np.random.Generator, w: int, h: int, coarse_px: float, fine_px: float = 2.0, persistence: float = 0.7
) -> np.ndarray:
    """Multi-octave value noise (h, w) float32, zero mean, unit std."""
    acc = np.zeros((h, w), np.float32)
    cell, amp = coarse_px, 1.0
    while cell >= fine_px:
        g = rng.standard_normal((max(2, int(h / cell) + 2), max(2, int(w / cell) + 2))).astype(np.float32)
        acc += amp * cv2.resize(g, (w, h), interpolation=cv2.INTER_CUBIC)
        cell /= 2.0
        amp *= persistence
    acc -= acc.mean()
    acc /= max(float(acc.std()), 1e-6)
    return acc


@dataclass(frozen=True)
class TerrainStyle:
    """What the ground around the airfield looks like (colours BGR): the fields' palette and how
    much of the rest (hedges, crop rows, trees, buildings) there is."""

    fields: tuple  # field colours
    base: tuple = (60, 110, 80)  # between the fields
    hedge: tuple = (30, 62, 38)
    hedge_p: float = 0.35  # share of fields with a hedge along one edge
    rows_p: float = 0.5  # share of fields with crop rows
    rows_amp: tuple = (0.06, 0.16)  # their contrast
    tree: tuple = (34, 70, 42)
    trees_per_m2: float = 1 / 900.0
    buildings_per_m2: float = 1 / 20000.0
    road: tuple = (92, 94, 96)
    strip: tuple = (70, 132, 104)  # the mown strip around the runway
    noise: float = 0.10  # multi-octave brightness variation


#: the terrains the approach generator draws (``ApproachSpec.terrain``): farmland in summer (the
#: default), arid scrub (sand and bare soil, sparse bushes, few fields with rows: little texture
#: away from the airfield) and snow (white fields with furrows of low contrast, dark woods, cleared
#: roads and a cleared runway)
TERRAINS: dict[str, TerrainStyle] = {
    "farmland": TerrainStyle(
        (
            (62, 128, 96),
            (48, 104, 70),
            (74, 140, 122),
            (112, 168, 186),
            (84, 120, 150),
            (60, 82, 104),
            (112, 160, 166),
            (70, 116, 84),
            (96, 134, 140),
            (56, 96, 64),
        )
    ),
    "arid": TerrainStyle(
        ((118, 160, 190), (104, 146, 178), (92, 128, 160), (132, 172, 200), (84, 112, 140), (110, 150, 170)),
        base=(110, 150, 180),
        hedge=(60, 86, 96),
        hedge_p=0.06,
        rows_p=0.15,
        rows_amp=(0.03, 0.08),
        tree=(56, 84, 90),
        trees_per_m2=1 / 6000.0,
        buildings_per_m2=1 / 40000.0,
        road=(80, 84, 88),
        strip=(112, 150, 176),
        noise=0.08,
    ),
    "snow": TerrainStyle(
        ((232, 232, 236), (222, 226, 230), (214, 218, 224), (240, 240, 242), (206, 212, 220), (226, 228, 232)),
        base=(228, 230, 234),
        hedge=(40, 52, 46),
        hedge_p=0.3,
        rows_p=0.35,
        rows_amp=(0.02, 0.05),
        tree=(36, 48, 40),
        trees_per_m2=1 / 1200.0,
        buildings_per_m2=1 / 20000.0,
        road=(88, 90, 94),
        strip=(236, 236, 240),
        noise=0.04,
    ),
}


@functools.lru_cache(maxsize=2)
def terrain_map(
    x0: float,
    x1: float,
    y0: float,
    y1: float,
    mpp: float,
    seed: int,
    runway_length: float,
    runway_width: float,
    style: str = "farmland",
) -> np.ndarray:
    """The terrain (BGR uint8): texture x = ground X from x0, texture y = -Y from y1 (so the
    image is the ground seen from above with the runway heading to the right), in one of
    :data:`TERRAINS`. The fields, roads and the airfield depend on the seed only; the style
    changes their colours and how much clutter (hedges, rows, trees, buildings) lies among them."""
    st = TERRAINS[style]
    palette = np.array(st.fields, np.float32)
    rng = np.random.default_rng([seed, 0x7E1])
    W, H = int(math.ceil((x1 - x0) / mpp)) + 1, int(math.ceil((y1 - y0) / mpp)) + 1
    img = np.empty((H, W, 3), np.uint8)
    img[:] = st.base
    labels = np.zeros((H, W), np.int32)

    def px(pts):  # ground metres (X, Y) -> texture pixels, fixed point 4 bits
        p = np.column_stack(((pts[:, 0] - x0) / mpp, (y1 - pts[:, 1]) / mpp))
        return np.round(p * 16).astype(np.int32)

    # fields: jittered grid of quads 60-140 m
    sp = 90.0
    nx, ny = int((x1 - x0) / sp) + 3, int((y1 - y0) / sp) + 3
    gx = x0 - sp + np.arange(nx)[None, :] * sp + rng.uniform(-0.3, 0.3, (ny, nx)) * sp
    gy = y0 - sp + np.arange(ny)[:, None] * sp + rng.uniform(-0.3, 0.3, (ny, nx)) * sp
    n_lab = 1
    stripe = [(0.0, 1.0, 0.0)]
    for j in range(ny - 1):
        for i in range(nx - 1):
            q = np.array(
                [
                    (gx[j, i], gy[j, i]),
                    (gx[j, i + 1], gy[j, i + 1]),
                    (gx[j + 1, i + 1], gy[j + 1, i + 1]),
                    (gx[j + 1, i], gy[j + 1, i]),
                ]
            )
            col = palette[rng.integers(len(palette))] * rng.uniform(0.85, 1.15) + rng.normal(0, 6, 3)
            p = px(q)
            cv2.fillPoly(img, [p], tuple(float(c) for c in np.clip(col, 0, 255)), cv2.LINE_AA, 4)
            cv2.fillPoly(labels, [p], n_lab, cv2.LINE_8, 4)
            if rng.random() < st.rows_p:
                stripe.append((rng.uniform(0, math.pi), rng.uniform(4.0, 9.0), rng.uniform(*st.rows_amp)))
            else:
                stripe.append((0.0, 1.0, 0.0))
            n_lab += 1
            # hedge along one edge
            if rng.random() < st.hedge_p:
                e = rng.integers(4)
                a, b = px(q[[e]])[0], px(q[[(e + 1) % 4]])[0]
                cv2.line(
                    img,
                    tuple(map(int, a)),
                    tuple(map(int, b)),
                    st.hedge,
                    max(1, int(round(3.0 / mpp))),
                    cv2.LINE_AA,
                    4,
                )
    # crop rows (period in metres) modulating the field colour
    ang = np.array([s[0] for s in stripe], np.float32)
    per = np.array([s[1] for s in stripe], np.float32)
    amp = np.array([s[2] for s in stripe], np.float32)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    a_l = ang[labels]
    phase = (xx * np.cos(a_l) + yy * np.sin(a_l)) * (2 * math.pi * mpp) / per[labels]
    gain = 1.0 + amp[labels] * np.sin(phase)
    del xx, yy, phase, a_l
    # roads (straight, 6-8 m) and a few buildings and trees
    for _ in range(4):
        c = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
        t = rng.uniform(0, math.pi)
        d = np.array([math.cos(t), math.sin(t)]) * 1e4
        a, b = px(np.array([c - d]))[0], px(np.array([c + d]))[0]
        cv2.line(img, tuple(map(int, a)), tuple(map(int, b)), st.road, max(1, int(round(7.0 / mpp))), cv2.LINE_AA, 4)
    n_tree = int((x1 - x0) * (y1 - y0) * st.trees_per_m2)
    for _ in range(n_tree):
        c = np.array([[rng.uniform(x0, x1), rng.uniform(y0, y1)]])
        r = rng.uniform(2.0, 6.0) / mpp
        cv2.circle(
            img,
            tuple(map(int, px(c)[0])),
            max(16, int(r * 16)),
            (st.tree[0] + rng.normal(0, 5), st.tree[1] + rng.normal(0, 8), st.tree[2]),
            -1,
            cv2.LINE_AA,
            4,
        )
    n_bld = int((x1 - x0) * (y1 - y0) * st.buildings_per_m2)
    for _ in range(n_bld):
        c = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
        a, b, t = rng.uniform(8, 30), rng.uniform(6, 20), rng.uniform(0, math.pi)
        u, v = np.array([math.cos(t), math.sin(t)]), np.array([-math.sin(t), math.cos(t)])
        q = np.array([c + sa * a / 2 * u + sb * b / 2 * v for sa, sb in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
        roof = np.array(rng.choice([(60, 70, 150), (126, 120, 120), (150, 160, 170), (50, 60, 92)]), float)
        cv2.fillPoly(img, [px(q)], tuple(float(x) for x in roof), cv2.LINE_AA, 4)
    # the airfield: mown grass around the runway, a taxiway and an apron
    L, w = runway_length, runway_width / 2.0
    strip = np.array([[-120, w + 140], [L + 120, w + 140], [L + 120, -w - 140], [-120, -w - 140]], float)
    cv2.fillPoly(img, [px(strip)], st.strip, cv2.LINE_AA, 4)
    cv2.fillPoly(labels, [px(strip)], 0, cv2.LINE_8, 4)
    taxi = np.array([[60, w + 100], [L - 60, w + 100], [L - 60, w + 82], [60, w + 82]], float)
    cv2.fillPoly(img, [px(taxi)], (96, 98, 100), cv2.LINE_AA, 4)
    for xs in np.linspace(150, L - 150, 5):
        link = np.array([[xs - 11, w + 90], [xs + 11, w + 90], [xs + 11, w], [xs - 11, w]], float)
        cv2.fillPoly(img, [px(link)], (96, 98, 100), cv2.LINE_AA, 4)
    apron = np.array([[L * 0.35, w + 260], [L * 0.6, w + 260], [L * 0.6, w + 110], [L * 0.35, w + 110]], float)
    cv2.fillPoly(img, [px(apron)], (120, 122, 124), cv2.LINE_AA, 4)
    for k in range(6):
        xb = L * 0.37 + k * L * 0.037
        hb = np.array([[xb, w + 330], [xb + L * 0.03, w + 330], [xb + L * 0.03, w + 275], [xb, w + 275]], float)
        cv2.fillPoly(img, [px(hb)], (150, 150, 156), cv2.LINE_AA, 4)
    gain[labels == 0] = 1.0
    noise = _noise(rng, W, H, coarse_px=60.0 / mpp, fine_px=2.0)
    gain *= 1.0 + st.noise * noise
    out = np.clip(img.astype(np.float32) * gain[..., None], 0, 255).astype(np.uint8)
    out.setflags(write=False)
    return out


@functools.lru_cache(maxsize=2)
def detail_tile(seed: int, size: int = 1024, mpp: float = 0.25) -> np.ndarray:
    """A periodic luminance tile (uint8 around 128): grass tufts, stones, bare patches."""
    rng = np.random.default_rng([seed, 0xD7])
    # periodic noise: sum of random Fourier modes
    f = np.fft.fftfreq(size)[:, None] ** 2 + np.fft.fftfreq(size)[None, :] ** 2
    spec = (rng.standard_normal((size, size)) + 1j * rng.standard_normal((size, size))) / np.maximum(f, 1e-6) ** 0.75
    spec[0, 0] = 0
    spec[f > 0.12] = 0
    n = np.real(np.fft.ifft2(spec)).astype(np.float32)
    n = (n - n.mean()) / max(float(n.std()), 1e-6)
    img = 128.0 + 22.0 * n
    img = np.clip(img, 0, 255).astype(np.uint8)
    for _ in range(int(size * size / 60)):
        c = (int(rng.integers(size) * 16), int(rng.integers(size) * 16))
        r = int(rng.uniform(0.2, 0.9) / mpp * 16)
        v = float(128.0 + rng.choice([-1.0, 1.0]) * rng.uniform(12.0, 34.0))
        cv2.circle(img, c, max(16, r), v, -1, cv2.LINE_AA, 4)
    img = cv2.GaussianBlur(img, (0, 0), 0.7)
    img.setflags(write=False)
    return img


@functools.lru_cache(maxsize=2)
def runway_texture(length: float, width: float, aim: float, mpp: float = 0.25, margin: float = 8.0) -> np.ndarray:
    """The runway surface (BGRA uint8; alpha = coverage). Texture x = ground X from -margin,
    texture y = -Y from width/2 + margin. Markings after ICAO Annex 14 (simplified)."""
    L, w = length, width / 2.0
    W, H = int(math.ceil((L + 2 * margin) / mpp)) + 1, int(math.ceil((2 * w + 2 * margin) / mpp)) + 1
    rng = np.random.default_rng(0x4A7)
    img = np.zeros((H, W, 4), np.uint8)

    def px(pts):
        p = np.column_stack(((pts[:, 0] + margin) / mpp, (w + margin - pts[:, 1]) / mpp))
        return np.round(p * 16).astype(np.int32)

    def rect(xa, xb, ya, yb, col):
        q = np.array([[xa, ya], [xb, ya], [xb, yb], [xa, yb]], float)
        cv2.fillPoly(img, [px(q)], col, cv2.LINE_AA, 4)

    rect(0, L, -w, w, (84, 86, 88, 255))
    white = (226, 230, 232, 255)
    # side stripes
    rect(0, L, w - 1.4, w - 0.5, white)
    rect(0, L, -w + 0.5, -w + 1.4, white)
    # threshold bars (both ends): 30 m long, 1.8 m wide, 1.8 m apart
    nb = int((2 * w - 6) // 3.6)
    ys = (np.arange(nb) - (nb - 1) / 2.0) * 3.6
    for x_start in (6.0, L - 36.0):
        for yc in ys:
            if abs(yc) < 1.6:
                continue
            rect(x_start, x_start + 30, yc - 0.9, yc + 0.9, white)
    # centreline dashes: 30 m stripe, 20 m gap, 0.9 m wide
    for xs in np.arange(60.0, L - 60.0, 50.0):
        rect(xs, xs + 30, -0.45, 0.45, white)
    # aiming point: two 50 x 8 m blocks, inner edges 9 m from the centreline
    for sgn in (1, -1):
        rect(aim, aim + 50, sgn * 9.0, sgn * 17.0, white)
    # touchdown zone bars: pairs of 22.5 x 1.8 m bars every 150 m
    for k, xs in enumerate(np.arange(150.0, 900.0, 150.0)):
        if abs(xs - aim) < 60:
            continue
        nbar = 3 if k < 2 else (2 if k < 4 else 1)
        for sgn in (1, -1):
            for b in range(nbar):
                y0 = sgn * (9.0 + b * 3.0)
                rect(xs, xs + 22.5, y0 - 0.9 * sgn, y0 + 0.9 * sgn, white)
    # asphalt texture: noise, joints, tyre marks in the touchdown zone
    n = _noise(rng, W, H, coarse_px=20.0 / mpp, fine_px=1.5)
    g = 1.0 + 0.08 * n
    x = (np.arange(W) * mpp - margin)[None, :]
    tz = np.exp(-(((x - aim - 100.0) / 180.0) ** 2))
    streak = _noise(rng, W, H, coarse_px=6.0 / mpp, fine_px=1.5)
    g *= 1.0 - 0.25 * tz * np.clip(streak, 0, None) / 3.0
    rgb = img[:, :, :3].astype(np.float32) * g[..., None]
    img[:, :, :3] = np.clip(rgb, 0, 255).astype(np.uint8)
    for xs in np.arange(0.0, L, 7.5):  # transverse joints
        q = np.array([[xs, -w], [xs, w]])
        a, b = px(q)
        cv2.line(img, tuple(map(int, a)), tuple(map(int, b)), (70, 72, 74, 255), 1, cv2.LINE_AA, 4)
    img.setflags(write=False)
    return img
