"""turnpath-hil: turning-point path planning with a PyBullet robot in the loop over Eclipse Zenoh.

Layout (each part its own OS process, talking only over Zenoh):

- :mod:`turnpath_hil.world`, :mod:`turnpath_hil.scenario`: the shared world model and its YAML files;
- :mod:`turnpath_hil.kinematics`: the differential-drive kinematics of §2 (eq. 8-12), pure;
- :mod:`turnpath_hil.geometry`, :mod:`turnpath_hil.planner`: the turning-point planner (pure);
- :mod:`turnpath_hil.control`: the turning-mode controller and the kinematics of §2 (pure);
- :mod:`turnpath_hil.sim`: the PyBullet world and robot (no networking);
- :mod:`turnpath_hil.bus`: Zenoh sessions, key names and the typed wire messages;
- :mod:`turnpath_hil.nodes`: the thin process shells (simulator, planner, controller, launcher);
- :mod:`turnpath_hil.cli`: the ``turnpath-hil`` command.
"""

__version__ = "0.1.0"
