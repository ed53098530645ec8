"""The detector's training data: generated formation scenes and frames of real CC0 videos.

Generated scenes (uavtune.synth.formation) are rendered at the network input size with random
background, camera pitch, field of view, 1-5 quadcopters at 1.3-40 m, motion blur and noise, plus
bird-like dark blobs and streaks as unlabelled distractors; every choice comes from the seed, and
the renders run in spawned worker processes, so a data set is the same on every run. Real frames
come from the training split (uavtune.train.splits) of the drone-detection dataset of Svanström et
al. (CC0, in the public data folder UAVTUNE_DATA), letterboxed to the input size with their labels
scaled: drone clips give targets, bird / aeroplane / helicopter clips give real negatives.
Boxes are (x1, y1, x2, y2) in continuous pixel-edge coordinates (pixel i spans [i, i + 1]).
"""

from __future__ import annotations

import math
import multiprocessing
import time
from pathlib import Path

import cv2
import numpy as np

from uavtune.io.files import opencv_path
from uavtune.train.recipe import DRONES_DIR, IN_H, IN_W, PAD


# -- generated scenes ----------------------------------------------------------------------------
def scene_spec(seed: int, k: int, ring_share: float = 0.0):
    """A random formation scene (scene k of the data set seeded by ``seed``); a share ``ring_share``
    of the scenes have guard-ring airframes (drawn last, so the share changes no other choice of a scene)."""
    from uavtune.synth.formation import FormationSpec

    r = np.random.default_rng([seed, k, 101])
    bg = str(r.choice(["sky", "terrain", "mixed", "mixed"]))
    pitch = {"sky": r.uniform(-15, -3), "terrain": r.uniform(8, 25), "mixed": r.uniform(-4, 8)}[bg]
    near = float(np.exp(r.uniform(math.log(1.3), math.log(12.0))))
    far = float(min(40.0, near * np.exp(r.uniform(math.log(1.5), math.log(8.0)))))
    above = {"sky": (0.5, 4.0), "terrain": (-10.0, -2.0), "mixed": (-3.0, 3.0)}[bg]
    return FormationSpec(
        width=IN_W,
        height=IN_H,
        fps=30.0,
        n_frames=90,
        hfov_deg=float(r.uniform(50, 90)),
        dist=(float(r.uniform(-0.12, 0.0)), 0.01, 0.0, 0.0, 0.0),
        pitch_deg=float(pitch),
        wobble_deg=float(r.uniform(0, 4)),
        n_drones=int(r.integers(1, 6)),
        pattern=str(r.choice(["formation", "crossing"])),
        range_m=(near, far),
        above_m=above,
        lateral_fill=float(r.uniform(0.5, 0.95)),
        motion_m=float(r.uniform(0.3, 2.0)),
        arm_m=float(r.uniform(0.25, 0.6)),
        prop_radius_m=float(r.uniform(0.06, 0.15)),
        tilt_deg=float(r.uniform(0, 20)),
        background=bg,
        blur_exposure=float(r.uniform(0, 0.9)),
        blur_subframes=3,
        noise_sigma=float(r.uniform(0.5, 6.0)),
        texture_mpp=float(r.uniform(0.15, 0.5)),
        seed=int(r.integers(0, 2**31 - 1)),
        guard="ring" if r.random() < ring_share else "none",
    )


def add_distractors(img: np.ndarray, rng: np.random.Generator) -> None:
    """Bird-like blobs, streaks and specks (unlabelled: the detector must learn to ignore them)."""
    H, W = img.shape[:2]
    for _ in range(int(rng.integers(0, 4))):
        c = (int(rng.integers(0, W)), int(rng.integers(0, H)))
        col = (
            tuple(int(v) for v in rng.uniform(0, 90, 3))
            if rng.random() < 0.7
            else tuple(int(v) for v in rng.uniform(150, 255, 3))
        )
        kind = rng.random()
        s = float(np.exp(rng.uniform(math.log(1.5), math.log(12))))
        if kind < 0.4:  # bird: two wing arcs
            ang = float(rng.uniform(-30, 30))
            cv2.ellipse(
                img, c, (max(1, int(s)), max(1, int(s * 0.4))), ang, 180, 360, col, max(1, int(s / 4)), cv2.LINE_AA
            )
            cv2.ellipse(
                img,
                (c[0] + int(2 * s), c[1]),
                (max(1, int(s)), max(1, int(s * 0.4))),
                -ang,
                180,
                360,
                col,
                max(1, int(s / 4)),
                cv2.LINE_AA,
            )
        elif kind < 0.75:  # blob
            cv2.ellipse(
                img,
                c,
                (max(1, int(s)), max(1, int(s * rng.uniform(0.3, 1.0)))),
                float(rng.uniform(0, 180)),
                0,
                360,
                col,
                -1,
                cv2.LINE_AA,
            )
        else:  # streak (wire, branch)
            d = rng.normal(size=2)
            d = d / (np.linalg.norm(d) + 1e-9) * s * 4
            cv2.line(img, c, (int(c[0] + d[0]), int(c[1] + d[1])), col, max(1, int(rng.integers(1, 3))), cv2.LINE_AA)


