"""Regenerate the shipped scenario files: ``PYTHONPATH=. python scenarios/generate.py`` (repo root).

The paper world (Table 2, units cm) and the planner families are written from the definitions
below; the random fields come from :mod:`turnpath_hil.scenegen` with fixed seeds.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import yaml

from turnpath_hil.scenegen import random_world, scenario_dict, write_scenario

HERE = Path(__file__).resolve().parent

# -- The paper's Table 2 world: five obstacles at the published centres; shapes are ours (cm). -------
PAPER_OBSTACLES = [
    # 1 at (150, 150): a 70 x 50 rectangle
    {"name": "obstacle1", "polygon": [[115, 125], [185, 125], [185, 175], [115, 175]], "height": 30},
    # 2 at (66.66, 250): a quadrilateral
    {"name": "obstacle2", "polygon": [[40, 222], [93, 230], [86, 280], [46, 276]], "height": 30},
    # 3 at (350, 150): a cup open downwards (the local minimum of Fig. 12)
    {
        "name": "obstacle3",
        "polygon": [
            [305, 115],
            [325, 115],
            [325, 165],
            [375, 165],
            [375, 115],
            [395, 115],
            [395, 185],
            [305, 185],
        ],
        "height": 30,
    },
    # 4 at (250, 250): a diamond
    {"name": "obstacle4", "polygon": [[250, 210], [290, 250], [250, 290], [210, 250]], "height": 30},
    # 5 at (325, 425): an 80 x 40 rectangle
    {"name": "obstacle5", "polygon": [[285, 405], [365, 405], [365, 445], [285, 445]], "height": 30},
]
CUP_START = (350, 135)
PAPER_CASES = {
    "fig9a": ((50, 50), (150, 250)),
    "fig9b": ((50, 50), (300, 370)),
    "fig9c": ((50, 50), (400, 300)),
    "fig10a": ((250, 50), (150, 250)),
    "fig10b": ((250, 50), (250, 370)),
    "fig10c": ((250, 50), (400, 300)),
    "fig11a": ((350, 50), (150, 270)),
    "fig11b": ((350, 50), (250, 370)),
    "fig11c": ((350, 50), (370, 270)),
    # Fig. 12 does not state its start: we start inside the cup of obstacle 3 (a local minimum).
    "fig12a": (CUP_START, (250, 350)),
    "fig12b": (CUP_START, (150, 300)),
    "fig12c": (CUP_START, (350, 250)),
}


def _yaw(s: tuple[float, float], g: tuple[float, float]) -> float:
    return round(math.atan2(g[1] - s[1], g[0] - s[0]), 4)


def paper() -> None:
    for name, (s, g) in PAPER_CASES.items():
        data = {
            "name": f"paper-{name}",
            "description": f"Seed paper Table 2 world, Fig. {name[3:]}: start {list(s)}, target {list(g)} cm",
            "units": "cm",
            "bounds": [0, 0, 500, 500],
            "obstacles": PAPER_OBSTACLES,
            "robot": {"start": [s[0], s[1], _yaw(s, g)]},
            "safety_radius": 22,
            "goal": list(g),
        }
        write_scenario(HERE / "paper" / f"{name}.yaml", data)


def _rect(x0: float, y0: float, x1: float, y1: float) -> list[list[float]]:
    return [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]


def _family(
    name: str, desc: str, bounds: list[float], obstacles: list[dict], start, goal, R=0.22, expect=None
) -> None:
    data = {
        "name": name,
        "description": desc,
        "units": "m",
        "bounds": bounds,
        "obstacles": obstacles,
        "robot": {"start": [start[0], start[1], _yaw(start, goal)]},
        "safety_radius": R,
        "goal": list(goal),
    }
    if expect is not None:
        data["expect"] = expect  # what `run` must show: e.g. a proved no-path and no motion
    write_scenario(HERE / "families" / f"{name}.yaml", data)


def families() -> None:
    R = 0.22
    eps = 0.01
    # Cup (U of one concave polygon) open away from the goal; the start sits in it (local minimum).
    _family(
        "cup",
        "start inside a cup whose bottom faces the goal: the way out is back over the rim (§4.6)",
        [0, 0, 4, 4],
        [
            {
                "polygon": [
                    [1.2, 1.0],
                    [1.4, 1.0],
                    [1.4, 2.2],
                    [2.6, 2.2],
                    [2.6, 1.0],
                    [2.8, 1.0],
                    [2.8, 2.4],
                    [1.2, 2.4],
                ]
            }
        ],
        (2.0, 1.6),
        (2.0, 3.4),
    )
    # C shape: the goal is inside the mouth of a C whose opening faces away from the start.
    _family(
        "c_shape",
        "goal inside a C whose opening faces away from the start",
        [0, 0, 4, 4],
        [
            {
                "polygon": [
                    [1.0, 1.0],
                    [3.0, 1.0],
                    [3.0, 1.2],
                    [1.2, 1.2],
                    [1.2, 2.8],
                    [3.0, 2.8],
                    [3.0, 3.0],
                    [1.0, 3.0],
                ],
            }
        ],
        (0.5, 2.0),
        (2.0, 2.0),
    )
    # Trap: three touching rectangles form a box open on one side; start inside, goal behind it.
    _family(
        "trap",
        "start inside a trap of three touching rectangles (merged, §4.3); goal straight behind its back",
        [0, 0, 4, 4],
        [
            {"polygon": _rect(1.0, 2.4, 3.0, 2.6)},
            {"polygon": _rect(1.0, 1.2, 1.2, 2.4)},
            {"polygon": _rect(2.8, 1.2, 3.0, 2.4)},
        ],
        (2.0, 1.8),
        (2.0, 3.4),
    )
    _family(
        "touching",
        "two squares sharing an edge and a third touching at a corner: one obstacle for the planner",
        [0, 0, 4, 4],
        [
            {"polygon": _rect(1.0, 1.6, 1.6, 2.2)},
            {"polygon": _rect(1.6, 1.6, 2.2, 2.2)},
            {"polygon": _rect(2.2, 2.2, 2.8, 2.8)},
        ],
        (0.5, 0.5),
        (3.5, 3.5),
    )
    _family(
        "overlapping",
        "overlapping polygons and a circle overlapping a polygon",
        [0, 0, 4, 4],
        [
            {"polygon": _rect(1.0, 1.5, 2.0, 2.0)},
            {"polygon": [[1.6, 1.2], [2.6, 1.7], [2.0, 2.6]]},
            {"circle": [2.6, 2.2, 0.35]},
        ],
        (0.6, 3.2),
        (3.4, 0.6),
    )
    # Gaps: a barrier across the whole world with one opening of width 2R -/+ eps.
    for label, width, goal_note in (
        (
            "gap_narrow",
            2 * R - eps,
            "no path: the opening is a dangerous gap (< 2R) and the barrier meets both walls",
        ),
        ("gap_wide", 2 * R + eps, "the path goes through the opening (> 2R)"),
    ):
        x0 = 2.0 - width / 2
        x1 = 2.0 + width / 2
        _family(
            label,
            f"barrier with one opening of 2R {'-' if width < 2 * R else '+'} {eps} m: {goal_note}",
            [0, 0, 4, 4],
            [
                {"polygon": _rect(0.0, 1.9, round(x0, 6), 2.1)},
                {"polygon": _rect(round(x1, 6), 1.9, 4.0, 2.1)},
            ],
            (2.0, 0.8),
            (2.0, 3.2),
            expect={"outcome": "no_path"} if width < 2 * R else None,
        )
    w = 2 * R - eps
    _family(
        "gap_narrow_around",
        "a dangerous gap (< 2R) in the middle of a barrier that leaves the walls: forced around",
        [0, 0, 5, 4],
        [
            {"polygon": _rect(1.0, 1.9, round(2.5 - w / 2, 6), 2.1)},
            {"polygon": _rect(round(2.5 + w / 2, 6), 1.9, 4.0, 2.1)},
        ],
        (2.5, 0.8),
        (2.5, 3.2),
    )
    _family(
        "enclosed_goal",
        "the goal is inside a closed ring of four touching walls: no path (goal enclosed)",
        [0, 0, 4, 4],
        [
            {"polygon": _rect(1.5, 1.5, 2.7, 1.7)},
            {"polygon": _rect(2.5, 1.7, 2.7, 2.7)},
            {"polygon": _rect(1.5, 2.5, 2.5, 2.7)},
            {"polygon": _rect(1.5, 1.7, 1.7, 2.5)},
        ],
        (0.5, 0.5),
        (2.1, 2.1),
        expect={"outcome": "no_path"},
    )
    _family(
        "enclosed_by_gaps",
        "the goal is in a ring whose four openings are all narrower than 2R: no path (gap too narrow)",
        [0, 0, 4, 4],
        [
            {"polygon": _rect(1.5, 1.5, 2.5, 1.7)},
            {"polygon": _rect(2.7, 1.5, 2.9, 2.5)},
            {"polygon": _rect(1.9, 2.7, 2.9, 2.9)},
            {"polygon": _rect(1.5, 1.9, 1.7, 2.9)},
        ],
        (0.5, 0.5),
        (2.2, 2.2),
        expect={"outcome": "no_path"},
    )
    # Maze: 4 x 3.5 m, two long walls and a stub make a serpentine, corridors ~1.2 m wide.
    walls = [
        _rect(1.3, 0.0, 1.4, 2.5),
        _rect(2.6, 1.0, 2.7, 3.5),
        _rect(1.4, 1.4, 1.8, 1.5),
        _rect(3.3, 2.2, 4.0, 2.3),
    ]
    _family(
        "maze",
        "a serpentine maze of thin walls: up, over, down and around",
        [0, 0, 4, 3.5],
        [{"polygon": wl} for wl in walls],
        (0.5, 0.5),
        (3.5, 3.0),
    )


RANDOM = {
    # name: (n obstacles, world size [m], obstacle radius range [m], seed, start, goal)
    "random_10": (10, 4.0, (0.1, 0.35), 10, (0.4, 0.4), (3.6, 3.6)),
    "random_50": (50, 6.0, (0.08, 0.25), 50, (0.4, 3.0), (5.6, 3.0)),
    "random_200": (200, 10.0, (0.05, 0.15), 200, (0.4, 5.0), (9.6, 5.0)),
}


def random_fields() -> None:
    for name, (n, size, radii, seed, s, g) in RANDOM.items():
        world = random_world(
            np.random.default_rng(seed),
            n,
            size_m=size,
            obstacle_radius_m=radii,
            circle_fraction=0.1,
            keep_free=(s, g),
            keep_free_radius_m=0.3,
        )
        data = scenario_dict(
            name,
            world,
            (s[0], s[1], _yaw(s, g)),
            g,
            0.2,
            description=f"{n} random obstacles, turnpath_hil.scenegen.random_world(default_rng({seed}))",
        )
        write_scenario(HERE / "families" / f"{name}.yaml", data)


# -- Fleets: n robots in one world, one lane each (0.8 m apart), every other one driving the other
# way round a post that pushes its path off the lane's centre line: paths stay 0.74 m apart
# (> 2R = 0.4 m), so every robot reaches without any coordination. --------------------------------
FLEET_LANE_M = 0.8


def fleet(n: int) -> None:
    height = round(2 * 0.6 + FLEET_LANE_M * (n - 1), 6)
    obstacles, robots = [], []
    for k in range(n):
        y = round(0.6 + FLEET_LANE_M * k, 6)
        x_post = round(2.0 + 0.3 * (k % 3 - 1), 6)
        obstacles.append({"circle": [x_post, round(y + 0.12, 6), 0.1], "name": f"post-{k + 1}"})
        s, g = ((0.5, y), (3.5, y)) if k % 2 == 0 else ((3.5, y), (0.5, y))
        robots.append({"name": f"f{k + 1:02d}", "start": [s[0], s[1], _yaw(s, g)], "goal": list(g)})
    data = {
        "name": f"fleet_{n}",
        "description": f"{n} robots in one world, one lane each (every other one driving the other way), "
        "each around a post in its lane; the paths stay 0.74 m apart (th.plan per robot)",
        "units": "m",
        "bounds": [0, 0, 4.0, height],
        "obstacles": obstacles,
        "robots": robots,
        "safety_radius": 0.2,
        "expect": {"outcome": "reached", "max_cross_track": 0.1},
    }
    write_scenario(HERE / "fleet" / f"fleet_{n}.yaml", data)


def fleets() -> None:
    for n in (8, 16):
        fleet(n)


if __name__ == "__main__":
    yaml.SafeDumper.ignore_aliases = lambda *a: True  # type: ignore[method-assign]
    paper()
    families()
    random_fields()
    fleets()
