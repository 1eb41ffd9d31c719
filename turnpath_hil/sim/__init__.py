"""The PyBullet simulation core, with no networking (the Zenoh shell is ``turnpath_hil.nodes.sim_node``).

``engine`` steps a world and a robot tick by tick; ``world`` builds the static bodies, ``robot`` the
URDF with its motors and encoders, ``lidar`` the scanner; ``decompose`` is pure math (no PyBullet).
The kinematics of §2 live in :mod:`turnpath_hil.kinematics`, shared with the controller. Nothing is
imported here, so importing this package loads no PyBullet.
"""
