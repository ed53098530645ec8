"""Which flights a batch runs: files, folders searched recursively, or a manifest CSV.

A *flight* is one source with what belongs to it. Found beside a video ``X.ext`` in its folder:

- telemetry: ``X.SRT`` / ``X.srt`` (a DJI subtitle track), else ``telemetry.csv`` when the video
  is the only one in its folder (the layout the generators write);
- camera: ``camera.json`` / ``camera.yaml`` in the folder;
- truth: ``truth.csv`` when the video is the only one in its folder.

A folder of images with a ``source.json`` (``{"fps": N}``) is one flight; ``sample:NAME`` is the
bundled sample. A manifest is a CSV whose header names ``source`` and optionally ``telemetry``,
``camera``, ``altitude``, ``preset``, ``truth``: one flight a row, paths relative to the
manifest's folder. Each flight gets a name that is unique in the batch (its path below the input, ``/`` as ``__``;
a video alone in its folder is named by the folder), which is the name of its output folder.
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass
from pathlib import Path

from uavtune.errors import UserError
from uavtune.io.telemetry import MAX_ALTITUDE_M

VIDEO_SUFFIXES = (".mp4", ".mov", ".m4v", ".avi", ".mkv", ".webm", ".mpg", ".mpeg")
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp")
MANIFEST_COLUMNS = ("source", "telemetry", "camera", "altitude", "preset", "truth")


@dataclass(frozen=True)
class Flight:
    name: str
    source: str
    telemetry: str | None = None
    camera: str | None = None
    altitude: float | None = None
    preset: str | None = None
    truth: str | None = None


def _name(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text.replace("/", "__")).strip("._") or "flight"


def _videos_in(folder: Path) -> int:
    return sum(1 for p in folder.iterdir() if p.suffix.lower() in VIDEO_SUFFIXES and p.is_file())


def _video_flight(video: Path, root: Path, n_videos: int | None = None) -> Flight:
    """``n_videos``: how many videos the folder holds (counted here when not given)."""
    folder = video.parent
    alone = (_videos_in(folder) if n_videos is None else n_videos) == 1
    srt = next((folder / f"{video.stem}{s}" for s in (".SRT", ".srt") if (folder / f"{video.stem}{s}").is_file()), None)
    tel = srt or (folder / "telemetry.csv" if alone and (folder / "telemetry.csv").is_file() else None)
    cam = next((folder / n for n in ("camera.json", "camera.yaml") if (folder / n).is_file()), None)
    truth = folder / "truth.csv" if alone and (folder / "truth.csv").is_file() else None
    if video == root:
        rel = Path(video.stem)
    elif alone and folder != root:  # a flight's own folder (the generators' layout): named by the folder
        rel = folder.relative_to(root)
    else:
        rel = video.relative_to(root).with_suffix("")
    return Flight(
        _name(rel.as_posix()),
        str(video),
        telemetry=str(tel) if tel else None,
        camera=str(cam) if cam else None,
        truth=str(truth) if truth else None,
    )


def _image_folder(folder: Path) -> bool:
    return (folder / "source.json").is_file() and any(p.suffix.lower() in IMAGE_SUFFIXES for p in folder.iterdir())


def _search(folder: Path, root: Path, skip: Path | None, seen: set | None = None) -> list[Flight]:
    """The flights under ``folder``; each folder is searched once (``seen``: the folders already
    searched, resolved), so a link back to a folder above (a loop) or beside adds no flight twice."""
    seen = set() if seen is None else seen
    real = folder.resolve()
    if (skip is not None and real == skip) or real in seen:
        return []
    seen.add(real)
    if _image_folder(folder):
        rel = folder.relative_to(root).as_posix() if folder != root else folder.name
        cam = next((folder / n for n in ("camera.json", "camera.yaml") if (folder / n).is_file()), None)
        return [Flight(_name(rel), str(folder), camera=str(cam) if cam else None)]
    out: list[Flight] = []
    entries = sorted(p for p in folder.iterdir() if not p.name.startswith("."))
    videos = [p for p in entries if p.is_file() and p.suffix.lower() in VIDEO_SUFFIXES]
    for p in entries:
        if p.is_dir():
            out += _search(p, root, skip, seen)
        elif p in videos:
            out.append(_video_flight(p, root, len(videos)))
    return out


def _manifest_path(row: dict, key: str, base: Path) -> str | None:
    v = (row.get(key) or "").strip()
    return None if not v else v if v.startswith("sample:") else str(base / v)


def read_manifest(path: Path) -> list[Flight]:
    """The flights of a manifest CSV. Its header names columns of :data:`MANIFEST_COLUMNS` only (an
    unknown one, say a misspelt ``altitude``, is refused rather than dropped), each once, with
    ``source`` among them; every row has one cell per column. Blank lines are skipped."""
    try:
        with open(path, newline="") as f:
            reader = csv.reader(f)
            header = next(reader, [])
            lines = [(reader.line_num, row) for row in reader if any(c.strip() for c in row)]
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise UserError(f"{path}: cannot read the manifest ({e})") from None
    names = [h.strip() for h in header]
    known = ", ".join(MANIFEST_COLUMNS)
    for name in names:
        if not name:
            raise UserError(
                f"{path}, line 1: a column without a name (a stray comma?); expected columns among: {known}"
            )
        if name not in MANIFEST_COLUMNS:
            raise UserError(f"{path}, line 1: unknown column {name!r} (expected columns among: {known})")
        if names.count(name) > 1:
            raise UserError(f"{path}, line 1: column {name!r} appears twice")
    out = []
    for k, cells in lines:
        if len(cells) != len(names):
            raise UserError(
                f"{path}, line {k}: the row has {len(cells)} cells but the header {len(names)} "
                f"({','.join(names)}); expected one cell per column"
            )
        row = dict(zip(names, cells))
        src = (row.get("source") or "").strip()
        if not src:
            raise UserError(f"{path}, line {k}: empty source")
        if src.startswith("sample:") and not src.split(":", 1)[1].strip():
            raise UserError(f"{path}, line {k}: source {src!r} names no sample, expected sample:NAME")

        alt = (row.get("altitude") or "").strip()
        try:
            altitude = float(alt) if alt else None
        except ValueError:
            raise UserError(f"{path}, line {k}: altitude {alt!r} is not a number (metres)") from None
        if altitude is not None and not 0 < altitude < MAX_ALTITUDE_M:  # NaN fails too
            raise UserError(
                f"{path}, line {k}: altitude {alt!r} is not valid: expected a height above ground in "
                f"(0, {MAX_ALTITUDE_M:.0f}) m"
            )
        source = _manifest_path(row, "source", path.parent)
        name = src.split(":", 1)[1] if src.startswith("sample:") else Path(src).with_suffix("").as_posix()
        out.append(
            Flight(
                _name(name),
                source,
                telemetry=_manifest_path(row, "telemetry", path.parent),
                camera=_manifest_path(row, "camera", path.parent),
                altitude=altitude,
                preset=_manifest_path(row, "preset", path.parent),
                truth=_manifest_path(row, "truth", path.parent),
            )
        )
    return out


def is_manifest(path: Path) -> bool:
    if path.suffix.lower() != ".csv" or not path.is_file():
        return False
    try:
        with open(path, newline="") as f:
            header = next(csv.reader(f), [])
    except (OSError, UnicodeDecodeError, csv.Error):
        return False
    return "source" in [h.strip() for h in header]


def find_flights(inputs: list[str], skip: Path | None = None) -> list[Flight]:
    """The flights of ``inputs`` (files, folders, manifests, ``sample:NAME``) in the order given,
    names made unique; ``skip`` (the batch's output folder) is never searched."""
    skip = skip.resolve() if skip is not None else None
    flights: list[Flight] = []
    for spec in inputs:
        if spec.startswith("sample:"):
            if not spec.split(":", 1)[1].strip():
                raise UserError(f"{spec!r}: no sample name, expected sample:NAME")
            flights.append(Flight(_name(spec.split(":", 1)[1]), spec))
            continue
        p = Path(spec)
        if not p.exists():
            raise UserError(f"{spec}: no such file or folder")
        if p.is_dir():
            found = _search(p, p, skip)
            if not found:
                raise UserError(f"{spec}: no video or image folder (with source.json) found in it")
            flights += found
        elif is_manifest(p):
            flights += read_manifest(p)
        elif p.suffix.lower() in VIDEO_SUFFIXES:
            flights.append(_video_flight(p, p))
        elif p.suffix.lower() in IMAGE_SUFFIXES:
            flights.append(Flight(_name(p.stem), str(p)))
        else:
            raise UserError(f"{spec}: not a video, an image, a folder or a manifest CSV (with a 'source' column)")
    seen: dict[str, int] = {}
    unique = []
    for f in flights:
        n = seen.get(f.name, 0)
        seen[f.name] = n + 1
        unique.append(f if n == 0 else Flight(**{**f.__dict__, "name": f"{f.name}_{n + 1}"}))
    return unique
