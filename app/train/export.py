"""The trained network as an ONNX file whose metadata declares its pre-processing and layout.

The graph is the decoded ``Export`` of uavtune.train.model (opset 17); the metadata key
``uavtune`` holds recipe.METADATA (with the model's stride and a ``note``: the command that made
it), so the loader needs no sidecar. The note holds no wall time: the same training gives the same
bytes.
"""

from __future__ import annotations

import json
from pathlib import Path

from uavtune.train.recipe import IN_H, IN_W, METADATA, STRIDE


def export_onnx(net, Export, out: Path, note: str, stride: int = STRIDE, nc: int = len(METADATA["names"])) -> None:
    """Write ``Export(net)`` to ``out`` (through a temporary file beside it) with the metadata."""
    import torch

    net.eval()
    ex = Export(net).eval()
    x = torch.zeros(1, 3, IN_H, IN_W)
    tmp = out.with_suffix(".tmp.onnx")
    torch.onnx.export(
        ex,
        (x,),
        str(tmp),
        input_names=["images"],
        output_names=["output0"],
        opset_version=17,
        dynamo=False,
        do_constant_folding=True,
    )
    md = dict(METADATA, strides=[stride], note=note, names=METADATA["names"][:nc])
    if nc == 1:  # one class: nothing competes with "uav"
        md.pop("uav_classes")
    props = (("uavtune", json.dumps(md)), ("description", "uavtune tiny UAV detector (uavtune.train.detector)"))
    finish_onnx(tmp, out, props, "uavtune.train.detector")


def finish_onnx(tmp: Path, out: Path, props, producer: str) -> None:
    """An exported ``tmp`` ONNX file with its metadata replaced by ``props`` ((key, value) pairs),
    its producer named (no version: the same training gives the same bytes), saved as ``out``."""
    import onnx

    m = onnx.load(str(tmp))
    del m.metadata_props[:]
    for k, v in props:
        p = m.metadata_props.add()
        p.key, p.value = k, v
    m.producer_name = producer
    m.producer_version = ""
    onnx.save(m, str(out))
    tmp.unlink(missing_ok=True)


def start_torch(seed: int, threads: int):
    """torch, seeded, on ``threads`` threads, with deterministic algorithms only; None (after saying
    how to install it) when torch is missing."""
    import sys

    try:
        import torch
    except ImportError:
        print("torch is not installed: pip install -e '.[train]'", file=sys.stderr)
        return None
    torch.manual_seed(seed)
    torch.set_num_threads(threads)
    torch.use_deterministic_algorithms(True)
    return torch


def timed_log(t0: float):
    """A log function that prints each line after the seconds since ``t0``."""
    import time

    def log(msg):
        print(f"[{time.time() - t0:7.1f}s] {msg}", flush=True)

    return log
