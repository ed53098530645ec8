"""The Playback folder: Play / Pause, step back and forward, the frame slider (scrubbing re-runs
the pipeline on the previous and this frame) and the speed. The playback clock itself runs in
the tab's worker (``Tab._poll``)."""

from __future__ import annotations

from collections.abc import Callable

from uavtune.gui.controls import checked_dropdown
from uavtune.gui.panels import bind
from uavtune.gui.state import SPEEDS, Desired, TabContext


class PlaybackPanel:
    def __init__(self, ctx: TabContext, n_frames: Callable[[], int]):
        self.ctx = ctx
        self._n_frames = n_frames  # the frames of the source open now
        self._last_slider = 0.0

    def build(self, d: Desired) -> None:
        from viser import Icon

        gui = self.ctx.gui
        with gui.add_folder("Playback", order=30):
            self.g_play = gui.add_button("Play", icon=Icon.PLAYER_PLAY, hint="play / pause")
            self.g_step = gui.add_button_group("Step", ("◀ back", "forward ▶"))
            self.g_frame = gui.add_slider(
                "Frame", 0, 1, 1, 0, hint="scrub: the pipeline re-runs on the previous and this frame"
            )
            self.g_speed = checked_dropdown(
                gui, "Speed", SPEEDS, initial_value=d.speed, hint="playback speed relative to the source's frame rate"
            )
            self.g_play_info = gui.add_markdown("")
        self._wire()

    def _wire(self) -> None:
        ctx = self.ctx

        @self.g_play.on_click
        def _(e):
            def edit(d: Desired) -> None:
                d.playing = not d.playing
                if d.playing and d.frame >= self._n_frames() - 1:
                    d.frame = 0

            ctx.request(edit)
            playing = ctx.read(lambda d: d.playing)
            self.show_play(playing)

        @self.g_step.on_click
        def _(e):
            delta = -1 if e.target.value.startswith("◀") else 1

            def edit(d: Desired) -> None:
                d.playing = False
                d.frame = max(0, min(self._n_frames() - 1, d.frame + delta))

            ctx.request(edit)
            self.show_play(False)

        bind(ctx, self.g_frame, "frame", int)

        bind(ctx, self.g_speed, "speed")

    def show_play(self, playing: bool) -> None:
        from viser import Icon

        with self.ctx.lock:
            want = "Pause" if playing else "Play"
            if self.g_play.label != want:
                self.g_play.label = want
                self.g_play.icon = Icon.PLAYER_PAUSE if playing else Icon.PLAYER_PLAY

    def show_length(self, n_frames: int) -> None:
        """A new source: the slider spans its frames."""
        self.g_frame.max = max(1, n_frames - 1)  # a 0..0 slider does not render
        self.g_frame.disabled = n_frames <= 1

    def follow(self, i: int, playing: bool, now: float, status: str = "") -> None:
        """Frame ``i`` is on screen: the slider, the status line under it (``status``) and the
        Play button say so; the slider and the status line move together."""
        with self.ctx.lock:
            # during playback the frame slider follows at most 10 times a second: each move re-renders
            # the control panel in the browser, which then decodes fewer pictures
            if not playing or now - self._last_slider >= 0.1 or i >= self._n_frames() - 1:
                if int(self.g_frame.value) != i:
                    self.g_frame.value = i
                    self._last_slider = now
                if status and self.g_play_info.content != status:
                    self.g_play_info.content = status
            self.show_play(playing)
