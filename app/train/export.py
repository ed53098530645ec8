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
    import onnx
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
    m = onnx.load(str(tmp))
    md = dict(METADATA, strides=[stride], note=note, names=METADATA["names"][:nc])
    if nc == 1:  # one class: nothing competes with "uav"
        md.pop("uav_classes")
    del m.metadata_props[:]
    for k, v in (("uavtune", json.dumps(md)), ("description", "uavtune tiny UAV detector (uavtune.train.detector)")):
        p = m.metadata_props.add()
        p.key, p.value = k, v
    m.producer_name = "uavtune.train.detector"
    m.producer_version = ""
    onnx.save(m, str(out))
    tmp.unlink(missing_ok=True)
