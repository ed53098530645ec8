"""The Recording folder: record the whole source with the parameter set being edited to a Rerun
file and offer it to the browser as a download (open it with ``uavtune view``).

The recording runs in a short-lived child process (:mod:`uavtune.record.child`), watched by a
thread of the tab: rerun-sdk keeps the threads of every recording stream made in a process until
the process ends, so recording in the server itself would add four native threads per recording
for the life of the server."""

from __future__ import annotations

import shutil
import sys
import tempfile
import threading
import time
import traceback
from pathlib import Path

from uavtune.errors import UserError
from uavtune.gui.panels.presets import PresetsPanel
from uavtune.gui.state import Desired, TabContext, snapshot


class RecordingPanel:
    def __init__(self, ctx: TabContext, presets: PresetsPanel):
        self.ctx = ctx
        self.presets = presets  # the set being edited
        self._recording = False

    def build(self, d: Desired) -> None:
        from viser import Icon

        gui = self.ctx.gui
        with gui.add_folder("Recording", order=90, expand_by_default=False):
            from uavtune.record.recorder import DEFAULT_JPEG_QUALITY

            self.g_rec_quality = gui.add_slider(
                "JPEG quality", 10, 100, 1, DEFAULT_JPEG_QUALITY, hint="quality of the frames in the recording"
            )
            self.g_rec_every = gui.add_slider(
                "Image every N frames",
                1,
                30,
                1,
                1,
                hint="log the frame image every Nth frame (overlays and metrics every frame)",
            )
            self.g_rec_button = gui.add_button(
                "Record to Rerun",
                icon=Icon.VIDEO,
                hint="the whole source with the parameters being edited; "
                "offered for download when done (open with `uavtune view`)",
            )
            self.g_rec_progress = gui.add_progress_bar(0.0, visible=False)
            self.g_rec_info = gui.add_markdown("")
        self.g_rec_button.on_click(lambda e: self.start(e.client))

    def start(self, client) -> None:
        """Record the current source with the set being edited, in a thread of its own.

        The recording opens its own session (its own decoder) and a fresh pipeline in a child
        process, so the GUI keeps working meanwhile. The file is written to the server's private
        upload folder and sent to the browser as a download."""
        if self._recording:
            self.ctx.notify("recording", "a recording is already running in this tab")
            return
        d = self.ctx.read(snapshot)
        pipe, params, _, which = self.presets.current()
        self._recording = True
        self.g_rec_button.disabled = True
        self.g_rec_progress.value = 0.0
        self.g_rec_progress.visible = True
        self.g_rec_info.content = f"recording set {which} of `{pipe}` ..."

        def run() -> None:
            from uavtune.record.child import record_in_child

            own = None
            try:
                inputs = d.inputs()
                stem = Path(str(inputs.source or "source")).stem.replace(":", "_") or "recording"
                # a folder of its own: two tabs recording the same source and pipeline at once must
                # not write one file (the download keeps the plain name)
                own = Path(tempfile.mkdtemp(prefix="recording-", dir=self.ctx.upload_dir))
                out = own / f"{stem}-{pipe}.rrd"
                last = [0.0]

                def progress(done: int, total: int) -> None:
                    now = time.monotonic()
                    if now - last[0] > 0.25 or done >= total:
                        last[0] = now
                        self.g_rec_progress.value = float(min(100.0, 100.0 * done / max(1, total)))

                summary = record_in_child(
                    inputs,
                    out,
                    params=params,
                    progress=progress,
                    jpeg_quality=int(self.g_rec_quality.value),
                    image_every=int(self.g_rec_every.value),
                )
                data = Path(summary.path).read_bytes()
                self.g_rec_info.content = (
                    f"recorded {summary.frames} frames ({summary.estimates} with "
                    f"an estimate), {len(data) / 1e6:.1f} MB: `{out.name}` sent to the browser"
                )
                (client or self.ctx.client).send_file_download(out.name, data, save_immediately=True)
            except UserError as err:
                self.g_rec_info.content = f"**cannot record:** {err}"
                self.ctx.notify("cannot record", str(err), error=True)
            except Exception as err:  # a bug: say so, keep the GUI alive
                traceback.print_exception(type(err), err, err.__traceback__, file=sys.stderr)
                self.g_rec_info.content = f"**recording failed:** {type(err).__name__}: {err}"
            finally:
                if own is not None:
                    shutil.rmtree(own, ignore_errors=True)
                self._recording = False
                self.g_rec_button.disabled = False
                self.g_rec_progress.visible = False

        threading.Thread(target=run, name="uavtune-record", daemon=True).start()
