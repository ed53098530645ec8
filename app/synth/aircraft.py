"""Procedural aircraft pasted into real frames: fixed-wing aeroplanes and helicopters (*not*
UAVs), and quadcopters (UAVs), seen from any side at a distance.

They teach the patch verifier (uavtune.train.verifier) what an aircraft of a few to a hundred
pixels looks like from many more airframes, colours and views than the handful of aircraft the
labelled clips hold. Drawn like the neighbour quadcopters of uavtune.synth.airframe (box parts
in a body frame, faces shaded by a fixed light, supersampled), but seen orthographically: an
aircraft far enough away to be mistaken for a near drone shows no perspective.

The quadcopters (the airframes of uavtune.synth.airframe, any colour; the verifier's training
pastes them with ``--drones-every``) go through the very same drawing, blur, noise and pasting:
were only the negatives pasted, "drawn and pasted" could itself come to mean "not a UAV", and a
real drone that happens to look as smooth (a far one, a few pixels against the sky) be taken for
an aircraft. With both, what tells them apart is the shape.

Body axes as in uavtune.synth.airframe: X forward, Y left, Z up; lengths in units of the
aircraft's length.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from uavtune.synth.airframe import _BOX_FACES, _PALETTE, Airframe, Part, _box, _circle, attitude, rot_x

SS = 4  # supersampling
#: the generated aircraft's longest side, px: from what a patch can hardly tell from a drone to
#: about the largest the labelled clips show
SIZES_PX = (6.0, 120.0)

#: aircraft colours (BGR): mostly white and grey liveries, some dark and some bright
_LIVERY = [
    (235, 235, 235),
    (215, 215, 210),
    (180, 180, 185),
    (120, 120, 125),
    (45, 45, 50),
    (40, 40, 190),
    (30, 160, 230),
    (150, 80, 30),
    (60, 110, 60),
]
#: how often each livery is drawn: white and light grey most
_LIVERY_P = np.array([4, 3, 2, 1, 1, 0.5, 0.5, 0.5, 0.5]) / 13.0
_LIGHT = np.array([0.2, -0.6, -0.77])  # camera axes (x right, y down, z ahead): light from above
_LIGHT = _LIGHT / np.linalg.norm(_LIGHT)


def livery(rng: np.random.Generator) -> tuple:
    return _LIVERY[int(rng.choice(len(_LIVERY), p=_LIVERY_P))]


def aeroplane(rng: np.random.Generator) -> list[Part]:
    """A fixed-wing aeroplane of length 1: fuselage, wings, tailplane and fin (high or low wing,
    straight or swept)."""
    body = livery(rng)
    trim = body if rng.random() < 0.6 else livery(rng)
    span = float(rng.uniform(0.8, 1.4))
    chord = float(rng.uniform(0.08, 0.16))
    r = float(rng.uniform(0.04, 0.07))  # fuselage half-width
    z_wing = r * (0.7 if rng.random() < 0.5 else -0.7)
    sweep = math.radians(float(rng.uniform(0, 30)))
    x_wing = float(rng.uniform(-0.05, 0.15))
    P = [Part("box", _box((0, 0, 0), (0.5, r, r)), body)]
    for sy in (-1, 1):  # each wing a box rotated by the sweep
        R = np.array(
            [[math.cos(sweep), -sy * math.sin(sweep), 0], [sy * math.sin(sweep), math.cos(sweep), 0], [0, 0, 1]]
        )
        c = np.array([x_wing, 0, z_wing]) + R @ np.array([0, sy * span / 4, 0])
        P.append(Part("box", _box(c, (chord / 2, span / 4, 0.008)), trim, 1.0))
        P.append(Part("box", _box((-0.44, sy * span * 0.09, 0.01), (chord / 3, span * 0.09, 0.006)), trim))
    P.append(Part("box", _box((-0.43, 0, r + 0.08), (chord / 2.5, 0.006, 0.08)), trim))
    return P


def helicopter(rng: np.random.Generator) -> list[Part]:
    """A helicopter of length 1 (rotor tips included): cabin, tail boom and fin, skids, a
    translucent main rotor disc and tail rotor."""
    body = livery(rng)
    trim = body if rng.random() < 0.5 else livery(rng)
    cab = (float(rng.uniform(0.14, 0.2)), float(rng.uniform(0.06, 0.09)), float(rng.uniform(0.08, 0.11)))
    rotor = float(rng.uniform(0.4, 0.5))
    dark = rng.random() < 0.7
    disc = (35, 35, 38) if dark else (190, 190, 195)
    P = [
        Part("box", _box((0.12, 0, 0), cab), body),
        Part("box", _box((-0.22, 0, 0.03), (0.22, 0.018, 0.022)), trim),
        Part("box", _box((-0.43, 0, 0.08), (0.03, 0.006, 0.07)), trim),
        Part("box", _box((0.1, 0, cab[2] + 0.03), (0.015, 0.015, 0.03)), (50, 50, 55)),
        Part("hull", _circle((0.1, 0, cab[2] + 0.06), rotor, 40), disc, float(rng.uniform(0.06, 0.25))),
    ]
    for sy in (-1, 1):
        P.append(Part("box", _box((0.12, sy * cab[1] * 1.1, -cab[2] - 0.05), (0.16, 0.006, 0.006)), (50, 50, 55)))
    tail = np.array([_circle((0, 0, 0), 0.07, 16)[:, k] for k in (0, 2, 1)]).T + [-0.43, 0.02, 0.1]
    P.append(Part("hull", tail, disc, 0.35))
    return P


def render_aircraft(parts: list[Part], R: np.ndarray, length_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Premultiplied BGR (float) and alpha patches of ``parts`` (body frame, length 1) turned by R
    (camera from body; camera x right, y down, z ahead) and seen orthographically ``length_px``
    pixels per unit of length; the patch has a 2-px margin."""
    pts = [p.points @ R.T for p in parts]
    allp = np.vstack(pts)[:, :2] * length_px
    lo = np.floor(allp.min(0)) - 2
    size = (np.ceil(allp.max(0)) + 2 - lo + 1).astype(int)
    pw, ph = int(size[0]), int(size[1])
    col = np.zeros((ph * SS, pw * SS, 3), np.float32)
    alp = np.zeros((ph * SS, pw * SS), np.float32)

    def to_ss(xy):
        q = (xy * length_px - lo + 0.5) * SS - 0.5
        return np.round(q * 16).astype(np.int32).reshape(-1, 1, 2)

    polys = []
    for part, q in zip(parts, pts, strict=True):
        base = np.asarray(part.colour, np.float32)
        if part.kind == "box":
            cen = q.mean(0)
            for f in _BOX_FACES:
                fq = q[list(f)]
                n = np.cross(fq[1] - fq[0], fq[3] - fq[0])
                nn = np.linalg.norm(n)
                if nn < 1e-12:
                    continue
                n /= nn
                if np.dot(n, fq.mean(0) - cen) < 0:
                    n = -n
                if n[2] >= 0:  # facing away (the camera looks along +z)
                    continue
                shade = 0.45 + 0.55 * max(0.0, float(np.dot(n, -_LIGHT)))
                polys.append((float(fq[:, 2].mean()), to_ss(fq[:, :2]), base * shade, part.alpha))
        else:
            hull = cv2.convexHull((q[:, :2]).astype(np.float32)).reshape(-1, 2)
            polys.append((float(q[:, 2].mean()), to_ss(hull), base, part.alpha))
    polys.sort(key=lambda x: -x[0])  # far first
    for _, pl, c, a in polys:
        m = np.zeros(alp.shape, np.uint8)
        cv2.fillPoly(m, [pl], 255, cv2.LINE_8, 4)
        mk = m > 0
        col[mk] = col[mk] * (1 - a) + c * a
        alp[mk] = alp[mk] * (1 - a) + a
    pre = cv2.resize(col * alp[..., None], (pw, ph), interpolation=cv2.INTER_AREA)
    return pre, cv2.resize(alp, (pw, ph), interpolation=cv2.INTER_AREA)


