"""ROS 2 over rmw_zenoh, without a ROS install: the pure half of ``turnpath-hil ros2``.

rmw_zenoh (``ros2/rmw_zenoh``, ``docs/design.md`` and ``rmw_zenoh_cpp/src/detail/``) puts every
ROS 2 message on a plain Zenoh key and announces every node, publisher and subscription with a
liveliness token. Speaking that wire format is enough for ``ros2 topic list/echo`` and a ROS stack to
see our robot. This package holds what that takes, as plain functions with no zenoh import:

- :mod:`.graph`: key expressions, liveliness token strings, the compact QoS string, names.
- :mod:`.hashes`: RIHS01 type hashes per distro (Humble's placeholder included).
- :mod:`.attachment`: the 33-byte attachment every sample must carry, and entity GIDs.
- :mod:`.codec`: CDR encoding of the topics we publish and decoding of ``/cmd_vel`` (needs the
  ``ros2`` extra: ``rosbags``); import it only when the bridge runs.
- :mod:`.frames`: poses, quaternions, ``map -> odom`` from ground truth, path sampling.
- :mod:`.grid`: the world rasterised to an occupancy grid.
- :mod:`.bridge`: the bridge's decisions (which twist answers a tick, when), as a pure state machine.

The process shell that moves bytes is :mod:`turnpath_hil.nodes.ros2_bridge`; ``docs/ros2.md`` tells
how to run it next to ``rmw_zenohd`` and what was verified without a ROS 2 machine.
"""
