"""Neighbour UAVs (seeds/002 §4, §5): importing this package registers the ``neighbours`` pipeline.

Modules: ``detector`` (YOLO-family ONNX on onnxruntime), ``tracking`` (§4.2 filter, Kalman
tracker), ``geometry`` (§4.3 relative position, §5.3 transform), ``follower`` (§5.2), ``pipeline``.
"""
from .pipeline import NO_MODEL, NeighbourTrack, Neighbours, NeighboursResult, parse_classes  # noqa: F401
from .detector import Detections, Detector  # noqa: F401