def render_scene(args) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Images and boxes of ``frames`` random frames of scene k (``args`` = seed, k, frames, ring_share)."""
    seed, k, frames, ring_share = args
    from uavtune.synth.formation import FormationRenderer, truth_rows

    spec = scene_spec(seed, k, ring_share)
    ren = FormationRenderer(spec)
    r = np.random.default_rng([seed, k, 202])
    idx = sorted(r.choice(spec.n_frames, size=frames, replace=False).tolist())
    imgs, boxes = [], []
    for i in idx:
        img = ren.render(i)
        rows = truth_rows(ren.scene, i)
        b = [  # truth boxes are in pixel-centre coordinates, training boxes in pixel edges
            [row["x1"] + 0.5, row["y1"] + 0.5, row["x2"] + 0.5, row["y2"] + 0.5]
            for row in rows
            if row.get("x1") is not None and row["occluded"] < 0.7
        ]
        add_distractors(img, r)
        imgs.append(img)
        boxes.append(np.asarray(b, np.float32).reshape(-1, 4))
    return imgs, boxes


def renderer_digest() -> str:
    """12 hex digits of a hash of the code that makes the generated scenes (the formation renderer's
    modules, the ground texture, the camera model they project with, and this module's scene
    functions): a ``--render-cache`` file made by other code is never reused."""
    import hashlib
    import inspect

    from uavtune.pipelines import camera
    from uavtune.synth import airframe, backdrop, formation, texture

    h = hashlib.sha256()
    for src in (
        inspect.getsource(formation),
        inspect.getsource(airframe),
        inspect.getsource(backdrop),
        inspect.getsource(texture),
        inspect.getsource(camera),
        inspect.getsource(scene_spec),
        inspect.getsource(add_distractors),
        inspect.getsource(render_scene),
    ):
        h.update(src.encode())
    return h.hexdigest()[:12]


def generated_set(seed: int, n_scenes: int, frames: int, workers: int = 2, log=print, ring_share: float = 0.0):
    """Images and boxes of ``frames`` frames of each of ``n_scenes`` generated scenes, in scene order."""
    t = time.time()
    jobs = [(seed, k, frames, ring_share) for k in range(n_scenes)]
    imgs, boxes = [], []
    # spawn, not fork: each worker starts from a fresh interpreter instead of a copy of the parent's
    # heap and of torch's and OpenCV's thread pools, so no render can depend on what the parent had
    # done before (forked renderers would inherit, say, memory an allocation left uninitialised)
    with multiprocessing.get_context("spawn").Pool(workers) as pool:
        for j, (im, bx) in enumerate(pool.imap(render_scene, jobs, chunksize=2)):
            imgs += im
            boxes += bx
            if (j + 1) % 25 == 0 or j + 1 == n_scenes:
                log(f"  generated {j + 1}/{n_scenes} scenes ({len(imgs)} frames, {time.time() - t:.0f} s)")
    return imgs, boxes


def read_labels(path: Path) -> list[np.ndarray]:
    """Boxes per decoded frame (index 0 = label frame 1), (k, 4) float32 continuous edges."""
    from uavtune.io.labels import read_drone_labels

    lab = read_drone_labels(path)
    return [np.zeros((0, 4), np.float32) if lab[k] is None else np.asarray([lab[k]], np.float32) for k in sorted(lab)]


def read_video(path: Path) -> list[np.ndarray]:
    cap = cv2.VideoCapture(opencv_path(path))
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f)
    cap.release()
    return frames


def labelled_clips(videos, data_dir: Path = DRONES_DIR):
    """Per CC0 clip, in order: (index, name, decoded frames, boxes per frame (read_labels), whether
    it is a drone clip, i.e. its label a drone rather than a bird or an aircraft)."""
    from uavtune.train.splits import video_class

    for k, v in enumerate(videos):
        fr = read_video(data_dir / "videos" / f"{v}.mp4")
        lab = read_labels(data_dir / "labels" / f"{v}.csv")
        yield k, v, fr, lab, video_class(v) == "drone"


def real_set(videos, every: int = 3, data_dir: Path = DRONES_DIR, log=print):
    """Frames of CC0 clips at the network size (640x512 -> 320x256): (images, drone boxes, other
    boxes, the other boxes' class in the 3-class head: recipe.CLIP_CLASS) per frame. In a V_DRONE
    clip the label is a drone (a training target); in a V_BIRD, V_AIRPLANE or V_HELICOPTER clip it
    is the thing that is *not* a drone, kept apart as a place to crop around (hard negatives): a
    target of its own class in the 3-class head, background in the one-class head. Every
    ``every``-th frame of each clip."""
    from uavtune.train.recipe import CLIP_CLASS
    from uavtune.train.splits import video_class

    imgs, boxes, others, other_cls = [], [], [], []
    t = time.time()
    for k, v, fr, lab, drone in labelled_clips(videos, data_dir):
        for i in range(0, len(fr), every):
            h, w = fr[i].shape[:2]
            s = min(IN_W / w, IN_H / h)
            img = cv2.resize(fr[i], (int(round(w * s)), int(round(h * s))), interpolation=cv2.INTER_AREA)
            canvas = np.full((IN_H, IN_W, 3), PAD, np.uint8)
            ox, oy = (IN_W - img.shape[1]) // 2, (IN_H - img.shape[0]) // 2
            canvas[oy : oy + img.shape[0], ox : ox + img.shape[1]] = img
            b = lab[i].copy() * s if i < len(lab) else np.zeros((0, 4), np.float32)
            b[:, [0, 2]] += ox
            b[:, [1, 3]] += oy
            none = np.zeros((0, 4), np.float32)
            imgs.append(canvas)
            boxes.append(b.astype(np.float32) if drone else none)
            others.append(none if drone else b.astype(np.float32))
            other_cls.append(CLIP_CLASS[video_class(v)])
        if (k + 1) % 20 == 0 or k + 1 == len(videos):
            log(f"  read {k + 1}/{len(videos)} clips ({len(imgs)} frames, {time.time() - t:.0f} s)")
    return imgs, boxes, others, other_cls
