"""What a recording logs as the picture.

Video. For a video source whose codec Rerun decodes (H.264, H.265, AV1, VP9; in an MP4
container: Rerun's ``AssetVideo`` accepts only MP4 and refuses WebM/Matroska), ``video=
"auto"`` logs the file's bytes once as a static ``AssetVideo`` and one ``VideoFrameReference``
per frame (at the container's own presentation time of that frame) instead of re-encoding it.
Anything else (the bundled mp4v samples, WebM) is logged as JPEG. The check is
the fourcc OpenCV reports, confirmed by letting Rerun parse the container.

JPEG files. For an image folder, ``video="auto"`` logs each JPEG file's own bytes as the
``EncodedImage`` (image mode ``"files"``): no second encoding, no second loss of quality, and the
recording holds the frames at the size the camera wrote them. ``jpeg_quality`` then applies only
to the folder's other images (PNG, ...), which are encoded. A JPEG whose EXIF orientation is not
"normal" is encoded too: OpenCV decodes it turned upright for the pipeline, and the overlay must
lie on the picture as the pipeline saw it. ``video="jpeg"`` re-encodes every frame.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from uavtune.io.files import opencv_path
from uavtune.record.columns import (
    _rr,
)

#: fourccs (as OpenCV reports them) of codecs the Rerun viewer decodes from an MP4 AssetVideo
RERUN_VIDEO_FOURCCS = {
    "avc1": "H.264",
    "avc3": "H.264",
    "h264": "H.264",
    "H264": "H.264",
    "x264": "H.264",
    "X264": "H.264",
    "hev1": "H.265",
    "hvc1": "H.265",
    "hevc": "H.265",
    "HEVC": "H.265",
    "h265": "H.265",
    "H265": "H.265",
    "av01": "AV1",
    "AV01": "AV1",
    "vp09": "VP9",
    "VP90": "VP9",
    "vp90": "VP9",
}


MP4_SUFFIXES = (".mp4", ".m4v", ".mov")


def video_fourcc(path: str) -> str | None:
    cap = cv2.VideoCapture(opencv_path(path))
    try:
        if not cap.isOpened():
            return None
        v = int(cap.get(cv2.CAP_PROP_FOURCC))
    finally:
        cap.release()
    if v <= 0:
        return None
    return bytes((v >> (8 * i)) & 0xFF for i in range(4)).decode("latin-1")


def probe_video(path: str) -> tuple[bool, str, Any]:
    """(usable as AssetVideo, why, (asset, frame timestamps in ns) or None)."""
    rr = _rr()
    fcc = video_fourcc(path)
    codec = RERUN_VIDEO_FOURCCS.get(fcc or "")
    if codec is None:
        return False, f"codec {fcc!r} is not one Rerun decodes (H.264, H.265, AV1, VP9)", None
    if Path(path).suffix.lower() not in MP4_SUFFIXES:
        return False, f"{codec} in a {Path(path).suffix or 'suffix-less'} container (Rerun reads MP4 only)", None
    try:
        asset = rr.AssetVideo(path=str(path))
        ts = np.asarray(asset.read_frame_timestamps_nanos(), np.int64)
    except Exception as e:  # rerun reports unsupported codecs/containers as RuntimeError
        return False, f"Rerun cannot read the video ({str(e).splitlines()[0]})", None
    if len(ts) == 0:
        return False, "Rerun finds no frames in the video", None
    return True, f"{codec} ({fcc}) referenced as AssetVideo", (asset, ts)


def jpeg_orientation(data: bytes | np.ndarray) -> int | None:
    """The EXIF orientation (1..8) of a JPEG file's bytes, 1 when it has none, None when the
    bytes are not a JPEG (no SOI marker or broken segments before the image data)."""
    b = bytes(data[: 65536 + 4096]) if not isinstance(data, bytes) else data[: 65536 + 4096]
    if len(b) < 4 or b[0] != 0xFF or b[1] != 0xD8:
        return None
    i = 2
    while i + 4 <= len(b):
        if b[i] != 0xFF:
            return None
        marker = b[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in (0xD9, 0xDA):  # EOI / start of scan: no EXIF before the image data
            return 1
        n = int.from_bytes(b[i + 2 : i + 4], "big")
        if n < 2:
            return None
        seg = b[i + 4 : i + 2 + n]
        if marker == 0xE1 and seg[:6] == b"Exif\0\0" and len(seg) >= 14:
            t = seg[6:]
            order = "little" if t[:2] == b"II" else "big" if t[:2] == b"MM" else None
            if order is None:
                return 1
            ifd = int.from_bytes(t[4:8], order)
            if ifd + 2 > len(t):
                return 1
            for k in range(int.from_bytes(t[ifd : ifd + 2], order)):
                e = ifd + 2 + 12 * k
                if e + 12 > len(t):
                    break
                if int.from_bytes(t[e : e + 2], order) == 0x0112:
                    v = int.from_bytes(t[e + 8 : e + 10], order)
                    return v if 1 <= v <= 8 else 1
            return 1
        i += 2 + n
    return 1
