"""Every limit of turnpath-hil in one place: what the bus carries and what a scenario file may hold.

Pure constants (no imports), read by the codec and the message types (:mod:`turnpath_hil.bus`),
the scenario loader (:mod:`turnpath_hil.scenario`) and the planner's tolerance. The loader refuses
whatever the bus would refuse, so a scenario that loads can always be served on the bus, except
for its size: a world too big for one world message still loads for planning on one host
(``turnpath-hil plan``), while ``run`` and ``sim`` refuse it (``load_scenario(..., for_bus=True)``).
``docs/scenarios.md`` lists these numbers and a test checks that table against this module.

>>> MAX_POLYGON_VERTICES <= MAX_ITEMS  # every polygon fits one list on the wire
True
"""

from __future__ import annotations

__all__ = [
    "CLEARANCE_TOL_M",
    "DEFAULT_MESSAGE_BYTES",
    "MAX_ABS_COORDINATE_M",
    "MAX_ABS_FLOAT",
    "MAX_FILE_BYTES",
    "MAX_INT",
    "MAX_ITEMS",
    "MAX_OBSTACLES",
    "MAX_POLYGON_VERTICES",
    "MAX_STR",
    "MAX_VERTICES",
    "PATH_MESSAGE_BYTES",
    "SCAN_MESSAGE_BYTES",
    "WORLD_MESSAGE_BYTES",
]

# ---- the bus: any message, any field ----------------------------------------------------------

#: Any float on the wire beyond this magnitude is rejected (a typo or an attack, never a robot).
MAX_ABS_FLOAT = 1.0e9
#: Any integer field on the wire: 0 .. 2**53 unless the field says otherwise.
MAX_INT = 2**53
#: Characters in any string field (scenario and world names, reasons).
MAX_STR = 4096
#: Items in any list or mapping field (obstacles, points of a polygon, path segments, counters).
MAX_ITEMS = 100_000

# ---- the bus: bytes per message (the encoded JSON) --------------------------------------------

#: Every message type without a limit of its own.
DEFAULT_MESSAGE_BYTES = 64 * 1024
#: ``LaserScan``.
SCAN_MESSAGE_BYTES = 256 * 1024
#: ``PathMessage``.
PATH_MESSAGE_BYTES = 1024 * 1024
#: ``WorldMessage``, the simulator's world service answer: about 60,000 four-point obstacles.
WORLD_MESSAGE_BYTES = 4 * 1024 * 1024

# ---- scenario files ---------------------------------------------------------------------------

#: Bytes of one scenario file; the loader reads no more than this (bounds its time and memory).
MAX_FILE_BYTES = 64 * 1024 * 1024
#: Obstacles in one scenario (a planning-only world; ``run`` is bound by the world message).
MAX_OBSTACLES = 1_000_000
#: Polygon points of one scenario, all obstacles together.
MAX_VERTICES = 5_000_000
#: Points of one polygon: one list on the wire.
MAX_POLYGON_VERTICES = MAX_ITEMS
#: Any length in a scenario (coordinate, radius, height, R) beyond this is taken for a typo: 100 km.
MAX_ABS_COORDINATE_M = 1.0e5

# ---- tolerances -------------------------------------------------------------------------------

#: Clearance tolerance [m] shared by the loader's start/goal checks and the planner: a point or
#: leg at R - CLEARANCE_TOL_M from an obstacle still counts as R away. It absorbs rounding (a goal
#: written exactly R from an obstacle, in cm, computes as 0.21999999999999997 m) and is far below
#: anything a robot can resolve; at ±100 km a float's spacing is 1.5e-11 m.
CLEARANCE_TOL_M = 1.0e-9
