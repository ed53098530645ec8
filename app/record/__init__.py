"""Recording runs to Rerun and reviewing them.

- :mod:`~uavtune.record.recorder`: :class:`Recorder` and :func:`record_session`, a whole run into
  an ``.rrd`` file (written to a temporary file and renamed into place);
- :mod:`~uavtune.record.entities`: the entity layout and annotation classes;
- :mod:`~uavtune.record.columns`: columnar batches of the small per-frame entities;
- :mod:`~uavtune.record.media`: the picture (a referenced video, a folder's JPEG bytes, or JPEG);
- :mod:`~uavtune.record.documents`: the preset / camera / settings documents, read back;
- :mod:`~uavtune.record.child`: a recording in a short-lived child process (the GUI's: rerun-sdk
  keeps a recording stream's threads until its process ends);
- :mod:`~uavtune.record.viewer`: ``uavtune view``, Rerun's web viewer on this machine.

The per-family logging lives with each family in :mod:`uavtune.families`.
"""
