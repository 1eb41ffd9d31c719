"""Conveniences of the public API that need a scenario (see :mod:`turnpath_hil`)."""

from __future__ import annotations

import os

from turnpath_hil.planner import NoPath, PlannedPath, plan_path, prepare
from turnpath_hil.scenario import Scenario, load_scenario

__all__ = ["plan"]


def plan(
    scenario: Scenario | str | os.PathLike[str],
    *,
    start: tuple[float, float] | None = None,
    goal: tuple[float, float] | None = None,
    robot: str | int | None = None,
) -> PlannedPath | NoPath:
    """The turning-point path of one robot of ``scenario``: from its start to its goal with the
    scenario's safety radius R (``start``/``goal`` override them) [m].

    >>> import turnpath_hil as th
    >>> path = th.plan(th.load_scenario("scenarios/paper/fig9a.yaml"))
    >>> round(path.length, 3), len(path.turning_points) > 0
    (2.274, True)

    ``robot`` is the robot's name in the scenario (or its index in ``scenario.robots``); it may be
    left out when the scenario has one robot, and with several a :class:`~turnpath_hil.ScenarioError`
    lists them. ``scenario`` may also be the path of a scenario file (loaded as
    :func:`load_scenario` does). Planning needs no bus: any world within the file limits plans.
    """
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    spec = scenario.robots[robot] if isinstance(robot, int) else scenario.one_robot(robot)
    s = start if start is not None else (spec.start.x, spec.start.y)
    g = goal if goal is not None else spec.goal
    if g is None:
        raise ValueError(f"{scenario.source}: goal: the scenario names no goal; pass goal=(x, y)")
    R = scenario.safety_radius
    return plan_path(scenario.world, s, g, R, prepared=prepare(scenario.world, R))
