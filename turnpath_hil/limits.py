"""Every limit of turnpath-hil in one place: what the bus carries and what a scenario file may hold.

Pure constants (no imports), read by the codec and the message types (:mod:`turnpath_hil.bus`),
the scenario loader (:mod:`turnpath_hil.scenario`) and the planner's tolerance. The loader refuses
whatever the bus would refuse, so a scenario that loads can always be served on the bus, except
for its size: a world too big for one world message still loads for planning on one host
(``turnpath-hil plan``), while ``run`` and ``sim`` refuse it
(:func:`turnpath_hil.bus.convert.check_world_message`).
``docs/scenarios.md`` lists these numbers and a test checks that table against this module.

>>> MAX_POLYGON_VERTICES <= MAX_ITEMS  # every polygon fits one list on the wire
True
"""

from __future__ import annotations

__all__ = [
    "CLEARANCE_TOL_M",
    "CONSTRAINED_MESSAGE_BYTES",
    "DEFAULT_MESSAGE_BYTES",
    "MAX_ABS_COORDINATE_M",
    "MAX_ABS_FLOAT",
    "MAX_FILE_BYTES",
    "MAX_INT",
    "MAX_ITEMS",
    "MAX_NAME_CHARS",
    "MAX_OBSTACLES",
    "MAX_POLYGON_VERTICES",
    "MAX_STR",
    "MAX_VERTICES",
    "PATH_MESSAGE_BYTES",
    "PATH_PART_BYTES",
    "SCAN_MESSAGE_BYTES",
    "WORLD_MESSAGE_BYTES",
]

# ---- the bus: any message, any field ----------------------------------------------------------

#: Any float on the wire beyond this magnitude is rejected (a typo or an attack, never a robot).
#: Times that need more (the clock's Unix ``wall``) say so in their field's range.
MAX_ABS_FLOAT = 1.0e9
#: Any integer field on the wire: 0 .. 2**53 unless the field says otherwise. 2**53 is the largest
#: integer a double holds exactly, so a client that parses every JSON number as a double (C's
#: ``strtod``, JavaScript) reads every integer of the protocol exactly: seq numbers are
#: microsecond times (1.8e15 in 2027), ticks, counts.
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
#: Every message a controller must read or send (RobotDescription, Odometry, PathPart,
#: WheelCommand, TwistCommand, ControllerStatus, RunEnd): 3 KiB, so that with Zenoh's framing it
#: fits zenoh-pico's default 4096-byte reassembly buffer (``Z_FRAG_MAX_SIZE``) with room to spare.
CONSTRAINED_MESSAGE_BYTES = 3 * 1024
#: What the planner packs into one ``PathPart`` at most: below zenoh-pico's default 2048-byte
#: unicast batch (``Z_BATCH_UNICAST_SIZE``) with its framing, so a part needs no fragmentation.
PATH_PART_BYTES = 1800
#: Characters of a robot's name (its key namespace) and of a key prefix, so every key stays short.
MAX_NAME_CHARS = 64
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
