"""Synthetic runway approaches with exact truth (the ``runway`` pipeline's generator).

A runway of real dimensions (by default LFST 23, Strasbourg, 2394 x 43.5 m, measured from its
corners in the LARD runway database, Landing Approach Runway Detection, in the public data folder
(UAVTUNE_DATA); the numbers are stored in the spec so regenerating needs no outside data) with
its markings (threshold bars, centreline dashes, touchdown-zone bars, aiming-point blocks, side
stripes) lies on a procedural terrain (fields with crop rows, hedges, trees, roads, buildings,
multi-octave noise; uavtune.synth.airfield) under a sky with atmospheric haze. ``terrain``
chooses its looks: farmland in summer (the default), arid scrub or snow (``TERRAINS``). A nose camera
flies a 3 deg glide path toward the aim point with *navigation error*: smooth random attitude
(roll, pitch, yaw) and position perturbations around the nominal pose.

Geometry. Runway axes: X along the runway from the threshold centre (the far end at X = L),
Y to the left, Z up, metres; the ground is Z = 0. Aircraft attitude in the aerospace convention
on the runway-aligned north-east-down axes (X, -Y, -Z): yaw positive = nose right, pitch
positive = nose up, roll positive = right wing down; the camera looks along the body x axis
(OpenCV camera axes x right, y down, z forward). The nominal pose on the glide path at ground
distance d before the aim point is C = (aim - d, 0, d tan(glide)) with pitch = -glide, so the
aim point is at the principal point. A ground point (X, Y) maps to pixels by the plane
homography G = K R_cw [e1 e2 -C]; the exact truth of frame i is

    H_i = G_i G_ref^-1      (reference pixels -> frame pixels: what the runway pipeline estimates),

exact for every ground pixel (the sky is not on the plane and carries no texture).

Rendering. Every pixel's ray meets the ground at a point and a distance; its footprint on the
ground (from the ground coordinates of the pixel corners) selects the level of each texture
layer's mip-map pyramid, blended between the two nearest levels, with anisotropic taps along the
longer extent (``ApproachRenderer.render_pose``). Layers: the terrain map, a periodic fine-detail
luminance tile, and the runway with coverage as alpha (uavtune.synth.airfield). Haze: colour ->
haze colour with exp(-distance / visibility); the sky at the horizon has the haze colour, so the
horizon is soft. Frames then get a slight optical blur, a gain drift and Gaussian noise; the
reference (the synthetic-vision view) has the blur only. Deterministic for a spec.

Files (``write_approach``): flight.mp4 (mp4v at a fixed bitrate), reference.png, runway.json
(reference pixels: the runway pipeline's description), camera.json, truth.csv (per frame: the
truth H, the camera pose, the pose error against the reference pose, the touchdown and corner
pixels) and approach.json (the spec).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from uavtune.io.files import atomic_dir
from uavtune.pipelines.base import Frame
from uavtune.pipelines.camera import CameraModel
from uavtune.resources import public_data_dir
from uavtune.synth.airfield import TERRAINS, MipTexture, detail_tile, runway_texture, terrain_map
from uavtune.synth.output import DEFAULT_BITRATE, FrameWriter, Table, camera_json, json_text, write_json

LARD_DB = public_data_dir() / "runway" / "runways_database.json"

TRUTH_COLUMNS = (
    ["frame", "t_s"]
    + [f"h{i}{j}" for i in range(3) for j in range(3)]
    + [
        "x_m",
        "y_m",
        "z_m",
        "roll_deg",
        "pitch_deg",
        "yaw_deg",
        "pos_err_m",
        "att_err_deg",
        "touchdown_u",
        "touchdown_v",
    ]
    + [f"c{k}{a}" for k in range(4) for a in "uv"]
)


@dataclass
class ApproachSpec:
    width: int = 960
    height: int = 540
    fps: float = 30.0
    n_frames: int = 120
    hfov_deg: float = 60.0
    airport: str = "LFST"
    runway_id: str = "23"
    runway_length_m: float = 2394.0
    runway_width_m: float = 43.5
    aim_m: float = 400.0  # touchdown aim point: this far past the threshold, on the centreline
    glide_deg: float = 3.0
    ref_distance_m: float = 700.0  # the reference view: ground distance to the aim point
    start_m: float = 700.0  # nominal ground distance to the aim point at the first frame
    end_m: float = 700.0  # ... and at the last frame (linear in time)
    att_err_deg: float = 1.5  # navigation error: bound of |roll|, |pitch|, |yaw| offsets
    pos_err_m: float = 6.0  # navigation error: bound of the position offset's length
    err_period_s: float = 3.0  # time scale of the navigation error
    noise_sigma: float = 2.0
    gain_drift: float = 0.05
    blur_sigma: float = 0.6
    visibility_m: float = 5000.0
    seed: int = 1
    terrain: str = "farmland"  # one of uavtune.synth.airfield.TERRAINS

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> ApproachSpec:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"unknown ApproachSpec keys: {', '.join(unknown)}")
        return cls(**d)

    def validate(self) -> None:
        def bad(msg):
            return ValueError(f"ApproachSpec: {msg}")

        if self.width < 32 or self.height < 32:
            raise bad(f"width={self.width}, height={self.height} must be >= 32")
        if not (self.fps > 0 and self.n_frames >= 1):
            raise bad(f"fps={self.fps}, n_frames={self.n_frames}: need fps > 0 and n_frames >= 1")
        if not (10.0 <= self.hfov_deg <= 120.0):
            raise bad(f"hfov_deg={self.hfov_deg} must be in [10, 120]")
        if not (self.runway_length_m > 100 and self.runway_width_m > 5):
            raise bad(f"runway {self.runway_length_m} x {self.runway_width_m} m is too small")
        if not (0 < self.aim_m < self.runway_length_m):
            raise bad(f"aim_m={self.aim_m} must lie on the runway")
        if not (0.5 <= self.glide_deg <= 10.0):
            raise bad(f"glide_deg={self.glide_deg} must be in [0.5, 10]")
        for k in ("ref_distance_m", "start_m", "end_m"):
            if not getattr(self, k) > 50.0:
                raise bad(f"{k}={getattr(self, k)} must be > 50 m")
        if not (0 <= self.att_err_deg <= 10 and 0 <= self.pos_err_m <= 100):
            raise bad(f"att_err_deg={self.att_err_deg}, pos_err_m={self.pos_err_m} out of range")
        if self.terrain not in TERRAINS:
            raise bad(f"terrain={self.terrain!r}: expected one of {', '.join(TERRAINS)}")


def lard_runway(airport: str, runway: str, path: str | os.PathLike | None = None) -> dict:
    """Length, width (m) and elevation of a runway of the LARD database (corners A-B = width,
    B-C = length, from the ECEF positions)."""
    db = json.loads(Path(path or LARD_DB).read_text())
    c = db[airport][runway]
    P = {k: np.array([c[k]["position"][a] for a in "xyz"]) for k in "ABCD"}
    width = 0.5 * (np.linalg.norm(P["A"] - P["B"]) + np.linalg.norm(P["C"] - P["D"]))
    length = 0.5 * (np.linalg.norm(P["B"] - P["C"]) + np.linalg.norm(P["D"] - P["A"]))
    return {"length_m": float(length), "width_m": float(width), "elevation_m": float(c["A"]["coordinate"]["altitude"])}


# -- poses ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Pose:
    C: np.ndarray  # camera centre (X, Y, Z) in runway axes, metres
    roll_deg: float
    pitch_deg: float
    yaw_deg: float

    @property
    def R_wc(self) -> np.ndarray:
        """Camera -> runway axes rotation (columns: the camera axes in runway axes)."""
        r, p, y = (math.radians(v) for v in (self.roll_deg, self.pitch_deg, self.yaw_deg))
        Rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
        Ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
        Rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
        R_nb = Rz @ Ry @ Rx  # body -> north-east-down (X, -Y, -Z)
        M = np.diag([1.0, -1.0, -1.0])  # runway axes <-> NED-like axes
        P = np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0]], float)  # camera -> body (x fwd = cam z)
        return M @ R_nb @ P


def camera_for(spec: ApproachSpec) -> CameraModel:
    return CameraModel.from_hfov(spec.width, spec.height, spec.hfov_deg)


def nominal_pose(spec: ApproachSpec, distance_m: float) -> Pose:
    g = math.radians(spec.glide_deg)
    return Pose(np.array([spec.aim_m - distance_m, 0.0, distance_m * math.tan(g)]), 0.0, -spec.glide_deg, 0.0)


def _smooth_signals(rng: np.random.Generator, t: np.ndarray, period: float, n: int) -> np.ndarray:
    """n smooth signals over times t, each with max |value| = 1 over t (sum of 3 sinusoids)."""
    out = np.zeros((n, len(t)))
    for k in range(n):
        for _ in range(3):
            f = rng.uniform(0.5, 1.5) / period
            out[k] += rng.uniform(0.5, 1.0) * np.sin(2 * math.pi * f * t + rng.uniform(0, 2 * math.pi))
        m = np.abs(out[k]).max()
        out[k] /= m if m > 0 else 1.0
    return out


#: the bounds of a height error *below* the glide path, as fractions of the nominal height: an
#: error within HEIGHT_ERR_FREE of it is taken as drawn, a larger one is squeezed smoothly (C1)
#: toward HEIGHT_ERR_MAX. A position error of fixed size (4-12 m for ``whole_approach``) is right
#: far out, but 100 m before the aim point the glide path is 5 m up: unbounded, it put the camera
#: a few decimetres above the runway, or under it, on some seeds, a view no approach flies (the
#: glide-slope indicator's full deflection is about a quarter of the height). Above the glide
#: path the error is left as drawn.
HEIGHT_ERR_FREE, HEIGHT_ERR_MAX = 0.25, 0.5


def _bounded_height_error(dz: float, nominal: float) -> float:
    """``dz`` kept above -HEIGHT_ERR_MAX of the nominal height, unchanged above -HEIGHT_ERR_FREE."""
    if nominal <= 0 or dz >= 0:
        return dz
    x, a, b = abs(dz) / nominal, HEIGHT_ERR_FREE, HEIGHT_ERR_MAX
    if x <= a:
        return dz
    return math.copysign((a + (b - a) * math.tanh((x - a) / (b - a))) * nominal, dz)


def poses(spec: ApproachSpec) -> list[Pose]:
    """The true pose of every frame: the nominal glide path plus the navigation error (the height
    error bounded by the height: :data:`HEIGHT_ERR_MAX`)."""
    n = spec.n_frames
    t = np.arange(n) / spec.fps
    rng = np.random.default_rng([spec.seed, 0xA99])
    att = _smooth_signals(rng, t, spec.err_period_s, 3) * spec.att_err_deg * rng.uniform(0.6, 1.0, (3, 1))
    pos = _smooth_signals(rng, t, spec.err_period_s, 3) * rng.uniform(0.6, 1.0, (3, 1))
    norm = np.linalg.norm(pos, axis=0).max()
    pos *= spec.pos_err_m / max(norm, 1e-9)
    out = []
    for i in range(n):
        s = i / (n - 1) if n > 1 else 0.0
        d = spec.start_m + (spec.end_m - spec.start_m) * s
        nom = nominal_pose(spec, d)
        dp = pos[:, i].copy()
        dp[2] = _bounded_height_error(float(dp[2]), float(nom.C[2]))
        out.append(Pose(nom.C + dp, float(att[0, i]), nom.pitch_deg + float(att[1, i]), float(att[2, i])))
    return out


def ground_homography(K: np.ndarray, pose: Pose) -> np.ndarray:
    """Ground (X, Y) metres -> pixels: K R_cw [e1 e2 -C]."""
    R_cw = pose.R_wc.T
    return K @ R_cw @ np.column_stack((np.array([1.0, 0, 0]), np.array([0.0, 1, 0]), -pose.C))


def truth_h(K: np.ndarray, ref: Pose, pose: Pose) -> np.ndarray:
    H = ground_homography(K, pose) @ np.linalg.inv(ground_homography(K, ref))
    return H / H[2, 2]


def project(K: np.ndarray, pose: Pose, pts_xy: np.ndarray) -> np.ndarray:
    G = ground_homography(K, pose)
    p = np.column_stack((pts_xy, np.ones(len(pts_xy)))) @ G.T
    return p[:, :2] / p[:, 2:3]


def runway_points(spec: ApproachSpec) -> dict[str, np.ndarray]:
    """Runway geometry on the ground (X, Y metres): corners threshold-left, threshold-right,
    far-right, far-left; touchdown; threshold; centreline (far end first)."""
    L, w = spec.runway_length_m, spec.runway_width_m / 2.0
    corners = np.array([[0.0, w], [0.0, -w], [L, -w], [L, w]])
    return {
        "corners": corners,
        "touchdown": np.array([[spec.aim_m, 0.0]]),
        "threshold": corners[:2].copy(),
        "centreline": np.array([[L, 0.0], [0.0, 0.0]]),
    }


# -- the renderer -----------------------------------------------------------------------------------
class ApproachRenderer:
    """Everything precomputed for one spec: camera rays, textures, poses."""

    SKY_HORIZON = np.array([214.0, 206.0, 196.0], np.float32)  # BGR haze
    SKY_ZENITH = np.array([196.0, 140.0, 92.0], np.float32)

    def __init__(self, spec: ApproachSpec):
        spec.validate()
        self.spec = spec
        self.camera = camera_for(spec)
        self.K = self.camera.K
        self.ref_pose = nominal_pose(spec, spec.ref_distance_m)
        self.poses = poses(spec)
        W, H = spec.width, spec.height
        # pixel corners (W+1, H+1) and centres, homogeneous pixel coordinates
        xs, ys = np.meshgrid(np.arange(W + 1) - 0.5, np.arange(H + 1) - 0.5)
        self._corner_px = np.stack((xs, ys), -1).reshape(-1, 1, 2).astype(np.float64)
        xs, ys = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
        self._centre_px = np.stack((xs, ys), -1).reshape(-1, 1, 2).astype(np.float64)
        L = spec.runway_length_m
        cam_x = [p.C[0] for p in self.poses] + [self.ref_pose.C[0]]
        x0 = min(cam_x) - 300.0
        x1 = L + 1800.0
        half = 2200.0
        self.terrain = MipTexture(
            terrain_map(round(x0, 1), round(x1, 1), -half, half, 1.5, spec.seed, L, spec.runway_width_m, spec.terrain),
            1.5,
            (round(x0, 1), half),
        )
        self.detail = MipTexture(detail_tile(spec.seed), 0.25, (0.0, 0.0), wrap=True)
        margin = 8.0
        self.runway = MipTexture(
            runway_texture(L, spec.runway_width_m, spec.aim_m), 0.25, (-margin, spec.runway_width_m / 2.0 + margin)
        )

    def truth_h(self, index: int) -> np.ndarray:
        return truth_h(self.K, self.ref_pose, self.poses[index])

    def _ground(self, pose: Pose, px: np.ndarray):
        """Ground points (X, Y) of pixels (N, 1, 2 float32), and which pixels see the ground:
        with G (X, Y, 1) = s p and s > 0 the depth, G^-1 p = (X, Y, 1) / s."""
        Gi = np.linalg.inv(ground_homography(self.K, pose))
        w = Gi[2, 0] * px[:, 0, 0] + Gi[2, 1] * px[:, 0, 1] + Gi[2, 2]
        hit = w > 1e-12
        g = cv2.perspectiveTransform(px, Gi).reshape(-1, 2)
        gx, gy = g[:, 0].astype(np.float64), g[:, 1].astype(np.float64)
        gx[~hit] = np.nan
        gy[~hit] = np.nan
        return gx, gy, hit

    ANISO_TAPS = 4

    def render_pose(self, pose: Pose) -> np.ndarray:
        """The noise-free view from ``pose`` (BGR float32 (H, W, 3)).

        Texture filtering is anisotropic: the mip level follows the pixel's shorter ground
        extent (but at most ``ANISO_TAPS`` times finer than the longer one), and
        ``ANISO_TAPS`` samples spread along the longer extent are averaged - a grazing view of
        the ground is compressed along the line of sight only, and an isotropic filter would
        blur it across as much."""
        s = self.spec
        W, H = s.width, s.height
        gx, gy, hit = self._ground(pose, self._centre_px)
        cx, cy, chit = self._ground(pose, self._corner_px)
        cx = cx.reshape(H + 1, W + 1)
        cy = cy.reshape(H + 1, W + 1)
        # pixel extents on the ground: along image x (u) and image y (v)
        ux = (cx[1:, 1:] - cx[1:, :-1] + cx[:-1, 1:] - cx[:-1, :-1]) * 0.5
        uy = (cy[1:, 1:] - cy[1:, :-1] + cy[:-1, 1:] - cy[:-1, :-1]) * 0.5
        vx = (cx[1:, 1:] - cx[:-1, 1:] + cx[1:, :-1] - cx[:-1, :-1]) * 0.5
        vy = (cy[1:, 1:] - cy[:-1, 1:] + cy[1:, :-1] - cy[:-1, :-1]) * 0.5
        lu, lv = np.hypot(ux, uy).reshape(-1), np.hypot(vx, vy).reshape(-1)
        ok = np.isfinite(lu) & np.isfinite(lv)
        major_is_v = lv >= lu
        ax = np.where(major_is_v, vx.reshape(-1), ux.reshape(-1))
        ay = np.where(major_is_v, vy.reshape(-1), uy.reshape(-1))
        major = np.maximum(lu, lv)
        minor = np.minimum(lu, lv)
        T = self.ANISO_TAPS
        fp = np.maximum(minor, major / T)
        # the sky: haze at the horizon to blue at the zenith (the ray's elevation)
        R = pose.R_wc
        d = np.column_stack((self._centre_px.reshape(-1, 2), np.ones(W * H))) @ (R @ np.linalg.inv(self.K)).T
        up = np.clip(d[:, 2] / np.linalg.norm(d, axis=1), 0.0, 1.0).astype(np.float32)
        k = np.sqrt(up)[:, None]
        out = self.SKY_HORIZON * (1 - k) + self.SKY_ZENITH * k
        g = np.flatnonzero(hit & ok)
        if len(g):
            X, Y, F = gx[g], gy[g], fp[g]
            col = np.zeros((len(g), 3), np.float32)
            lum = np.zeros(len(g), np.float32)
            Lr, wr = s.runway_length_m, s.runway_width_m / 2.0
            on = np.flatnonzero((X > -12) & (X < Lr + 12) & (np.abs(Y) < wr + 12))
            rw = np.zeros((len(on), 4), np.float32)
            for j in range(T):
                o = (j + 0.5) / T - 0.5
                Xj, Yj = X + o * ax[g], Y + o * ay[g]
                col += self.terrain.sample(Xj, Yj, F)
                lum += self.detail.sample(Xj, Yj, F)[:, 0]
                if len(on):
                    rw += self.runway.sample(Xj[on], Yj[on], F[on])
            col *= (lum / (128.0 * T * T))[:, None]
            if len(on):
                rw /= T
                a = rw[:, 3:4] / 255.0
                col[on] = col[on] * (1 - a) + rw[:, :3] * a
            dist = np.sqrt((X - pose.C[0]) ** 2 + (Y - pose.C[1]) ** 2 + pose.C[2] ** 2)
            fog = np.exp(-dist / s.visibility_m).astype(np.float32)[:, None]
            out[g] = col * fog + self.SKY_HORIZON * (1 - fog)
        img = out.reshape(H, W, 3).astype(np.float32)
        if s.blur_sigma > 0:
            img = cv2.GaussianBlur(img, (0, 0), s.blur_sigma)
        return img

    def reference(self) -> np.ndarray:
        return np.clip(self.render_pose(self.ref_pose) + 0.5, 0, 255).astype(np.uint8)

    def render(self, index: int) -> np.ndarray:
        s = self.spec
        img = self.render_pose(self.poses[index])
        t = index / s.fps
        if s.gain_drift:
            img *= np.float32(1.0 + s.gain_drift * math.sin(2 * math.pi * t / 2.5))
        if s.noise_sigma:
            rng = np.random.default_rng([s.seed, index, 0x5E])
            img += rng.standard_normal(img.shape, dtype=np.float32) * np.float32(s.noise_sigma)
        return np.clip(img + 0.5, 0, 255).astype(np.uint8)

    def truth_row(self, index: int) -> dict:
        s = self.spec
        pose = self.poses[index]
        H = self.truth_h(index)
        rp = runway_points(s)
        td = project(self.K, pose, rp["touchdown"])[0]
        cs = project(self.K, pose, rp["corners"])
        ref = self.ref_pose
        row = {"frame": index, "t_s": index / s.fps}
        for i in range(3):
            for j in range(3):
                row[f"h{i}{j}"] = H[i, j]
        row.update(
            x_m=pose.C[0],
            y_m=pose.C[1],
            z_m=pose.C[2],
            roll_deg=pose.roll_deg,
            pitch_deg=pose.pitch_deg,
            yaw_deg=pose.yaw_deg,
            pos_err_m=float(np.linalg.norm(pose.C - ref.C)),
            att_err_deg=float(
                max(
                    abs(pose.roll_deg - ref.roll_deg),
                    abs(pose.pitch_deg - ref.pitch_deg),
                    abs(pose.yaw_deg - ref.yaw_deg),
                )
            ),
            touchdown_u=td[0],
            touchdown_v=td[1],
        )
        for k in range(4):
            row[f"c{k}u"], row[f"c{k}v"] = cs[k]
        return row

    def runway_json(self) -> dict:
        s = self.spec
        rp = runway_points(s)
        P = lambda a: [[round(float(u), 4), round(float(v), 4)] for u, v in project(self.K, self.ref_pose, a)]
        return {
            "name": f"{s.airport} {s.runway_id} (synthetic, {s.runway_length_m:g} x {s.runway_width_m:g} m)",
            "reference_size": [s.width, s.height],
            "corners": P(rp["corners"]),
            "touchdown": P(rp["touchdown"])[0],
            "threshold": P(rp["threshold"]),
            "centreline": P(rp["centreline"]),
            "runway_length_m": s.runway_length_m,
            "runway_width_m": s.runway_width_m,
        }

    def frames(self) -> Iterator[tuple[Frame, dict]]:
        for i in range(self.spec.n_frames):
            yield Frame(i, i / self.spec.fps, self.render(i)), self.truth_row(i)


# -- files ---------------------------------------------------------------------------------------
def write_approach(
    spec: ApproachSpec,
    out_dir,
    *,
    bitrate: int = DEFAULT_BITRATE,
    video: bool = True,
    extra: dict[str, str] | None = None,
) -> Path:
    """Render ``spec`` into ``out_dir`` (see the module docstring); atomic like nadir.write_flight."""
    r = ApproachRenderer(spec)
    with atomic_dir(out_dir, extra) as tmp:
        write_json(tmp / "camera.json", camera_json(r.camera))
        write_json(tmp / "approach.json", spec.to_dict())
        write_json(tmp / "runway.json", r.runway_json())
        if not cv2.imwrite(str(tmp / "reference.png"), r.reference()):
            raise RuntimeError(f"cannot write {tmp / 'reference.png'}")
        truth = Table(TRUTH_COLUMNS, digits=12)
        with FrameWriter(tmp, "flight.mp4", spec.fps, (spec.width, spec.height), video=video, bitrate=bitrate) as out:
            for frame, row in r.frames():
                out.write(frame.image)
                truth.add(row)
        truth.save(tmp / "truth.csv")
    return Path(out_dir)


# -- whole approaches ----------------------------------------------------------------------------
# runways of the LARD database (airport, runway, length m, width m): the dimensions stored here
RUNWAYS = (
    ("LFST", "23", 2394.0, 43.5),
    ("LICJ", "02", 2075.0, 44.7),
    ("LFPO", "25", 2877.0, 43.8),
    ("LSZH", "32", 3147.0, 59.9),
)


def whole_approach(
    seed: int, *, width: int = 960, height: int = 540, n_frames: int = 90, terrain: str = "farmland"
) -> ApproachSpec:
    """A whole approach drawn from ``seed``: from first sight 500-1000 m before the aim point to
    60-100 m (the flare), on one reference rendered from the nominal pose at the start, over the
    seed's terrain (in the style ``terrain``, :data:`uavtune.synth.airfield.TERRAINS`) and one of
    :data:`RUNWAYS`, with navigation error (1-2.5 deg attitude, 4-12 m position), noise of 1-3
    grey levels and a visibility of 3-8 km. The style changes nothing else that is drawn."""
    rng = np.random.default_rng([seed, 0xAB0])
    ap, rwid, length, wid = RUNWAYS[int(rng.integers(len(RUNWAYS)))]
    start = float(round(rng.uniform(500.0, 1000.0)))
    return ApproachSpec(
        width=width,
        height=height,
        n_frames=n_frames,
        airport=ap,
        runway_id=rwid,
        runway_length_m=length,
        runway_width_m=wid,
        ref_distance_m=start,
        start_m=start,
        end_m=float(round(rng.uniform(60.0, 100.0))),
        att_err_deg=float(round(rng.uniform(1.0, 2.5), 2)),
        pos_err_m=float(round(rng.uniform(4.0, 12.0), 1)),
        noise_sigma=float(round(rng.uniform(1.0, 3.0), 2)),
        visibility_m=float(round(rng.uniform(3000.0, 8000.0))),
        seed=seed,
        terrain=terrain,
    )


# -- the bundled sample --------------------------------------------------------------------------
SAMPLE_NAME = "approach"
SAMPLE_SPEC = ApproachSpec(
    n_frames=120, fps=30.0, start_m=760.0, end_m=640.0, ref_distance_m=700.0, att_err_deg=1.5, pos_err_m=6.0, seed=1
)
SAMPLE_DESCRIPTION = (
    "Synthetic runway approach (LFST 23 dimensions, 2394 x 43.5 m) on a 3 deg glide path, "
    "760 -> 640 m before the aim point, with navigation error (<= 1.5 deg attitude, <= 6 m "
    "position); reference = the synthetic-vision view from the nominal pose at 700 m (4 s, 30 fps)."
)


def sample_json(spec: ApproachSpec = SAMPLE_SPEC, description: str = SAMPLE_DESCRIPTION) -> dict:
    return {
        "name": SAMPLE_NAME,
        "description": description,
        "pipeline": "runway",
        "source": "flight.mp4",
        "camera": "camera.json",
        "truth": "truth.csv",
        "reference": "reference.png",
        "runway": "runway.json",
        "spec": spec.to_dict(),
    }


def write_sample(folder) -> Path:
    """Write the bundled sample into ``folder`` (samples.OTHER_SAMPLES's writer)."""
    meta = json_text(sample_json())
    return write_approach(SAMPLE_SPEC, Path(folder), extra={"sample.json": meta})


def regenerate_sample(samples_dir=None) -> Path:
    """Write samples/approach (the bundled sample)."""
    from uavtune.resources import bundled_samples_dir

    root = Path(samples_dir) if samples_dir is not None else bundled_samples_dir()
    return write_sample(root / SAMPLE_NAME)


def parse_size(text: str) -> tuple[int, int]:
    """``"WIDTHxHEIGHT"`` in pixels (each >= 64) as (width, height); ValueError with what is expected."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        w = h = 0
    if min(w, h) < 64:
        raise ValueError(f"--size {text!r}: expected WIDTHxHEIGHT in pixels (>= 64), e.g. 1280x720")
    return w, h


def main(argv=None) -> int:
    """``python -m uavtune.synth.approach``: rebuild samples/approach; with ``--whole SEED --out
    DIR``, write the whole approach of :func:`whole_approach` instead (``--frames N``)."""
    import argparse

    ap = argparse.ArgumentParser(description="rebuild samples/approach, or write a whole approach")
    ap.add_argument("--whole", type=int, metavar="SEED", help="write the whole approach drawn from SEED")
    ap.add_argument("--out", metavar="DIR", help="with --whole: the folder to write")
    ap.add_argument("--frames", type=int, default=180, help="with --whole: the number of frames (default 180)")
    ap.add_argument(
        "--start", type=float, metavar="M", help="with --whole: first sight (and the reference) M metres out"
    )
    ap.add_argument("--size", metavar="WxH", default="960x540", help="with --whole: the frame size (default 960x540)")
    ap.add_argument(
        "--terrain", default="farmland", choices=sorted(TERRAINS), help="with --whole: the terrain (default farmland)"
    )
    a = ap.parse_args(argv)
    if a.whole is None:
        print(regenerate_sample())
        return 0
    if not a.out:
        ap.error("--whole needs --out DIR")
    if a.frames < 2:
        ap.error(f"--frames {a.frames}: need at least 2")
    try:
        w, h = parse_size(a.size)
    except ValueError as e:
        ap.error(str(e))
    spec = whole_approach(a.whole, n_frames=a.frames, width=w, height=h, terrain=a.terrain)
    if a.start is not None:
        spec = dataclasses.replace(spec, start_m=a.start, ref_distance_m=a.start)
    try:
        spec.validate()
    except ValueError as e:
        ap.error(str(e))
    print(write_approach(spec, Path(a.out)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
