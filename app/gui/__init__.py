"""The browser workbench: tune any registered pipeline live in viser.

``uavtune serve`` (:func:`uavtune.gui.server.serve`) starts a viser server on a loopback port of
its own and the gate in front of it on the public port (127.0.0.1:8080 by default, or the next
free one), and prints the URL with the launch token. The gate (``gate``) lets in only the
workbench's own page: host, origin and token checks, no share tunnel, frame headers. Every
browser tab is a client with its own state: its own session (source, pipeline, camera,
telemetry), parameter sets A and B, frame, view and worker thread. Two tabs never see each
other's changes; they share only the files (the presets folder and the upload folder).

Modules:

- ``server`` -- :func:`serve`, start-up (banner, warm-up, signals) and one tab per client;
- ``gate`` -- the proxy on the public port in front of viser (who may connect);
- ``tab`` -- one browser tab: composes the panels, owns the worker loop (playback clock,
  compute, paint);
- ``state`` -- the tab's desired state (``Desired``) and what its panels share (``TabContext``);
- ``panels/`` -- one module per control-panel folder: ``source``, ``pipeline``, ``playback``,
  ``readouts``, ``parameters``, ``display``, ``compare``, ``presets``, ``recording``;
- ``picture`` -- the picture in the docked Frame panel; ``scene`` -- the 3D scene;
- ``worker`` (newest value wins), ``runner`` (re-running a pipeline for the frame on screen),
  ``controls`` (controls from the parameter declarations), ``paths`` (what the browser may open).

Nothing here knows a pipeline family: what to draw, which readouts and which value to plot, and
where the camera is mounted (``"nadir"`` or ``"forward"``, for the 3D scene) come from
``uavtune.families.family_for(pipeline_name)`` (``render``, ``.readouts``, ``.truth_readouts``,
``.primary``, ``.truth_primary``, ``.mount``).

Design decisions:

- **The picture** is a JPEG in an ``<img>`` of an HTML element in its own panel, "Frame", docked
  on the left and sized at connect to fill the window beside the control panel (its edge can be
  dragged). CSS fits the picture into the panel, so resizing needs nothing from the server. Not
  the 3D viewport's background image: in a browser without a GPU (software WebGL) every
  background update costs two to four WebGL frames of 20-40 ms; key press to picture painted in
  headless chromium, median / p95: background image 165 / 254 ms, ``<img>`` in a docked panel
  34 / 39 ms. Not viser's GUI image either: it swaps the source of one ``<img>``, and a browser
  that gets a new picture before it has decoded the last shows neither (at 100 pictures/s, 11
  shown per second against 94 for the HTML element, where each update is a new, already loaded
  element). The panel's width comes from the canvas sizes the browser reports, in device pixels:
  the window at connect, then the room the control panel leaves, which gives the screen's
  device-pixel ratio (``picture.screen_ratio``); the panel is shown once that is measured. "Viewport: 3D scene"
  hides the panel and shows the 3D scene. viser expects RGB images; the frames are BGR.
- **Layout.** The control panel is docked on the right (viser's "fixed" layout, wide) so it never
  covers the picture; folders in the order of use: Source, Pipeline, Playback, Readouts,
  Parameters, then (collapsed) Display, Compare A/B, Presets, Recording. The scene's shadows and
  environment map are off: in software WebGL they cost most of every frame and add nothing.
- **Newest value wins.** viser runs ``def`` callbacks in a thread pool, so concurrent slider
  updates arrive out of order. Callbacks never compute: they edit the tab's desired state and
  wake its single worker thread (``worker.LatestWorker``), which computes only the newest state;
  the states in between are dropped, and a tab never runs two computations at once.
  Programmatic value changes (the slider following playback, a preset filling the controls) fire
  callbacks with ``event.client is None`` and are ignored, so they cannot loop back as requests.
- **Live redraw.** A parameter change re-runs the pipeline on the frame on screen: ``reset()``,
  ``step(previous frame)``, ``step(frame)``, so two-frame methods get their pair; playback steps
  sequentially, so tracks and tails grow (``runner.Runner``) and restart after a parameter change
  or a seek.
- **Parameters from the declarations.** The Parameters folder is generated from the pipeline's
  ``PARAMS`` (``controls.control_spec``): a folder per stage; a slider for bounded numbers (a
  number field for unbounded or > 10000-step ranges), a dropdown for enums, a checkbox for
  booleans, text for files; the hint is the help, the unit and the range.
- **A/B compare.** Set B starts as a copy of A and, while "B: follows A", takes every change
  made to A except where B holds a value of its own; "B: frozen" keeps B's values until "Copy
  A → B" (beside it). A line names the parameters where B differs. "Edit parameters of: B"
  points the same controls at B; presets load into, save and download the set being edited. B
  runs in its own pipeline on the same frames, shown side by side (A left), one above the other,
  or as a wipe. When one set has to start over, the other does too, so A and B differ by their
  parameters, not by how long their tracks have grown.
- **Playback** runs on a fixed clock (source frame period / speed); when a frame takes longer,
  the next follows at once. While playback is behind its clock at most 30 pictures a second are
  sent: drawing and encoding one costs about as much as a pipeline step.
- **Readouts.** Re-rendering the readout table and the plot costs the browser more than the
  picture, so they follow the picture 0.15 s after the last request (a dragged slider repaints
  only the picture) and at most twice a second during playback; the picture is never held back
  for them. The plot keeps one value per frame seen and starts again when the source or pipeline
  changes; a sample's ground truth, or a flight log's speed, is plotted beside it.
- **3D view.** Nadir cameras: the frustum (with the frame on it) at the altitude over a ground
  grid, the frame's footprint on the ground, and the velocity as an arrow in metres (the ground
  distance travelled in T s, T from 1, 2, 5, 10 ... so it is visible beside the footprint).
  Forward cameras: the observer and the UAVs it tracks. In compare mode A blue, B orange.
- **Sources.** ``uavtune serve video.mp4`` opens the video with ``groundspeed.corners``
  (switchable); a sample, opened at start or picked in the Source folder, brings its own
  pipeline and parameters (with its file inputs, such as the runway reference), camera,
  telemetry and ground truth. What a source leaves out is asked for in the GUI, with a default
  and a note saying what it changes: the height above ground (``state.DEFAULT_ALTITUDE_M``, the
  Altitude field), the frame rate of an image folder that names none (``DEFAULT_FOLDER_FPS``,
  the Frame rate field; nothing is written into the folder), the camera (a 70 deg field of
  view). The command-line options are shortcuts for the same fields; messages of the shared
  code that give command-line advice name the field instead (``state.gui_words``). A video's
  DJI ``.SRT`` beside it, a flight log in the telemetry field (with its offset) or a ROS bag as
  the source bring the log's speed as the truth (uavtune.io.truth).
- **Paths.** The path fields, and the files a loaded preset names, open only regular files (and
  folders where one is asked for) under ``--allow`` folders, the samples and the current
  directory, after resolving symlinks (``paths.PathPolicy``). Uploads are capped
  (``--max-upload-mb``) and go to a private temporary folder that is removed when the server
  stops; preset names are plain file names (``paths.preset_name``).
- **Presets** are saved with every parameter of the set (exact reproduction), atomically, into
  the user's presets folder; an existing file is replaced only when "Overwrite" is ticked.
  Loading a preset of another pipeline switches the pipeline.
"""
