"""uamtool.replay: the drivers that run recorded logs through the core.

* :mod:`uamtool.replay.run`: ``uamtool replay`` (a log through the shared
  :class:`uamtool.pipeline.Pipeline` into a run folder).
* :mod:`uamtool.replay.calibration` and :mod:`uamtool.replay.calib_log`: ``uamtool calib``
  (intrinsics from images or logs, camera-to-body extrinsics against motion capture).

Reading the logs themselves is :mod:`uamtool.io.logs`.
"""
