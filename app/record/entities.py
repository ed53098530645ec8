"""The Rerun entity paths and annotation classes of a uavtune recording (tests, the GUI and the
family modules rely on them).

Every per-frame entity is logged on both timelines, ``frame`` (sequence: the source's frame
index) and ``time`` (duration: ``Frame.t``, seconds of the video). The wall-clock ``log_time``
timeline is switched off so that a recording depends only on its input.

============================  ====================================================================
``camera/image``              the frame: JPEG ``EncodedImage`` (``jpeg_quality``, every
                              ``image_every``-th frame), or a ``VideoFrameReference`` into
                              ``assets/video`` (the source's own bytes, see *Video*)
``camera/overlay/velocity``   ``Arrows2D``: the vehicle velocity from the principal point (below)
``camera/overlay/points``     ``Points2D``: current points; class 1 = inlier, 0 = outlier
``camera/overlay/lost``       ``Points2D``: previous positions of points lost this frame (class 2)
``camera/overlay/tracks``     ``LineStrips2D``: one strip per track tail, label = the track id
``camera/overlay/regions``    ``Boxes2D`` (edges): the edge regions, x/y/w/h (class 3)
``camera/overlay/matches``    ``LineStrips2D`` (edges): previous -> current centre of each match
``camera/overlay``            static ``AnnotationContext`` naming and colouring those classes
``world``                     static ``ViewCoordinates.RBD``: the synthetic-scene world axes of
                              the synthetic flights (X right, Y back = image-down at yaw 0, Z down)
``world/camera``              static ``Pinhole`` (camera model, image plane at the altitude) and a
                              ``Transform3D`` per frame: centre at ``(x, y, -altitude)`` with
                              ``x, y`` dead-reckoned from the estimated velocity, rotation
                              ``yaw_matrix(yaw) @ level_from_camera(roll, pitch)`` (telemetry; yaw
                              integrated from the estimated yaw rate when telemetry has none)
``world/velocity``            ``Arrows3D`` from the camera centre, metres travelled in
                              ``arrow_seconds`` (world axes; z = -climb)
``metrics/*``                 ``Scalars``: ``speed_mps``, ``heading_deg`` (frames with an
                              estimate), ``quality``, ``n_points`` (every frame)
``camera/overlay/runway``     (runway) ``LineStrips2D``: outline (closed), threshold, centre
                              lines, labelled; ``camera/overlay/markers``: flight-path marker and
                              touchdown; ``metrics/n_matches``, ``n_inliers``, ``mse``, ``ok``
``camera/overlay/detections`` (neighbours) ``Boxes2D``, label ``#track score``: the boxes a track
                              took and those scoring at least ``confidence``;
``camera/overlay/not_uav``    (neighbours) ``Boxes2D``, label ``class score``: boxes of a model's
                              other classes (birds, aircraft) at or above ``confidence``, which
                              never reach the tracker (class 9, blue);
``camera/overlay/weak``       (neighbours) ``Boxes2D``, label = score: the rest, the boxes down to
                              ``low_confidence`` the Kalman tracker's second stage gets (class 8,
                              grey; hidden in the default blueprint: on textured ground they
                              bury the tracks. The GUI's "Untracked detections", off by default,
                              hide every untracked box; the recording keeps those scoring at
                              least ``confidence`` in view: they show a UAV before it is confirmed);
``world/neighbours``          (neighbours) ``Points3D`` in the observer's body frame (X forward,
                              Y left, Z up; a static ``Transform3D`` turns it into the world
                              axes), labels = track ids; ``metrics/range_m``, ``n_tracks``, ...
``session/preset``            static ``TextDocument`` (markdown): the preset file (schema,
                              pipeline, params incl. ``--set`` overrides) in a ```json block;
                              :func:`read_preset` parses it back
``session/camera``            the camera model, its origin, altitude / telemetry, source
``session/recording``         the recorder's settings, including the arrow formula
============================  ====================================================================

Overlay entities other than the velocity arrow are logged only once a pipeline has produced
something for them; after that, an empty batch clears them on frames without content (Rerun
shows the latest value, so a stale overlay would otherwise stay on screen). The velocity arrow
is logged on every frame (empty when there is no estimate).

Points and n_points. ``Points2D`` holds every point tracked into the frame; those of class 1
(inliers of the motion fit) are the ones counted in the CSV's ``n_points`` when there is an
estimate.
"""

from __future__ import annotations

import numpy as np

# -- every recording --------------------------------------------------------------------------
E_IMAGE = "camera/image"
E_OVERLAY = "camera/overlay"
E_VIDEO = "assets/video"
E_WORLD = "world"
E_CAMERA = "world/camera"
E_PRESET = "session/preset"
E_CAMERA_DOC = "session/camera"
E_RECORDING_DOC = "session/recording"

# -- ground speed -----------------------------------------------------------------------------
E_VELOCITY = "camera/overlay/velocity"
E_POINTS = "camera/overlay/points"  # runway's matched points too
E_LOST = "camera/overlay/lost"
E_TRACKS = "camera/overlay/tracks"
E_REGIONS = "camera/overlay/regions"
E_MATCHES = "camera/overlay/matches"
E_WORLD_VELOCITY = "world/velocity"

# -- runway and neighbours --------------------------------------------------------------------
E_RUNWAY = "camera/overlay/runway"
E_MARKERS = "camera/overlay/markers"
E_DETECTIONS = "camera/overlay/detections"
E_WEAK = "camera/overlay/weak"
E_NOT_UAV = "camera/overlay/not_uav"
E_NEIGHBOURS = "world/neighbours"

#: annotation classes of camera/overlay (a static AnnotationContext names and colours them)
CLASS_OUTLIER, CLASS_INLIER, CLASS_LOST, CLASS_REGION, CLASS_MATCH = 0, 1, 2, 3, 4
CLASS_RUNWAY, CLASS_DETECTION, CLASS_TRACK, CLASS_WEAK, CLASS_NOT_UAV = 5, 6, 7, 8, 9
CLASSES = [
    (CLASS_OUTLIER, "outlier", (255, 70, 70)),
    (CLASS_INLIER, "inlier", (60, 220, 90)),
    (CLASS_LOST, "lost", (255, 170, 0)),
    (CLASS_REGION, "edge region", (80, 170, 255)),
    (CLASS_MATCH, "region match", (255, 230, 60)),
    (CLASS_RUNWAY, "runway", (0, 210, 255)),
    (CLASS_DETECTION, "detection (no track)", (255, 190, 0)),
    (CLASS_TRACK, "tracked UAV", (60, 220, 90)),
    (CLASS_WEAK, "weak detection (below confidence, no track)", (170, 170, 170)),
    (CLASS_NOT_UAV, "not a UAV (the model's bird / aircraft class)", (120, 160, 255)),
]
ARROW_COLOR = (255, 40, 200)  # the velocity arrow, RGB

#: world (X right, Y back, Z down) from the observer's body frame (X forward, Y left, Z up)
WORLD_FROM_BODY = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
#: body (X forward, Y left, Z up) from a forward camera (x right, y down, z out of the lens)
BODY_FROM_FORWARD_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
