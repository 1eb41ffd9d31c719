"""Recordings (MCAP) and live views of the bus: pure conversion, no network.

* :mod:`.ros` bus messages as ROS 2 message dicts (Odometry, TF, LaserScan, Path, MarkerArray);
* :mod:`.cdr` those dicts as CDR bytes and their ``ros2msg`` definitions (``rosbags``);
* :mod:`.mcapfile` writing and reading a recording (``mcap``), rosbag2's MCAP conventions;
* :mod:`.summary` the run's summary recomputed from a recording (:mod:`turnpath_hil.verdict`).

The process shells are :mod:`turnpath_hil.nodes.recorder` and :mod:`turnpath_hil.nodes.viewer`.
``docs/recording.md`` describes the file.
"""
