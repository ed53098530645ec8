"""The fixed split of the drone-detection videos of Svanström et al. into train / validation / test.

The data set's clips are numbered in recording order, and consecutive clips were filmed minutes
apart at one site (drone clips 054-114 all share one field and tree line; their first frames differ
by less than 1 grey level on a 32x26 thumbnail). A split clip by clip would put near-copies of a
test clip into the training, so the unit of the split is a **block of five consecutive clips** of
one class (V_DRONE_001, _002, _004, _006, _007 are one block: numbers missing from the data set are
skipped). The blocks of each class are shuffled with a fixed seed and dealt out until the test and
the validation share each hold at least 20 % of the class's clips; the rest is training. Every class
is in every split. Sites still repeat across splits (five drone sites in all), so figures on the
test split are optimistic for footage from elsewhere.

* **train**: the detector's real training frames (uavtune.train.detector).
* **val**: where the app's confidence and the tracker's confirmation defaults are chosen
  (``python -m uavtune.benchmarks.detector_eval --split val``).
* **test**: what the figures in the model card are measured on; nothing is chosen on it.

The split depends only on the clip names, so adding clips to the folder moves no old clip across
splits unless it changes the block it falls in (a new clip shifts the later blocks of its class).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from uavtune.train.recipe import DRONES_DIR

SPLITS = ("train", "val", "test")
CLASSES = ("drone", "bird", "airplane", "helicopter")
#: the seed of the block shuffle; part of the recipe (another seed is another split)
SPLIT_SEED = 2021
#: consecutive clips of one class kept together
BLOCK = 5
#: least share of each class's clips in the test and in the validation split
HELD_SHARE = 0.2


def video_class(name: str) -> str:
    """'V_DRONE_013' -> 'drone' (the data set's naming: V_<CLASS>_<number>)."""
    parts = name.split("_")
    cls = parts[1].lower() if len(parts) == 3 and parts[0] == "V" else ""
    if cls not in CLASSES:
        raise ValueError(f"{name!r}: expected a clip name V_<DRONE|BIRD|AIRPLANE|HELICOPTER>_<number>")
    return cls


def split_of(names: list[str] | tuple[str, ...]) -> dict[str, str]:
    """Each clip name -> 'train', 'val' or 'test' (module docstring)."""
    by_class: dict[str, list[str]] = {}
    for n in sorted(set(names)):
        by_class.setdefault(video_class(n), []).append(n)
    out: dict[str, str] = {}
    for ci, cls in enumerate(CLASSES):
        clips = sorted(by_class.get(cls, []), key=lambda n: int(n.rsplit("_", 1)[1]))
        blocks = [clips[i : i + BLOCK] for i in range(0, len(clips), BLOCK)]
        order = np.random.default_rng([SPLIT_SEED, ci]).permutation(len(blocks))
        need = math.ceil(HELD_SHARE * len(clips))
        held = {"test": 0, "val": 0}
        for b in order:
            dest = next((s for s in ("test", "val") if held[s] < need), "train")
            if dest != "train":
                held[dest] += len(blocks[b])
            for n in blocks[b]:
                out[n] = dest
    return out


def clips(data_dir: Path = DRONES_DIR) -> list[str]:
    """The clip names in ``data_dir/videos`` that have a label file."""
    vids = data_dir / "videos"
    if not vids.is_dir():
        return []
    return sorted(p.stem for p in vids.glob("V_*.mp4") if (data_dir / "labels" / f"{p.stem}.csv").is_file())


def videos(split: str, classes: tuple[str, ...] = CLASSES, data_dir: Path = DRONES_DIR) -> list[str]:
    """The clips of ``split`` whose class is one of ``classes``, in name order."""
    if split not in SPLITS:
        raise ValueError(f"split {split!r}: expected one of {', '.join(SPLITS)}")
    names = clips(data_dir)
    s = split_of(names)
    return [n for n in names if s[n] == split and video_class(n) in classes]
