"""Train the patch verifier (uavtune.pipelines.neighbours.verifier): is this detection a UAV?

    python -m uavtune.train.verifier --out uav_verifier.onnx [--seed 0] [--render-cache DIR]

The verifier is taught on what the detector it sits behind actually reports. The bundled detector
runs over every ``--every``-th frame of the training split's CC0 clips (uavtune.train.splits) and over
the generated formation scenes of the detector's own recipe, at the tracker's low threshold
(``--confidence``, 0.1: every box that can continue a track); each box becomes a patch (the
frame around it at the frame's own resolution, uavtune.pipelines.neighbours.verifier) with a
label: **UAV** when its centre lies on a labelled drone (the centre rule of
uavtune.pipelines.neighbours.matching) or on a generated quadcopter's truth box, **not a UAV**
otherwise: the detector's boxes on the birds, aeroplanes and helicopters of their clips, on
clutter anywhere (twigs, tree lines, clouds, the generated scenes' bird-like blobs), and on
**generated aircraft**: every ``--aircraft-every``-th training frame (3; from the second) gets
a procedural aeroplane or helicopter pasted in (uavtune.synth.aircraft: any heading, bank and
view from below, 6-120 px, many liveries), and the detector's boxes on it are negatives. The
labelled clips hold about a dozen aeroplanes and a dozen helicopters; the generated ones give the
verifier thousands of airframes, colours and views, so that it learns what an aircraft is rather
than what those few look like. Each batch is drawn by group (``GROUPS``): UAVs 0.5 (real 0.3,
generated 0.2) against a tenth each of the drone clips' clutter, the bird, aeroplane and
helicopter clips, the generated clutter and the generated aircraft, and the far views' drones 0.15
(below; shares normalised: UAVs are 0.65 / 1.25 of a batch), so that the few aircraft clips weigh
as much as the many frames of clutter.

**Far views** (``--far-every``, 3): every third training frame (from the third) is also shown
farther away: it and frames spread over the rest of its clip, shrunk by a scale between 0.3 and
0.75 (``--far-scale``; area average) and laid side by side in one frame of the clip's size
(uavtune.train.augment.far_view). The detector's boxes on them are cut like the others: the
shrunk drones are UAVs (group ``uav_far``, 0.15, beside ``uav_real``'s near ones), the shrunk
birds, aircraft and clutter join their clip's groups. The clips hold few drones of a few pixels
(and many small generated aircraft, all negatives), so without them a far drone against the sky
is taken for an aircraft; with them it is seen as it is, a drone of the same clips from farther.

**Three networks** (``--members``, 3) are trained on the same patches from their own seeds and
exported as one file whose P(UAV) is the mean of theirs (``--each`` also writes each alone): one
network's false UAVs sit on a few whole clips, and which ones changes with the seed (one takes an
aeroplane clip for drones, another a helicopter clip); the mean holds fewer of them.

Options measured on the validation split (the model card, docs/detector.md, has the figures):
``--contexts 1.25,3`` stacks a second, wider patch on the first; ``--aircraft-every 0`` leaves the
generated aircraft out; ``--far-every 0`` the far views; ``--drones-every N`` also pastes a
**generated quadcopter**, drawn and pasted exactly as the aircraft are (``--drones-px`` its sizes),
into every N-th frame (from the third) as a UAV, so that "drawn and pasted" does not itself mean
"not a UAV" and small drones of every colour are seen (group ``uav_pasted``, 0.1). Off by default:
it gives far drones back and lets large helicopters in, and the validation split cannot tell it
from the recipe without it (the model card has the figures).

``--clips train+val`` learns from the validation split's clips too (which then no longer measure
it): more clips removed false UAVs on unseen birds, and moved them on unseen aeroplanes either way;
the training split alone is the recipe.

``--photometric full`` adds camera noise to the patches' augmentation (a colour cast, a slight blur,
noise): it judged far drones better and let a helicopter clip of the validation split in at every
threshold that keeps recall; off by default (gain and gamma only, the recipe).

The network: five 3x3 conv-BN-ReLU layers (16-32-48-64-64 channels, stride 2 in the second to
fourth), global average pooling and a linear layer, on 32x32 patches normalised inside the graph
(each patch's own mean and spread, so exposure and the camera's gain do not count); about 84 k
parameters, 330 KB a network (1 MB for the three). Training: AdamW, warm-up then cosine learning
rate, batch 256, random views of 40-px patches (a scale within 15 % of the verifier's, a shift up
to the margin, flips), gain and gamma. Every random choice comes from ``--seed`` and PyTorch runs
deterministically, so the same command gives the same file on the same machine and PyTorch build.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from uavtune.pipelines.neighbours.layouts import iou_matrix
from uavtune.pipelines.neighbours.matching import match_centres
from uavtune.pipelines.neighbours.verifier import scale_patches
from uavtune.resources import default_model, default_verifier
from uavtune.synth.aircraft import SIZES_PX
from uavtune.train.export import finish_onnx, start_torch, timed_log
from uavtune.train.recipe import DRONES_DIR

#: patches are cut at STORE px and context STORE / PATCH times the verifier's: a random PATCH-px
#: crop of them is the verifier's patch shifted by up to (STORE - PATCH) / 2 px
PATCH, STORE = 32, 40
#: the scales the verifier looks at (times the box's longer side): one, tight enough to resolve a
#: drone of a few pixels (a second, wider one was measured and not taken: the model card)
CONTEXTS, MIN_SIDE = (1.25,), 16.0
#: the detector's threshold the patches are cut at: the Kalman tracker's low stage (every box that
#: may continue a track is scored at inference)
CONFIDENCE = 0.1
#: the scales a clip's frames are shrunk to when shown farther away (``--far-every``)
FAR_SCALE = (0.3, 0.75)


def meta(contexts: tuple[float, ...]) -> dict:
    """The patch settings the export writes into the model (what the app's loader reads)."""
    return {"patch": PATCH, "context": list(contexts), "min_side_px": MIN_SIDE}


def _cut(img: np.ndarray, boxes: np.ndarray, contexts: tuple[float, ...]) -> np.ndarray:
    s = STORE / PATCH
    cut = scale_patches(img, boxes, STORE, tuple(c * s for c in contexts), MIN_SIDE * s)
    return np.clip(cut, 0, 255).astype(np.uint8)


def label_boxes(boxes: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """1 for a box whose centre is on a truth box (one box per truth box, the closest), else 0."""
    y = np.zeros(len(boxes), np.int64)
    for n, _ in match_centres(boxes, truth):
        y[n] = 1
    return y


def clip_patches(
    detector,
    videos,
    every: int,
    confidence: float,
    contexts=CONTEXTS,
    data_dir: Path = DRONES_DIR,
    log=print,
    aircraft_every: int = 0,
    seed: int = 0,
    aircraft_px: tuple[float, float] = SIZES_PX,
    drones_every: int = 0,
    drones_px: tuple[float, float] = SIZES_PX,
    far_every: int = 0,
    far_scale: tuple[float, float] = FAR_SCALE,
):
    """Patches of the detector's boxes on CC0 clips: (patches, labels, index of the clip in
    ``videos``, patches of generated aircraft, patches of generated quadcopters, whether a patch of
    the first results is of a far view). With
    ``aircraft_every`` N, every N-th frame (from the second) also gets a generated aeroplane or
    helicopter pasted in (uavtune.synth.aircraft), and the detector's boxes on it are cut as the
    fourth result (all not UAVs); with ``drones_every`` M, every M-th frame (from the third) a
    generated quadcopter drawn the same way, its boxes the fifth result (all UAVs). With
    ``far_every`` F, every F-th frame (from the third) is also shown farther away: it and frames
    spread over the rest of the clip, shrunk by a scale drawn from ``far_scale`` and laid side by
    side in one frame (uavtune.train.augment.far_view), whose boxes join the first results under
    the clip's index (a shrunk drone a UAV, a shrunk bird or aircraft not) and are marked in the
    sixth."""
    from uavtune.synth.aircraft import paste_aircraft
    from uavtune.train.augment import far_tiles, far_view
    from uavtune.train.data import labelled_clips

    P, Y, C, A, Q, F = [], [], [], [], [], []
    t = time.time()
    for k, _name, fr, lab, drone in labelled_clips(videos, data_dir):
        rng = np.random.default_rng([seed, 11, k])
        pasted = [(i, None, A) for i in (range(1, len(fr), aircraft_every) if aircraft_every else ())]
        pasted += [(i, "quadcopter", Q) for i in (range(2, len(fr), drones_every) if drones_every else ())]
        for i, kind, into in sorted(pasted, key=lambda x: x[0]):
            img = fr[i].copy()
            box = paste_aircraft(img, rng, kind, sizes=drones_px if kind == "quadcopter" else aircraft_px)
            label = lab[i] if i < len(lab) else np.zeros((0, 4))
            if not (box[2] > box[0]) or (len(label) and iou_matrix(box, label).any()):
                continue  # nothing drawn, or drawn over the clip's own drone / bird / aircraft
            det = detector.detect(img, confidence=confidence, nms_iou=0.45)
            on = label_boxes(det.boxes, box.reshape(1, 4) - 0.5).astype(bool) if len(det) else []
            if np.any(on):
                into.append(_cut(img, det.boxes[on], contexts))
        views = [(fr[i], lab[i] if i < len(lab) else np.zeros((0, 4))) for i in range(0, len(fr), every)]
        n_near = len(views)
        for i in range(2, len(fr), far_every) if far_every else ():
            s = float(np.exp(rng.uniform(np.log(far_scale[0]), np.log(far_scale[1]))))
            _, _, across, down = far_tiles(fr[i].shape, s)
            m = across * down
            picks = [(i + j * max(len(fr) // m, 1)) % len(fr) for j in range(m)]
            img, boxes = far_view(
                [fr[j] for j in picks], [lab[j] if j < len(lab) else np.zeros((0, 4)) for j in picks], s
            )
            views.append((img, boxes))
        for n_view, (img, label) in enumerate(views):
            det = detector.detect(img, confidence=confidence, nms_iou=0.45)
            if not len(det):
                continue
            truth = label - 0.5 if drone else np.zeros((0, 4))  # labels: edges -> centres
            P.append(_cut(img, det.boxes, contexts))
            Y.append(label_boxes(det.boxes, truth))
            C.append(np.full(len(det), k))
            F.append(np.full(len(det), n_view >= n_near))
        if (k + 1) % 10 == 0 or k + 1 == len(videos):
            n, pos = sum(len(y) for y in Y), sum(int(y.sum()) for y in Y)
            air = f", {sum(len(a) for a in A)} on generated aircraft" if aircraft_every else ""
            air += f", {sum(len(q) for q in Q)} on generated quadcopters" if drones_every else ""
            log(f"  {k + 1}/{len(videos)} clips: {n} patches, {pos} on drones{air} ({time.time() - t:.0f} s)")
    none = np.zeros((0, 3 * len(contexts), STORE, STORE), np.uint8)
    air = np.concatenate(A) if A else none
    quad = np.concatenate(Q) if Q else none
    if not Y:
        return none, np.zeros(0, np.int64), np.zeros(0, np.int64), air, quad, np.zeros(0, bool)
    return np.concatenate(P), np.concatenate(Y), np.concatenate(C), air, quad, np.concatenate(F)


def scene_patches(detector, imgs, boxes, confidence: float, contexts=CONTEXTS):
    """Patches of the detector's boxes on generated scenes (truth boxes in pixel edges): (patches, labels)."""
    P, Y = [], []
    for img, b in zip(imgs, boxes, strict=True):
        det = detector.detect(img, confidence=confidence, nms_iou=0.45)
        if not len(det):
            continue
        P.append(_cut(img, det.boxes, contexts))
        Y.append(label_boxes(det.boxes, np.asarray(b, float).reshape(-1, 4) - 0.5))
    return np.concatenate(P), np.concatenate(Y)


# -- the network ----------------------------------------------------------------------------------
def make_net(torch, scales: int = len(CONTEXTS)):
    nn = torch.nn

    def block(cin, cout, stride):
        return [nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True)]

    class Net(nn.Module):
        def __init__(self):
            super().__init__()
            self.body = nn.Sequential(
                *block(3 * scales, 16, 1), *block(16, 32, 2), *block(32, 48, 2), *block(48, 64, 2), *block(64, 64, 1)
            )
            self.fc = nn.Linear(64, 1)

        def forward(self, x):  # x: normalised patches
            return self.fc(self.body(x).mean(dim=(2, 3))).squeeze(1)

    class Export(nn.Module):
        """BGR 0-255 patches in, P(UAV) out: the normalisation is part of the graph; an ensemble's
        P is the mean of its members'."""

        def __init__(self, nets):
            super().__init__()
            self.nets = nn.ModuleList(nets if isinstance(nets, list) else [nets])

        def forward(self, patches):
            x = normalise(torch, patches)
            if len(self.nets) == 1:
                return torch.sigmoid(self.nets[0](x))
            return torch.stack([torch.sigmoid(n(x)) for n in self.nets]).mean(dim=0)

    return Net, Export


def normalise(torch, x):
    """Each scale of each patch (three channels) to zero mean and unit spread over its pixels and
    channels (a floor of 4 grey levels keeps a flat patch of sky from being blown up into noise)."""
    n, c, h, w = x.shape
    v = x.reshape(n, c // 3, 3, h, w)
    m = v.mean(dim=(2, 3, 4), keepdim=True)
    s = v.std(dim=(2, 3, 4), keepdim=True).clamp(min=4.0)
    return ((v - m) / s).reshape(n, c, h, w)


#: the photometric augmentations of ``--photometric``: "gain" (gain and gamma, the recipe) and "full"
PHOTOMETRIC = ("gain", "full")
#: ``--photometric full`` (measured, not the recipe): a colour cast of up to this factor per channel
#: (log-uniform, +-15 %), a slight blur on this share of the patches, and Gaussian noise of up to
#: this many grey levels
CAST, BLUR_SHARE, NOISE = 0.15, 0.3, 6.0


def augment(torch, x, g, contexts=CONTEXTS, photometric: str = "gain"):
    """Random views of STORE-px patches at PATCH px: a scale within +-15 % of the verifier's, a shift
    of up to the margin the STORE-px patch leaves, a horizontal flip; then gain and gamma
    (x: float 0-255, [N, 3 K, STORE, STORE]). Every scale of a patch gets the same view: the same
    zoom and flip, and the same shift in frame pixels (a smaller one in a wider patch's units).
    ``photometric`` "gain" (the recipe) stops there; "full" adds :func:`camera_noise`."""
    if photometric not in PHOTOMETRIC:
        raise ValueError(f"photometric {photometric!r}: expected one of {', '.join(PHOTOMETRIC)}")
    F = torch.nn.functional
    n = x.shape[0]
    u = torch.rand(n, 6, generator=g)
    f = (PATCH / STORE) * torch.exp((u[:, 0] - 0.5) * 0.3)  # the view's share of the stored side
    f = f.clamp(max=1.0)
    tx, ty = (2 * u[:, 1] - 1) * (1 - f), (2 * u[:, 2] - 1) * (1 - f)
    sx = torch.where(u[:, 3] < 0.5, -f, f)
    views = []
    for k, c in enumerate(contexts):
        r = contexts[0] / c
        theta = torch.zeros(n, 2, 3)
        theta[:, 0, 0], theta[:, 0, 2], theta[:, 1, 1], theta[:, 1, 2] = sx, tx * r, f, ty * r
        grid = F.affine_grid(theta, (n, 3, PATCH, PATCH), align_corners=False)
        xk = x[:, 3 * k : 3 * k + 3]
        views.append(F.grid_sample(xk, grid, mode="bilinear", padding_mode="border", align_corners=False))
    x = torch.cat(views, dim=1)
    gain = torch.exp((u[:, 4] - 0.5) * 0.6).view(n, 1, 1, 1)
    gamma = torch.exp((u[:, 5] - 0.5) * 0.6).view(n, 1, 1, 1)
    x = (255.0 * (x / 255.0).clamp(0, 1) ** gamma * gain).clamp(0, 255)
    return x if photometric == "gain" else camera_noise(torch, x, g)


def camera_noise(torch, x, g):
    """What another camera, lens or light does to a patch: a colour cast (each channel's gain within
    CAST), on BLUR_SHARE of them a [1 2 1] blur, and Gaussian noise with a spread drawn from 0 to
    NOISE grey levels (x: float 0-255, [N, C, S, S])."""
    F = torch.nn.functional
    n, c = x.shape[:2]
    u = torch.rand(n, 2, generator=g)
    cast = torch.exp((torch.rand(n, 3, generator=g) - 0.5) * 2 * CAST).repeat(1, c // 3).view(n, c, 1, 1)
    x = x * cast
    k = torch.tensor([0.25, 0.5, 0.25])
    kernel = (k[:, None] * k[None, :]).view(1, 1, 3, 3).repeat(c, 1, 1, 1)
    blurred = F.conv2d(F.pad(x, (1, 1, 1, 1), mode="replicate"), kernel, groups=c)
    m = (u[:, 0] < BLUR_SHARE).view(n, 1, 1, 1).float()
    x = m * blurred + (1 - m) * x
    x = x + torch.randn(x.shape, generator=g) * (u[:, 1] * NOISE).view(n, 1, 1, 1)
    return x.clamp(0, 255)


def centre_view(torch, x):
    """The verifier's own patch: the central PATCH px of STORE-px patches, resampled to scale."""
    F = torch.nn.functional
    n = x.shape[0]
    theta = torch.zeros(n, 2, 3)
    theta[:, 0, 0] = theta[:, 1, 1] = PATCH / STORE
    grid = F.affine_grid(theta, (n, x.shape[1], PATCH, PATCH), align_corners=False)
    return F.grid_sample(x, grid, mode="bilinear", padding_mode="border", align_corners=False)


#: the share of each batch per group of patches: half UAVs (real and generated), half not, spread
#: over where the detector's false boxes come from
GROUPS = {
    "uav_real": 0.30,
    "uav_far": 0.15,  # with --far-every: the drones of the far views (their other boxes join their clip's groups)
    "uav_generated": 0.20,
    "clutter_drone_clips": 0.10,
    "bird_clips": 0.10,
    "airplane_clips": 0.10,
    "helicopter_clips": 0.10,
    "clutter_generated": 0.10,
    "aircraft_generated": 0.10,  # with --aircraft-every and --far-every (the defaults): UAVs 0.65 / 1.25 of a batch
    "uav_pasted": 0.10,  # with --drones-every: UAVs are then 0.6 / 1.2 of a batch, half
}


def groups_of(
    y_real, cls_real, y_gen, n_aircraft: int = 0, n_quad: int = 0, far: np.ndarray | None = None
) -> dict[str, np.ndarray]:
    """Indices of each group in the concatenation [real patches, generated patches, generated
    aircraft patches, generated quadcopter patches]; ``far`` marks the real patches of far views."""
    n = len(y_real)
    far = np.zeros(n, bool) if far is None else np.asarray(far, bool)
    out = {
        "uav_real": np.flatnonzero((y_real == 1) & ~far),
        "uav_far": np.flatnonzero((y_real == 1) & far),
        "uav_generated": n + np.flatnonzero(y_gen == 1),
        "clutter_drone_clips": np.flatnonzero((y_real == 0) & (cls_real == "drone")),
        "bird_clips": np.flatnonzero(cls_real == "bird"),
        "airplane_clips": np.flatnonzero(cls_real == "airplane"),
        "helicopter_clips": np.flatnonzero(cls_real == "helicopter"),
        "clutter_generated": n + np.flatnonzero(y_gen == 0),
        "aircraft_generated": n + len(y_gen) + np.arange(n_aircraft),
        "uav_pasted": n + len(y_gen) + n_aircraft + np.arange(n_quad),
    }
    return {k: v for k, v in out.items() if len(v)}


def train(
    torch,
    patches,
    labels,
    groups,
    *,
    steps,
    batch,
    lr,
    seed,
    contexts=CONTEXTS,
    member=0,
    log=print,
    deadline=None,
    photometric: str = "gain",
):
    """One network. ``member`` k > 0 of an ensemble starts from its own weights and draws its own
    batches and views (seeded by ``seed`` and k); member 0 is the network of ``seed`` alone."""
    Net, _ = make_net(torch, len(contexts))
    if member:
        torch.manual_seed(seed + 1000 * member)
    net = Net()
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=1e-4)
    rng = np.random.default_rng([seed, 7] if member == 0 else [seed, 7, member])
    g = torch.Generator().manual_seed(seed + 1000 * member)
    names = list(groups)
    share = np.array([GROUPS[k] for k in names])
    share /= share.sum()
    x_all = torch.from_numpy(patches)
    y_all = torch.from_numpy(labels.astype(np.float32))
    t0 = time.time()
    net.train()
    for i in range(steps):
        k = rng.multinomial(batch, share)
        idx = np.concatenate([rng.choice(groups[nm], size=c) for nm, c in zip(names, k, strict=True) if c])
        x = augment(torch, x_all[idx].float(), g, contexts, photometric)
        y = y_all[idx]
        for pg in opt.param_groups:
            pg["lr"] = lr * (min(1.0, (i + 1) / 200) * 0.5 * (1 + np.cos(np.pi * i / steps)))
        loss = torch.nn.functional.binary_cross_entropy_with_logits(net(normalise(torch, x)), y)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if (i + 1) % 250 == 0 or i + 1 == steps:
            el = time.time() - t0
            left = el * (steps - i - 1) / (i + 1)
            log(f"  step {i + 1}/{steps}  loss {loss.item():.4f}  {(i + 1) / el:.1f} steps/s, {left:.0f} s left")
        if deadline is not None and time.time() > deadline:
            log(f"  stopped at step {i + 1}: --minutes reached (the result now depends on this machine's speed)")
            break
    net.eval()
    return net


def predict(torch, nets, patches, batch: int = 1024) -> np.ndarray:
    """P(UAV) of the verifier's own views of STORE-px patches: the mean over the ensemble ``nets``
    (one network or a list)."""
    nets = nets if isinstance(nets, list) else [nets]
    out = []
    with torch.no_grad():
        for i in range(0, len(patches), batch):
            x = normalise(torch, centre_view(torch, torch.from_numpy(patches[i : i + batch]).float()))
            out.append(torch.stack([torch.sigmoid(n(x)) for n in nets]).mean(dim=0).numpy())
    return np.concatenate(out) if out else np.zeros(0)


def export(torch, nets, out: Path, note: str, contexts=CONTEXTS) -> None:
    """The verifier (one network or an ensemble's list) as ONNX (dynamic batch) with its patch
    settings in the metadata, written through a temporary file beside ``out``."""
    _, Export = make_net(torch, len(contexts))
    ex = Export(nets).eval()
    tmp = out.with_suffix(".tmp.onnx")
    torch.onnx.export(
        ex,
        (torch.zeros(2, 3 * len(contexts), PATCH, PATCH),),
        str(tmp),
        input_names=["patches"],
        output_names=["p_uav"],
        dynamic_axes={"patches": {0: "n"}, "p_uav": {0: "n"}},
        opset_version=17,
        dynamo=False,
        do_constant_folding=True,
    )
    props = (
        ("uavtune_verifier", json.dumps(dict(meta(contexts), note=note))),
        ("description", "uavtune patch verifier: P(UAV) of a detection (uavtune.train.verifier)"),
    )
    finish_onnx(tmp, out, props, "uavtune.train.verifier")


def training_clips(which: str, data_dir: Path = DRONES_DIR) -> list[str]:
    """The labelled clips of ``which`` ("train" or "train+val"), each split's in name order; never the test split's."""
    from uavtune.train import splits

    parts = which.split("+")
    if "test" in parts:
        raise ValueError(f"clips {which!r}: the test split is never learnt from")
    return [v for split in parts for v in splits.videos(split, data_dir=data_dir)]


def _floats(v: str) -> tuple[float, ...]:
    """A comma-separated list of positive numbers (an option's value)."""
    try:
        out = tuple(float(c) for c in v.split(","))
    except ValueError:
        out = ()
    if not out or min(out) <= 0:
        raise argparse.ArgumentTypeError(f"{v!r}: expected positive numbers separated by commas")
    return out


def _size_range(v: str) -> tuple[float, float]:
    """The smallest and largest size in px, ``MIN,MAX`` (an option's value)."""
    out = _floats(v)
    if len(out) != 2 or out[0] > out[1]:
        raise argparse.ArgumentTypeError(f"{v!r}: expected the smallest and the largest size in px, e.g. 6,120")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m uavtune.train.verifier", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(default_verifier()))
    ap.add_argument("--detector", default=str(default_model()), help="the detector whose boxes it learns to judge")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=4000, help="optimiser steps (the schedule; reproducible)")
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--lr", type=float, default=3e-3)
    ap.add_argument("--every", type=int, default=3, help="every N-th frame of each training clip")
    ap.add_argument("--confidence", type=float, default=CONFIDENCE, help="the detector threshold boxes are cut at")
    ap.add_argument("--scenes", type=int, default=600, help="generated scenes (the detector recipe's, --frames each)")
    ap.add_argument("--frames", type=int, default=6)
    ap.add_argument(
        "--contexts",
        type=_floats,
        default=CONTEXTS,
        help="the patch scales, times the box's longer side, comma-separated (default %(default)s)",
    )
    ap.add_argument(
        "--members",
        type=int,
        default=3,
        help="networks trained on the same patches from their own seeds; the verifier's P is their mean",
    )
    ap.add_argument("--each", action="store_true", help="also write each member alone (to measure their spread)")
    ap.add_argument(
        "--aircraft-every",
        type=int,
        default=3,
        help="paste a generated aeroplane or helicopter into every N-th training frame as a negative (0 = none)",
    )
    ap.add_argument(
        "--drones-every",
        type=int,
        default=0,
        help="paste a generated quadcopter (drawn like the aircraft) into every N-th training frame as a UAV (0: none)",
    )
    ap.add_argument(
        "--aircraft-px",
        type=_size_range,
        default=SIZES_PX,
        help="the generated aircraft's longest side, smallest and largest px (default %(default)s)",
    )
    ap.add_argument(
        "--drones-px",
        type=_size_range,
        default=SIZES_PX,
        help="the generated quadcopters' longest side, smallest and largest px (default %(default)s)",
    )
    ap.add_argument(
        "--far-every",
        type=int,
        default=3,
        help="also show every N-th training frame farther away (shrunk and tiled with frames of its clip; 0: none)",
    )
    ap.add_argument(
        "--far-scale",
        type=_floats,
        default=FAR_SCALE,
        help="the smallest and largest scale of those far views (default %(default)s)",
    )
    ap.add_argument(
        "--photometric",
        choices=PHOTOMETRIC,
        default=PHOTOMETRIC[0],
        help="the patches' photometric augmentation: gain and gamma, or (full) also a colour cast, a slight blur "
        "and noise (default %(default)s; full was measured and not taken, see the model card)",
    )
    ap.add_argument(
        "--clips",
        choices=("train", "train+val"),
        default="train",
        help="the labelled clips it learns from: the training split, or it and the validation split (which then "
        "no longer measures it)",
    )
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--minutes", type=float, default=60.0, help="wall-time cap (stops early; then machine-dependent)")
    ap.add_argument(
        "--render-cache",
        metavar="DIR",
        help="the generated scenes' cache of uavtune.train.detector (the same files; made when missing)",
    )
    a = ap.parse_args(argv)
    t0 = time.time()

    log = timed_log(t0)
    torch = start_torch(a.seed, a.threads)
    if torch is None:
        return 2
    from uavtune.pipelines.neighbours.detector import Detector
    from uavtune.train import splits
    from uavtune.train.detector import generated_scenes

    videos = training_clips(a.clips)
    if not videos:
        print(f"no labelled clips in {DRONES_DIR}: set UAVTUNE_DATA to the public data folder", file=sys.stderr)
        return 2
    det = Detector(a.detector, threads=a.threads)
    log(f"the detector's boxes (>= {a.confidence:g}) on one frame in {a.every} of {len(videos)} training clips")
    p_real, y_real, c_real, p_air, p_quad, far = clip_patches(
        det,
        videos,
        a.every,
        a.confidence,
        a.contexts,
        log=log,
        aircraft_every=a.aircraft_every,
        seed=a.seed,
        aircraft_px=a.aircraft_px,
        drones_every=a.drones_every,
        drones_px=a.drones_px,
        far_every=a.far_every,
        far_scale=a.far_scale,
    )
    cls_real = np.array([splits.video_class(v) for v in videos])[c_real]
    g_imgs, g_boxes = generated_scenes(a.seed, a.scenes, a.frames, a.render_cache, log)
    p_gen, y_gen = scene_patches(det, g_imgs, g_boxes, a.confidence, a.contexts)
    del g_imgs
    groups = groups_of(y_real, cls_real, y_gen, len(p_air), len(p_quad), far)
    log("patches: " + ", ".join(f"{k} {len(v)}" for k, v in groups.items()))
    patches = np.concatenate([p_real, p_gen, p_air, p_quad])
    labels = np.concatenate([y_real, y_gen, np.zeros(len(p_air), np.int64), np.ones(len(p_quad), np.int64)])
    del p_real, p_gen, p_air, p_quad
    deadline = t0 + a.minutes * 60
    nets = []
    for k in range(a.members):
        if nets and time.time() > deadline:
            log(f"  --minutes reached: {len(nets)} of {a.members} members (the result now depends on this machine)")
            break
        if a.members > 1:
            log(f"member {k + 1}/{a.members}")
        nets.append(
            train(
                torch,
                patches,
                labels,
                groups,
                steps=a.steps,
                batch=a.batch,
                lr=a.lr,
                seed=a.seed,
                contexts=a.contexts,
                member=k,
                log=log,
                deadline=deadline,
                photometric=a.photometric,
            )
        )
    out = Path(a.out)
    skip = ("out", "render_cache", "detector", "threads", "each")
    if not a.drones_every:  # off: the command line as it reads without the option
        skip += ("drones_every", "drones_px")
    if not a.far_every:
        skip += ("far_every", "far_scale")
    if a.photometric == "gain":
        skip += ("photometric",)
    if a.clips == "train":
        skip += ("clips",)
    note = "python -m uavtune.train.verifier " + " ".join(
        f"--{k.replace('_', '-')} {','.join(f'{c:g}' for c in v) if isinstance(v, tuple) else v}"
        for k, v in vars(a).items()
        if k not in skip
    )
    export(torch, nets, out, note, a.contexts)
    log(f"wrote {out} ({out.stat().st_size / 1024:.0f} KB)")
    if a.each and len(nets) > 1:
        for k, net in enumerate(nets):
            one = out.with_name(f"{out.stem}.member{k}{out.suffix}")
            export(torch, net, one, f"{note} (member {k} alone)", a.contexts)
            log(f"wrote {one}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
