"""The ``runway`` pipeline (seeds/001): runway alignment by Harris corners, NCC matching,
RANSAC + normalized DLT homography, the synthetic-vision overlay geometry and epipolar geometry
between frames. Importing this package registers the pipeline."""
from .geometry import RunwaySpec, outline_problem
from .pipeline import PARAMS, RunwayAlignment, RunwayResult

__all__ = ["PARAMS", "RunwayAlignment", "RunwayResult", "RunwaySpec", "outline_problem"]