def random_view(rng: np.random.Generator) -> np.ndarray:
    """Camera-from-body rotation of an aircraft seen from the ground or level: any heading, a
    banked or climbing attitude, the camera looking up at it by 0-60 degrees."""
    body = attitude(float(rng.uniform(0, 360)), float(rng.uniform(-15, 15)), float(rng.uniform(-35, 35)))
    # camera axes from world axes (X north, Y west, Z up) for a camera looking north, level:
    # x right = -Y, y down = -Z, z ahead = X; then tilted up by the elevation
    cam_level = np.array([[0, -1, 0], [0, 0, -1], [1, 0, 0]], np.float64)
    return rot_x(math.radians(float(rng.uniform(0, 60)))) @ cam_level @ body


def quadcopter(rng: np.random.Generator) -> list[Part]:
    """A quadcopter of uavtune.synth.airframe (x or + frame, any of its colours, dark or light
    translucent props, sometimes a ring guard), scaled to about length 1."""

    def colour():
        return _PALETTE[int(rng.integers(len(_PALETTE)))]

    body = colour()
    arms = body if rng.random() < 0.4 else colour()
    props = (28, 28, 30) if rng.random() < 0.6 else (200, 200, 205)
    frame = Airframe(
        0.5,
        float(rng.uniform(0.1, 0.16)),
        "x" if rng.random() < 0.6 else "plus",
        body,
        arms,
        colour(),
        props,
        float(rng.uniform(0.35, 0.6)),
        "ring" if rng.random() < 0.15 else "none",
    ).build()
    return frame.parts


