"""uamtool.io: every on-disk format uamtool reads or writes, and nothing else.

* :mod:`uamtool.io.logs`: ROS logs. Reading ROS 1 ``.bag``, ROS 2 bag folders and bare
  ``.mcap``/``.db3`` files (:func:`~uamtool.io.logs.open_log`: camera frames with every other
  stream associated), what is in a log (:mod:`uamtool.io.logs.info`), the topic map, and writing
  ``recording.mcap`` (:class:`~uamtool.io.logs.McapRecorder`) or converting a log
  (:func:`~uamtool.io.logs.convert_log`).
* :mod:`uamtool.io.rundir`: run folders (docs/design.md "Run directory"): writing
  (:class:`~uamtool.io.rundir.RunWriter`, and :class:`~uamtool.io.rundir.RunSink`, the frame sink
  both drivers feed) and reading (:func:`~uamtool.io.rundir.load_run`).
* :mod:`uamtool.io.trajectory`: TUM, KITTI and EuRoC trajectory files, and poses from a ROS log.
* :mod:`uamtool.io.files`: atomic writes and strict JSON; :mod:`uamtool.io.inputs`: user images and
  text files (and the image size limit).
* :mod:`uamtool.io.stop`: SIGINT/SIGTERM as an exception at the next frame (standard library only,
  imported by the CLI); output folders as transactions are :mod:`uamtool.io.rundir.transaction`.

Layering: ``io`` sits on the core (``geometry``, ``errors``, ``model``, ``vision``, ``metrics``
and the per-frame contract of :mod:`uamtool.pipeline`) and third-party readers; the drivers
(``sim``, ``replay``, ``batch``), ``report``, ``viz`` and ``cli`` sit on it. Nothing here
imports a driver.
"""
