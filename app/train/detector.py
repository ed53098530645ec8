"""Train the project's own tiny UAV detector and export it as ONNX: the training loop and its command.

    python -m uavtune.train.detector --out samples/uav_detector.onnx [--minutes N] [--seed S] [--steps K]

The defaults are the recipe of the bundled model: 12000 steps on 600 generated scenes and the
training split of the CC0 clips (drone clips as targets, bird / aeroplane / helicopter clips as
real negatives), with the box regression on the real frames weighted 0.25. The default command,
run from nothing on 2 cores with the machine otherwise quiet (2026-12-23), took 57.4 minutes (11
of them rendering the scenes; peak memory 4.5 GB) and wrote a file byte-identical to the bundled
one (sha256 7c0db523...); a filled ``--render-cache`` saves the rendering. Needs the
``train`` extra (``pip install -e .[train]``: torch 2.13, CPU). torch is imported only inside the
functions that run it, so the app and the tests import uavtune.train without torch. The parts:

* uavtune.train.recipe: the input/output contract (320x256 letterbox, stride, ONNX metadata) and
  the recipe's fixed choices;
* uavtune.train.data: generated scenes and real frames;
* uavtune.train.augment: augmentation and training crops;
* uavtune.train.model: the network (anchor-free, CenterNet-style, one output stride), its targets
  and loss;
* uavtune.train.export: the ONNX file, its pre-processing recorded in the metadata key ``uavtune``
  (no sidecar needed);
* this module: the optimisation (AdamW, warm-up then cosine learning rate) and the command line.

Data (all deterministic from ``--seed``):

* generated scenes from uavtune.synth.formation rendered at 320x256: random background (sky,
  terrain, mixed), camera pitch, field of view, 1-5 quadcopters at 1.3-40 m (about 5 px to a third
  of the frame; open X / + frames, with ``--ring-share`` some inside a guard ring, the round
  airframe of §4.3 of the thesis "Implementation of a computer vision algorithm for onboard
  detection of unmanned aircraft"), motion blur, noise; plus bird-like dark blobs and streaks as
  unlabelled distractors;
* every ``--real-every``-th frame of the training split (uavtune.train.splits: by blocks of five
  consecutive clips; the validation and test splits are never read here) of the drone-detection
  dataset of Svanström et al. (CC0, in the public data folder UAVTUNE_DATA; ``--real``; labels
  MATLAB 1-based top-left -> continuous edges x-1, y-1). A drone clip's label is a target; a bird,
  aeroplane or helicopter clip's label marks a real negative, ``--negatives`` of the real frames,
  and their crops are centred on it as often as drone crops on the drone (hard negatives).

Training runs on ``--crop`` windows (192x160 by default, mostly around a target) for speed; the
network is fully convolutional, the export takes the full 320x256 frame. Augmentation per sample:
random scale 0.6-1.5 and shift (letterbox grey 114 outside the image), horizontal flip, exposure
gain/gamma, colour cast, Gaussian blur, Gaussian noise.

Why the recipe is what it is (benchmarks/detector_eval.py: generated AP50 at 640x480 on seeds and
settings the training never draws, per scene kind; "real" = best recall at precision >= 0.8 on the
held-out videos, IoU 0.3):

* Length. 2000 -> 6000 -> 12000 steps on 200 -> 400 -> 600 scenes raised the generated AP50 0.71
  -> 0.87 -> 0.88 and, on the real drone videos, the precision at confidence 0.3 from 0.46 (trees
  and fields boxed) to 0.92 at recall 0.94. Doubling 6000 to 12000 steps gained only 0.01 AP50.
* Real box weight 0.25 (``--real-box-weight``). The Svanström labels are drawn generously, the more
  so the smaller the drone: a drone of 8 x 4 px in a label of about 20 x 18 px at 640x512 in
  V_DRONE_010 and V_DRONE_030 (median IoU between a label and the box of the pixels that differ
  from its border 0.03-0.06 there, 0.29-0.38 on V_DRONE_001/002/013), while the generated truth is
  the drone's projected extent. A few-pixel drone looks alike in both, so at full weight the model
  learned the average: far boxes 1.4x too wide. Real frames keep the full heat-map loss, their
  offsets and sizes weigh a quarter: generated AP50 0.879 -> 0.924, far 0.59 -> 0.98, terrain 0.83
  -> 0.94, far boxes x1.4 -> x1.2. On the real videos the boxes are now tighter than those labels
  (median predicted / label width 0.88-0.92), so more fall below IoU 0.3 against them: best recall
  at precision >= 0.8 on the drone videos 0.959 -> 0.886. Ranging from the box width (§4.3 of the
  thesis) needs the tighter boxes.
* Labels that follow their pixels through the augmentation (``augment``): far AP50 0.44 -> 0.59,
  no centre bias left (|median| <= 0.2 px at 640x480).
* Stride 4, crop grid 8, smallest label 2.5 x 2 px, no guard rings, no ignore regions: see
  uavtune.train.recipe and the options' help.

Real negatives. With the three drone clips alone, the model reported 2.7 / 3.0 / 2.35 false UAVs
per frame on the test split's bird / aeroplane / helicopter clips (at its settings); trained with
the negatives of the training split, 0.83 / 0.93 / 0.31 at the settings chosen on the validation
split (docs/detector.md). A 3-class head (``--classes 3``: birds and aircraft as classes of
their own, competing with "uav" at decoding) trained on the same data put fewer of its false UAVs
on the birds and aircraft themselves (15-29 % of them against 73-100 %) but more on clutter: 0.57 /
0.61 / 0.72 false UAVs per frame on the validation split at its best settings, against 0.27 / 0.38
/ 0.23 for the one-class head, at the same recall; the one-class head is the recipe. Horizon
crossings (thin boxes 3 px high at the input) are the weakest generated scenes (AP50 0.86).
The app's settings for this model are in uavtune.session.

Reproducibility: every random choice comes from ``--seed``; the procedural ground texture starts
from zeros, the scenes are rendered in *spawned* worker processes, and torch runs with fixed threads
and deterministic algorithms, so the same command gives the same weights on the same machine and
torch build (repeated full runs, also stopped and resumed and from ``--render-cache``, wrote
byte-identical files: the note in the metadata holds no wall time). ``--render-cache DIR`` keeps
the rendered scenes for the next run. ``--minutes`` is a safety cap: when the time runs out
training stops early (then the result depends on the machine's speed; the log says so).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from uavtune.resources import default_model
from uavtune.train import splits
from uavtune.train.augment import SCALE, augment, crop
from uavtune.train.data import add_distractors, generated_set, real_set, renderer_digest
from uavtune.train.export import export_onnx, start_torch, timed_log
from uavtune.train.model import build_model, class_targets, ignore_mask, losses
from uavtune.train.recipe import IN_H, IN_W, L1_WEIGHT, MIN_BOX, NAMES, REAL_BOX_WEIGHT, STRIDE

_NO_BOXES = np.zeros((0, 4), np.float32)  # a generated frame has no non-target boxes


def generated_scenes(seed: int, scenes: int, frames: int, render_cache, log=print, workers: int = 2, ring_share=0.0):
    """The generated training scenes (uavtune.train.data.generated_set), read from ``render_cache``
    when a file for these settings and this renderer code is there, else rendered (and kept there)."""
    cache = (
        Path(render_cache) / f"scenes_s{seed}_n{scenes}_f{frames}_r{ring_share:g}_{IN_W}x{IN_H}_{renderer_digest()}.npz"
        if render_cache
        else None
    )
    if cache is not None and cache.is_file():
        z = np.load(cache)
        log(f"  loaded the renders from {cache}")
        return list(z["imgs"]), np.split(z["boxes"], np.cumsum(z["counts"])[:-1])
    g_imgs, g_boxes = generated_set(seed, scenes, frames, workers=workers, log=log, ring_share=ring_share)
    if cache is not None:
        cache.parent.mkdir(parents=True, exist_ok=True)
        tmp = cache.with_name(cache.stem + ".tmp.npz")
        np.savez(
            tmp,
            imgs=np.stack(g_imgs),
            boxes=np.concatenate(g_boxes).reshape(-1, 4),
            counts=np.array([len(b) for b in g_boxes], np.int64),
        )
        os.replace(tmp, cache)
    return g_imgs, g_boxes


def far_views(share: float, lowest: float, on: str, real: bool) -> tuple[float, float] | None:
    """``augment``'s ``far`` for one training image: (share, lowest), or None for a generated scene
    when only the real clips' views are shrunk (``on`` "real"; then no random number is drawn)."""
    return (share, lowest) if real or on == "all" else None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m uavtune.train.detector", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(default_model()))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=12000, help="optimizer steps (the schedule; reproducible)")
    ap.add_argument(
        "--minutes",
        type=float,
        default=120.0,
        help="wall-time cap for the whole run (stops early; then the result depends on the machine)",
    )
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--scenes", type=int, default=600, help="generated scenes (frames each: --frames)")
    ap.add_argument("--frames", type=int, default=6)
    ap.add_argument("--real", type=float, default=0.4, help="share of real CC0 training frames per batch (0 = none)")
    ap.add_argument(
        "--negatives",
        type=float,
        default=0.4,
        help="share of the real frames drawn from the bird / aeroplane / helicopter clips of the training "
        "split (real negatives; their crops are centred on the bird or aircraft as often as drone crops "
        "on the drone: hard negatives)",
    )
    ap.add_argument("--real-every", type=int, default=3, help="every N-th frame of each training clip is read")
    ap.add_argument(
        "--classes",
        type=int,
        choices=[1, len(NAMES)],
        default=1,
        help=f"head classes: {len(NAMES)} = {' / '.join(NAMES)} (birds and aircraft are targets of their own "
        "class, only 'uav' reaches the tracker), 1 = 'uav' only (birds and aircraft are background)",
    )
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--lr", type=float, default=4e-3)
    ap.add_argument(
        "--real-distractors",
        type=float,
        default=0.0,
        help="share of real training frames that get generated bird-like distractors drawn in",
    )
    ap.add_argument(
        "--real-box-weight",
        type=float,
        default=REAL_BOX_WEIGHT,
        help="weight of the box regression (offsets, sizes: L1 and GIoU) on real CC0 frames; their heat "
        "map keeps full weight. The Svanstrom labels are drawn 1.5-5x the visible drone (about "
        "20 x 18 px at 640x512 around a drone of 8 x 4), the generated truth is the drone's extent; "
        "1.0 = full weight, as on generated frames",
    )
    ap.add_argument(
        "--hard-negative-weight",
        type=float,
        default=1.0,
        help="weight of the 'background' term of the heat-map loss on the cells of a labelled bird or "
        "aircraft (and one cell around) in the one-class head: > 1 pushes the model's score on them "
        "down harder than on other background (1 = as any background, the recipe; 4 cut drone recall on the "
        "validation split from 0.93 to 0.69 at the app's settings and left the aircraft's false UAVs "
        "nearly where they were: docs/detector.md)",
    )
    ap.add_argument(
        "--l1",
        type=float,
        default=L1_WEIGHT,
        help="weight of the L1 loss on centre offsets and log sizes (the GIoU term weighs 2)",
    )
    ap.add_argument(
        "--stride",
        type=int,
        choices=[4, 8],
        default=STRIDE,
        help="output stride: 4 (an 80x64 grid, the default: finer offsets for boxes of a few pixels) or 8 (40x32)",
    )
    ap.add_argument(
        "--crop",
        type=int,
        nargs=2,
        default=(192, 160),
        metavar=("W", "H"),
        help="training crop (multiples of 32; the export takes the full 320x256)",
    )
    ap.add_argument("--target-crop", type=float, default=0.8, help="share of crops centred near a target")
    ap.add_argument(
        "--ring-share",
        type=float,
        default=0.0,
        help="share of generated scenes with guard-ring airframes (0 by default: a share of 0.25 left the generated "
        "AP50 where it was, 0.76 against 0.77, and added false alarms on real clutter)",
    )
    ap.add_argument(
        "--ignore-small",
        type=int,
        choices=[0, 1],
        default=0,
        help="1: drones dropped from the labels (below --min-box after augmentation, or cut by the "
        "crop) become 'ignore' regions, where the heat map is not taught 'background' (0 by default: 1 cut "
        "the far scenes' AP50 to 0.18 and AP50 on seven harder scenes from 0.74 to 0.70)",
    )
    ap.add_argument(
        "--render-cache",
        metavar="DIR",
        help="keep the rendered generated scenes in DIR (an .npz per seed/scenes/frames/ring share and "
        "renderer code) and "
        "reuse them: the renders are deterministic, so this changes nothing but the time",
    )
    ap.add_argument(
        "--min-box",
        type=float,
        nargs=2,
        default=MIN_BOX,
        metavar=("W", "H"),
        help="smallest labelled box kept after augmentation/cropping, in input pixels (smaller ones "
        "are dropped from the targets). 1.5 x 1 raised the generated AP50 (0.64 -> 0.77) but "
        "taught the model that specks are drones: on the held-out real bird video every frame "
        "became a confident UAV (best recall at precision >= 0.8 fell from 0.92 to 0.06)",
    )
    ap.add_argument(
        "--far-share",
        type=float,
        default=0.0,
        help=f"share of training views shrunk below the usual {SCALE[0]:g}-{SCALE[1]:g}x, down to --far-lowest "
        "(drones of a few pixels, as from farther away; 0 = none, the recipe)",
    )
    ap.add_argument("--far-lowest", type=float, default=0.3, help="the smallest scale of those views")
    ap.add_argument(
        "--far-ignore",
        type=int,
        choices=[0, 1],
        default=0,
        help="1: in those far views the drones shrunk below --min-box become 'ignore' regions instead of "
        "background (a thin crossing drone there is a drone too small to label, not sky)",
    )
    ap.add_argument(
        "--far-on",
        choices=["all", "real"],
        default="all",
        help="the views --far-share shrinks: of every training image, or of the real clips only (the "
        "generated scenes already hold drones of 5 px, shrunk further they fall under the label size)",
    )
    a = ap.parse_args(argv)
    t0 = time.time()
    deadline = t0 + a.minutes * 60

    log = timed_log(t0)
    torch = start_torch(a.seed, a.threads)
    if torch is None:
        return 2

    log(f"rendering {a.scenes} generated scenes x {a.frames} frames at {IN_W}x{IN_H} (seed {a.seed})")
    g_imgs, g_boxes = generated_scenes(a.seed, a.scenes, a.frames, a.render_cache, log, a.threads, a.ring_share)
    r_imgs, r_boxes, r_others, r_cls = ([], [], [], [])
    if a.real > 0:
        clips = splits.videos("train")
        if not clips:
            print(f"no CC0 clips in {splits.DRONES_DIR}: give --real 0 or set UAVTUNE_DATA", file=sys.stderr)
            return 2
        log(f"reading {len(clips)} CC0 clips of the training split (every {a.real_every}th frame)")
        r_imgs, r_boxes, r_others, r_cls = real_set(clips, a.real_every, log=log)
        pos = [j for j, o in enumerate(r_others) if not len(o)]  # frames of drone clips
        neg = [j for j, o in enumerate(r_others) if len(o)]  # frames with a bird / aircraft
        log(f"real CC0 training frames: {len(pos)} of drone clips, {len(neg)} with a bird or an aircraft")
    net, Export = build_model(a.stride, a.classes)
    nparam = sum(p.numel() for p in net.parameters())
    log(f"model: {nparam} parameters")
    opt = torch.optim.AdamW(net.parameters(), lr=a.lr, weight_decay=5e-4)
    warm = min(200, a.steps // 10)

    def lr_at(i):
        if i < warm:
            return a.lr * (i + 1) / warm
        return a.lr * 0.5 * (1 + math.cos(math.pi * (i - warm) / max(1, a.steps - warm))) + 1e-5

    # the hard-negative weight applies where the bird / aircraft is background: the one-class head
    hard_neg = a.hard_negative_weight != 1.0 and a.classes == 1
    rng = np.random.default_rng([a.seed, 303])
    net.train()
    done = a.steps
    tl = time.time()
    hist = []
    for step in range(a.steps):
        if time.time() > deadline:
            done = step
            log(
                f"time cap of {a.minutes} min reached at step {step}/{a.steps}: stopping early "
                f"(not reproducible across machines)"
            )
            break
        xs, hms, regs, wts, igs, hns = [], [], [], [], [], []
        for _ in range(a.batch):
            real = bool(r_imgs) and rng.random() < a.real
            others, other_cls = _NO_BOXES, 0
            if real:
                pool = neg if neg and rng.random() < a.negatives else pos
                j = pool[int(rng.integers(len(pool)))]
                img, bx, others, other_cls = r_imgs[j], r_boxes[j], r_others[j], r_cls[j]
                # generated distractors on real frames too: there the only dark thing in the sky is
                # always the drone (0 = off, and then no random number is drawn: other recipes repeat)
                if a.real_distractors > 0 and rng.random() < a.real_distractors:
                    img = img.copy()
                    add_distractors(img, rng)
            else:
                j = int(rng.integers(len(g_imgs)))
                img, bx = g_imgs[j], g_boxes[j]
            dropped = [] if a.ignore_small or a.far_ignore else None
            view: dict = {}
            far = far_views(a.far_share, a.far_lowest, a.far_on, real)
            im, b, others = augment(img, bx, rng, a.min_box, dropped, others, far, view)
            im, b, others = crop(
                im, b, rng, a.crop[0], a.crop[1], a.target_crop, a.min_box, dropped, others, return_others=True
            )
            gh, gw = a.crop[1] // a.stride, a.crop[0] // a.stride
            if a.classes > 1 and len(others):  # the bird / aircraft: a target of its own class
                allb = np.concatenate([b.reshape(-1, 4), others.reshape(-1, 4)]).astype(np.float32)
                cls = np.concatenate([np.zeros(len(b), np.int64), np.full(len(others), other_cls, np.int64)])
                hm, reg, wt = class_targets(allb, cls, a.classes, gh, gw, a.stride)
            else:
                hm, reg, wt = class_targets(b, np.zeros(len(b), np.int64), a.classes, gh, gw, a.stride)
            if real:
                wt = wt * np.float32(a.real_box_weight)
            if dropped is not None:  # --far-ignore alone: only a far view's dropped drones are "ignore"
                ign = dropped if a.ignore_small or view["far"] else []
                igs.append(ignore_mask(ign, a.crop[1] // a.stride, a.crop[0] // a.stride, a.stride))
            if hard_neg:  # the bird / aircraft as background, weighted (no random number drawn)
                hns.append(1.0 + (a.hard_negative_weight - 1.0) * ignore_mask(others, gh, gw, a.stride))
            xs.append(im.transpose(2, 0, 1))
            hms.append(hm)
            regs.append(reg)
            wts.append(wt)
        x = torch.from_numpy(np.stack(xs)).float() / 255.0
        t_hm, t_reg, t_wt = (torch.from_numpy(np.stack(v)) for v in (hms, regs, wts))
        for gpar in opt.param_groups:
            gpar["lr"] = lr_at(step)
        hm_logit, reg = net(x)
        t_ign = torch.from_numpy(np.stack(igs)) if igs else None
        t_hn = torch.from_numpy(np.stack(hns).astype(np.float32)) if hns else None
        loss, parts = losses(hm_logit, reg, t_hm, t_reg, t_wt, a.l1, t_ign, t_hn)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 10.0)
        opt.step()
        hist.append((loss.item(),) + parts)
        if (step + 1) % 50 == 0 or step == 0:
            h = np.mean(hist[-50:], axis=0)
            rate = (step + 1) / max(1e-9, time.time() - tl)
            eta = (a.steps - step - 1) / max(rate, 1e-9)
            log(
                f"step {step + 1}/{a.steps} loss {h[0]:.3f} (heat {h[1]:.3f} L1 {h[2]:.3f} giou {h[3]:.3f}) "
                f"lr {lr_at(step):.2e} {rate:.2f} it/s eta {eta / 60:.1f} min"
            )
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    note = (
        f"uavtune tiny UAV detector: python -m uavtune.train.detector --seed {a.seed} --steps {a.steps} "
        f"--scenes {a.scenes} --frames {a.frames} --real {a.real} --negatives {a.negatives:g} "
        f"--real-every {a.real_every} --batch {a.batch} --lr {a.lr} "
        f"--crop {a.crop[0]} {a.crop[1]} --target-crop {a.target_crop:g} --stride {a.stride} "
        f"--min-box {a.min_box[0]:g} {a.min_box[1]:g} --ring-share {a.ring_share:g}"
        + (f" --classes {a.classes}" if a.classes != 1 else "")
        + (f" --l1 {a.l1:g}" if a.l1 != L1_WEIGHT else "")
        + (f" --real-box-weight {a.real_box_weight:g}" if a.real_box_weight != 1.0 else "")  # 1.0: left out
        + (f" --hard-negative-weight {a.hard_negative_weight:g}" if a.hard_negative_weight != 1.0 else "")
        + (f" --ignore-small {a.ignore_small}" if a.ignore_small else "")
        + (f" --real-distractors {a.real_distractors:g}" if a.real_distractors else "")
        + (f" --far-share {a.far_share:g} --far-lowest {a.far_lowest:g}" if a.far_share else "")
        + (f" --far-ignore {a.far_ignore}" if a.far_ignore else "")
        + (f" --far-on {a.far_on}" if a.far_share and a.far_on != "all" else "")
        + "; "
        f"trained {done} steps; torch {torch.__version__}"
    )  # no wall time: a rerun gives the same bytes
    export_onnx(net, Export, out, note, a.stride, a.classes)
    log(f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB) after {(time.time() - t0) / 60:.1f} min; {note}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
