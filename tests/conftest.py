"""Shared test set-up: the public data folder, and a private user folder for every test run.

``UAVTUNE_DATA`` names the folder of public datasets (default ``../shared/data`` from the project
root, its layout in docs/benchmarks.md). Tests that need a file of it ask the ``public_data``
fixture, which skips with the path in the reason when the file is absent (a machine without the
datasets runs everything else).

``UAVTUNE_HOME`` (where saved presets go) is pointed at a fresh temporary folder for the whole
run, so no test writes into the real user folder.

A test run started in the background of a non-interactive shell (``nohup ... &``) inherits
SIGINT ignored, and so would every program the tests start: the tests that interrupt a batch, a
tune or a recording with SIGINT would then test nothing but the ignore. The run therefore gives
itself Python's own SIGINT handler when it finds SIGINT ignored; the programs it starts get the
default disposition again. (The product itself keeps an ignored SIGINT ignored, as ``nohup``
asks.)
"""

from __future__ import annotations

import signal

import pytest

if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

from tests.helpers import data_file


@pytest.fixture(scope="session")
def public_data():
    """A function ``relpath -> Path`` into the public data folder that skips when absent."""
    return data_file