#: what :func:`paste_aircraft` draws, by kind; "quadcopter" is the one UAV
_MAKERS = {"aeroplane": aeroplane, "helicopter": helicopter, "quadcopter": quadcopter}
KINDS = tuple(_MAKERS)


def paste_aircraft(
    img: np.ndarray, rng: np.random.Generator, kind: str | None = None, sizes: tuple[float, float] = SIZES_PX
) -> np.ndarray:
    """Paste one random aircraft of ``kind`` (one of KINDS; default an aeroplane or a helicopter)
    into ``img`` (BGR uint8, in place): longest side within ``sizes`` px (log-uniform), lightly
    blurred and noised like the video around it, anywhere across the frame and in its upper 80 %.
    Returns the box (x1, y1, x2, y2, pixel edges) of what is drawn at alpha > 0.1 (a faint rotor
    disc may reach beyond it); zeros when nothing fits."""
    kind = kind or ("aeroplane" if rng.random() < 0.5 else "helicopter")
    if kind not in KINDS:
        raise ValueError(f"kind {kind!r}: expected one of {', '.join(KINDS)}")
    parts = _MAKERS[kind](rng)
    R = random_view(rng)
    ext = np.ptp(np.vstack([p.points for p in parts]) @ R.T, axis=0)[:2].max()
    size = math.exp(rng.uniform(math.log(sizes[0]), math.log(sizes[1])))
    pre, a = render_aircraft(parts, R, size / max(ext, 1e-6))
    sigma = float(rng.uniform(0.3, 1.0))
    pre, a = cv2.GaussianBlur(pre, (0, 0), sigma), cv2.GaussianBlur(a, (0, 0), sigma)
    H, W = img.shape[:2]
    ph, pw = a.shape
    if pw >= W or ph >= H:
        return np.zeros(4)
    x0, y0 = int(rng.integers(0, W - pw)), int(rng.integers(0, int(0.8 * (H - ph)) + 1))
    region = img[y0 : y0 + ph, x0 : x0 + pw].astype(np.float32)
    out = pre * float(rng.uniform(0.6, 1.1)) + region * (1 - a[..., None])
    out += rng.normal(0, float(rng.uniform(0.5, 2.5)), out.shape) * (a[..., None] > 0.02)
    img[y0 : y0 + ph, x0 : x0 + pw] = np.clip(out, 0, 255).astype(np.uint8)
    ys, xs = np.nonzero(a > 0.1)
    if not len(xs):
        return np.zeros(4)
    return np.array([x0 + xs.min(), y0 + ys.min(), x0 + xs.max() + 1, y0 + ys.max() + 1], np.float64)
