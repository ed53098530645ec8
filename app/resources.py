"""Where uavtune finds its bundled files and keeps the user's own.

Bundled files (the samples, the shipped presets and camera files, the default detector) are
package data of ``uavtune`` and are found through :mod:`importlib.resources`, so an installed
wheel works from any folder. Nothing is ever written there: files the user makes (saved
presets, uploads, regenerated samples) go to the user folder, ``$UAVTUNE_HOME`` when set, else
``$XDG_DATA_HOME/uavtune`` (``~/.local/share/uavtune`` by default).
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path


def _package_dir(package: str) -> Path:
    return Path(str(resources.files(package)))


def bundled_presets_dir() -> Path:
    """The shipped presets (read-only)."""
    return _package_dir("uavtune.presets")


def bundled_samples_dir() -> Path:
    """The bundled samples and the default detector (read-only)."""
    return _package_dir("uavtune.samples")


def default_model() -> Path:
    """The shipped UAV detector (ONNX)."""
    return bundled_samples_dir() / "uav_detector.onnx"


def default_verifier() -> Path:
    """The shipped patch verifier that sits behind the shipped detector (ONNX)."""
    return bundled_samples_dir() / "uav_verifier.onnx"


def user_dir() -> Path:
    """The user folder (not created here)."""
    home = os.environ.get("UAVTUNE_HOME")
    if home:
        return Path(home).expanduser()
    xdg = os.environ.get("XDG_DATA_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".local" / "share"
    return base / "uavtune"


def user_presets_dir() -> Path:
    """Where presets saved from the workbench go."""
    return user_dir() / "presets"


def public_data_dir() -> Path:
    """The folder of public datasets the benchmarks and the detector training read
    (``$UAVTUNE_DATA``, default ``../shared/data`` from the working folder; its layout is in
    docs/benchmarks.md). Callers skip, with this path in the reason, when it is absent."""
    return Path(os.environ.get("UAVTUNE_DATA", "../shared/data")).expanduser()
