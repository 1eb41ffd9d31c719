"""A constrained client drives every shipped scenario and a 200+ segment slalom, in lockstep.

The client is ``examples/external_controller.py`` (zenoh and the standard library only, written
from docs/protocol.md) with ``--max-message-bytes 4096``: it refuses, as zenoh-pico's default
build would lose it, any message over 4096 bytes (payload plus attachment), and exits 3 if it
refused one. It uses only the Zenoh features docs/protocol.md, "Embedded clients", lists as needed:
a client session, ``get`` (the robot, the path's parts), subscribers (odometry, the path's parts),
publishers (wheel commands, its status) and a liveliness token. One warm stack
(``turnpath-hil sweep --controller external``) runs the scenarios one after the other; one client
per robot follows them all, so the test costs the runs and one start-up.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from tests.conftest import REPO, SCENARIOS
from turnpath_hil.bus.codec import encode
from turnpath_hil.bus.convert import path_message
from turnpath_hil.bus.paging import path_parts
from turnpath_hil.limits import CONSTRAINED_MESSAGE_BYTES, PATH_PART_BYTES
from turnpath_hil.planner import plan_path
from turnpath_hil.scenario import load_scenario
from turnpath_hil.scenegen import slalom, write_scenario

pytestmark = pytest.mark.slow

CLIENT = REPO / "examples" / "external_controller.py"
LINE = re.compile(r"connect to (\S+), prefix '([^']+)'")
ROBOTS = re.compile(r"controller of '([^']+)'")
PICO_FRAG_MAX_SIZE = 4096  # zenoh-pico's default Z_FRAG_MAX_SIZE: the largest message it reassembles
SUITE_TIMEOUT_S = 1500.0


def _slalom(tmp_path: Path) -> Path:
    return write_scenario(tmp_path / "slalom.yaml", slalom(20))


def test_the_slalom_path_has_over_200_segments_and_every_part_fits(tmp_path: Path) -> None:
    sc = load_scenario(_slalom(tmp_path))
    (robot,) = sc.robots
    assert robot.goal is not None
    start = (robot.start.x, robot.start.y)
    msg = path_message(
        plan_path(sc.world, start, robot.goal, sc.safety_radius),
        seq=2**53,
        goal_seq=2**53,
        start=start,
        goal=robot.goal,
        safety_radius=sc.safety_radius,
    )
    assert len(msg.segments) >= 200 and len(encode(msg)) > 8 * PICO_FRAG_MAX_SIZE
    parts = path_parts(msg)
    assert max(len(encode(p)) for p in parts) <= PATH_PART_BYTES < CONSTRAINED_MESSAGE_BYTES


@pytest.mark.parametrize(
    "shipped",
    [
        # the default command: three of the paper's worlds, two robots at once and the slalom
        pytest.param(
            ("paper/fig9a.yaml", "paper/fig11b.yaml", "paper/fig12c.yaml", "families/two_robots.yaml"),
            id="paper-two-robots",
        ),
        # the soak command: every other shipped scenario too
        pytest.param(("paper", "families"), id="every-shipped", marks=pytest.mark.soak),
    ],
)
def test_a_4_kib_client_drives_every_shipped_scenario_and_a_long_slalom(
    shipped: tuple[str, ...], tmp_path: Path
) -> None:
    files = [*(SCENARIOS / name for name in shipped), _slalom(tmp_path)]
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "turnpath_hil.cli",
            "sweep",
            *map(str, files),
            "--controller",
            "external",
            "--json",
        ],
        cwd=REPO,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    clients: dict[tuple[str, str, str], subprocess.Popen[str]] = {}
    stderr: list[str] = []

    def follow() -> None:
        for line in proc.stderr:  # type: ignore[union-attr]
            stderr.append(line)
            m = LINE.search(line)
            if m is None:
                continue
            for robot in ROBOTS.findall(line):
                key = (m.group(1), m.group(2), robot)
                if key not in clients:
                    clients[key] = subprocess.Popen(
                        [
                            sys.executable,
                            str(CLIENT),
                            "--connect",
                            m.group(1),
                            "--prefix",
                            m.group(2),
                            "--robot",
                            robot,
                            "--max-message-bytes",
                            str(PICO_FRAG_MAX_SIZE),
                            "--report",
                        ],
                        stdin=subprocess.DEVNULL,
                        stdout=subprocess.PIPE,
                        stderr=subprocess.DEVNULL,
                        text=True,
                    )

    out: list[str] = []
    readers = [
        threading.Thread(target=follow, daemon=True),
        threading.Thread(target=lambda: out.append(proc.stdout.read()), daemon=True),  # type: ignore[union-attr]
    ]
    for r in readers:
        r.start()
    reports: list[dict] = []
    codes: list[int] = []
    try:
        proc.wait(timeout=SUITE_TIMEOUT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        for r in readers:
            r.join(10)
        proc.stdout.close()  # type: ignore[union-attr]
        proc.stderr.close()  # type: ignore[union-attr]
        for c in clients.values():
            c.terminate()
        for c in clients.values():
            try:
                text, _ = c.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                c.kill()
                text, _ = c.communicate()
            codes.append(c.returncode)
            reports.extend(json.loads(line) for line in text.splitlines() if line.startswith("{"))
    rows = {Path(r["file"]).name: r for r in (json.loads(line) for line in "".join(out).splitlines())}
    failed = {name: (r.get("outcome"), r.get("reason")) for name, r in rows.items() if not r.get("passed")}
    assert proc.returncode == 0 and not failed, (failed, "".join(stderr[-20:]))
    names = [
        p.name
        for d in shipped
        for p in ([SCENARIOS / d] if d.endswith(".yaml") else (SCENARIOS / d).glob("*.yaml"))
    ]
    assert sorted(rows) == sorted([*names, "slalom.yaml"])
    assert rows["slalom.yaml"]["outcome"] == "reached"
    assert all(r.get("missed_deadlines", 0) == 0 for r in rows.values()), rows
    # One client per robot name across the warm stack (robot and r1/r2 of two_robots.yaml).
    assert len(reports) == len(clients) >= 3 and codes == [0] * len(clients), (codes, reports)
    for report in reports:
        assert report["refused"] == {}, report
        assert max(report["largest"].values()) <= CONSTRAINED_MESSAGE_BYTES, report
        leaves = sorted(key.split("/", 2)[2] for key in report["largest"])  # P/N/<leaf>
        assert leaves == ["cmd/wheels", "controller/status", "odom", "path/part/*", "srv/robot"], report
