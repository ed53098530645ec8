"""Paths shared by the tests: the project root and the public data folder (see conftest.py)."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
os.environ.setdefault("UAVTUNE_DATA", str((ROOT.parent / "shared" / "data").resolve()))
os.environ["UAVTUNE_HOME"] = tempfile.mkdtemp(prefix="uavtune-test-home-")
os.environ.setdefault("CI", "1")  # Rerun's viewer processes send no analytics under CI

DATA = Path(os.environ["UAVTUNE_DATA"])


def data_file(relpath: str) -> Path:
    """``relpath`` under the public data folder; pytest.skip naming it when absent."""
    p = DATA / relpath
    if not p.exists():
        pytest.skip(f"public data not present: {p} (set UAVTUNE_DATA to the datasets folder)")
    return p


def _remove_home(path=os.environ["UAVTUNE_HOME"]) -> None:
    import shutil

    shutil.rmtree(path, ignore_errors=True)


import atexit  # noqa: E402

atexit.register(_remove_home)


#: Debian's chromium, driven by Playwright in the browser tests (None: those tests skip)
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
from uavtune.benchmarks.gui_latency import CHROMIUM_ARGS  # noqa: E402,F401  (one list of flags)
