"""docs/protocol.md and the code's message types cannot drift: every example decodes, every type has one."""

from __future__ import annotations

import re

import pytest

from tests.conftest import REPO
from turnpath_hil.bus import decode, encode, messages

DOC = (REPO / "docs" / "protocol.md").read_text()
EXAMPLES = re.findall(r"<!-- example: (\w+) -->\s*```json\n(.*?)```", DOC, flags=re.S)
TOP_LEVEL = sorted(
    name
    for name in messages.__all__
    if name
    not in {
        "PolygonMsg",
        "CircleMsg",
        "PoseMsg",
        "LineSegmentMsg",
        "ArcSegmentMsg",
        "RobotGoal",
    }  # only nested
)


def test_every_top_level_message_type_has_an_example() -> None:
    assert sorted({name for name, _ in EXAMPLES}) == TOP_LEVEL


@pytest.mark.parametrize(("name", "text"), EXAMPLES, ids=[n for n, _ in EXAMPLES])
def test_documented_example_decodes_and_round_trips(name: str, text: str) -> None:
    cls = getattr(messages, name)
    msg = decode(cls, text.encode())
    assert decode(cls, encode(msg)) == msg


def test_every_documented_key_exists_in_code() -> None:
    from turnpath_hil.bus import Keys

    k = Keys("P", "N")
    in_code = {
        k.cmd_wheels,
        k.cmd_twist,
        k.odom,
        k.ground_truth,
        k.clock,
        k.contacts,
        k.scan,
        k.watchdog,
        k.disturbance,
        k.goal,
        k.path,
        k.planner_status,
        k.controller_status,
        k.teleport,
        k.robot_service,
        k.plan_service,
        k.alive_sim,
        k.alive_planner,
        k.alive_controller,
        k.run_info,
        k.run_end,
        k.alive_recorder,
        k.robot_urdf_service,
        k.path_parts,
        k.path_part(0).removesuffix("0") + "K",  # written P/N/path/part/K for part K
        k.alive_viewer,
    } | {k.sim_service(s) for s in ("reset", "pause", "resume", "step", "load", "status", "world")}
    # `P/*/goal` (every robot's goal, as a planner subscribes) names the key `P/N/goal`
    documented = {re.sub(r"^P/\*/", "P/N/", key) for key in re.findall(r"`(P/[A-Za-z/_*]+)`", DOC)}
    assert in_code == documented
