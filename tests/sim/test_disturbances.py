"""The scenario's ``disturbances:`` block: the loader's checks, each model's effect on the real
engine (PyBullet), the loop's lockstep and watchdog under them, and reproducibility by seed
through ``simulate`` (the physics checks stay in process: cheap)."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import turnpath_hil as th
from tests.sim.membus import Driver, MemoryBus
from tests.sim.test_loop import sim_loop
from turnpath_hil.disturbances import Disturbances, FloorPatch, Push
from turnpath_hil.errors import ScenarioError
from turnpath_hil.kinematics import PlanarPose
from turnpath_hil.scenario import Scenario, load_scenario
from turnpath_hil.sim.disturb import CommandChannel, OdometryGate, push_steps
from turnpath_hil.sim.engine import SimEngine
from turnpath_hil.world import Bounds, World

OPEN = """\
name: open
units: {units}
bounds: [0, 0, {side}, {side}]
robot:
  start: [{x0}, {y0}, 0.0]
goal: [{x1}, {y0}]
safety_radius: {radius}
"""


def open_world(tmp_path: Path, block: str = "", units: str = "m") -> Path:
    """A 3 m open square, start (0.5, 1.5), goal (2.5, 1.5), in ``units``, with ``block`` appended."""
    k = {"m": 1, "cm": 100, "mm": 1000}[units]
    text = OPEN.format(units=units, side=3 * k, x0=0.5 * k, y0=1.5 * k, x1=2.5 * k, radius=0.2 * k)
    path = tmp_path / "open.yaml"
    path.write_text(text + block)
    return path


@pytest.mark.parametrize(
    ("block", "message"),
    [
        ("disturbances: [1]", "disturbances: must be a mapping, got [1]"),
        (
            "disturbances:\n  comand_loss: 0.1",
            "disturbances.comand_loss: unknown key, did you mean 'command_loss'?",
        ),
        ("disturbances:\n  command_loss: 1.5", "disturbances.command_loss: must be within 0..1, got 1.5"),
        ("disturbances:\n  odometry_loss: -0.1", "disturbances.odometry_loss: must be within 0..1, got -0.1"),
        (
            "disturbances:\n  command_delay_ticks: 2.5",
            "disturbances.command_delay_ticks: must be a whole number of ticks, got 2.5",
        ),
        (
            "disturbances:\n  command_delay_jitter_ticks: 5000",
            "disturbances.command_delay_jitter_ticks: must be within 0..1000 ticks, got 5000",
        ),
        (
            "disturbances:\n  encoder_noise_rad: .nan",
            "disturbances.encoder_noise_rad: must be finite, got nan",
        ),
        ("disturbances:\n  lidar_noise_m: yes", "disturbances.lidar_noise_m: must be a number, got True"),
        ("disturbances:\n  pushes: {}", "disturbances.pushes: must be a list of pushes, got {}"),
        (
            "disturbances:\n  pushes: [{robot: robt, at_s: 1, force_n: [0, 5], duration_s: 0.2}]",
            "disturbances.pushes[0].robot: names no robot of the scenario, got 'robt', did you mean 'robot'?",
        ),
        (
            "disturbances:\n  pushes: [{at_s: 1, force_n: [0, 5]}]",
            "disturbances.pushes[0].duration_s: is required",
        ),
        (
            "disturbances:\n  pushes: [{at_s: 1, force_n: [5], duration_s: 0.2}]",
            "disturbances.pushes[0].force_n: must be a list of 2 numbers [fx, fy in N, world frame], got [5]",
        ),
        (
            "disturbances:\n  pushes: [{at_s: 1, force_n: [0, 5], duration_s: 0}]",
            "disturbances.pushes[0].duration_s: must be within (0, 1e7] s, got 0",
        ),
        (
            "disturbances:\n  pushes: [{at_s: 1, force_n: [2000, 0], duration_s: 1}]",
            "disturbances.pushes[0].force_n: must be at most 1000 N, got [2000, 0]",
        ),
        (
            "disturbances:\n  floor: [{polygon: [[0, 0], [1, 0]], friction: 0.1}]",
            "disturbances.floor[0].polygon: needs at least 3 points, got 2",
        ),
        (
            "disturbances:\n  floor: [{polygon: [[0, 0], [1, 0], [1, 1]], friction: 0}]",
            "disturbances.floor[0].friction: must be within (0, 10], got 0",
        ),
        (
            "disturbances:\n  floor: [{polygon: [[0, 0], [1, 0], [1, 1]]}]",
            "disturbances.floor[0].friction: is required",
        ),
        (
            "disturbances:\n  floor: [{polygon: [[0, 0], [1, 0], [1, 1]], friction: 0.1, mu: 1}]",
            "disturbances.floor[0].mu: unknown key (allowed: polygon, friction)",
        ),
    ],
    ids=lambda v: v if len(v) < 40 else None,
)
def test_a_bad_disturbance_names_file_field_and_value(tmp_path: Path, block: str, message: str) -> None:
    path = open_world(tmp_path, block)
    with pytest.raises(ScenarioError, match=re.escape(f"open.yaml: {message}")):
        load_scenario(path)


def test_pushes_name_their_robot_when_there_are_several(tmp_path: Path) -> None:
    two = (Path(__file__).parents[2] / "scenarios" / "families" / "two_robots.yaml").read_text()
    path = tmp_path / "two.yaml"
    path.write_text(two + "\ndisturbances:\n  pushes: [{at_s: 1, force_n: [0, 5], duration_s: 0.2}]\n")
    names = ", ".join(r.name for r in load_scenario(TWO).robots)
    with pytest.raises(
        ScenarioError, match=re.escape(f"pushes[0].robot: is required with several robots ({names})")
    ):
        load_scenario(path)
    second = load_scenario(TWO).robots[1].name
    path.write_text(
        two + f"\ndisturbances:\n  pushes: [{{robot: {second}, at_s: 1, force_n: [0, 5], duration_s: 0.2}}]\n"
    )
    assert load_scenario(path).disturbances.pushes[0].robot == 1


TWO = Path(__file__).parents[2] / "scenarios" / "families" / "two_robots.yaml"


def test_polygons_are_in_the_file_units_and_suffixed_keys_in_their_own(tmp_path: Path) -> None:
    block = """
disturbances:
  command_delay_ticks: 2
  lidar_noise_m: 0.01
  pushes: [{at_s: 3.0, force_n: [0.0, 5.0], duration_s: 0.2}]
  floor: [{polygon: [[0, 0], [50, 0], [50, 50], [0, 50]], friction: 0.05}]
"""
    d = load_scenario(open_world(tmp_path, block, units="cm")).disturbances
    assert d.floor == (FloorPatch(((0.0, 0.0), (0.5, 0.0), (0.5, 0.5), (0.0, 0.5)), 0.05),)
    assert d.lidar_noise_m == 0.01  # metres, as the key says, whatever the file's units
    assert d.pushes == (Push(robot=0, at_s=3.0, force_n=(0.0, 5.0), duration_s=0.2),)
    assert d.command_delay_ticks == 2 and d.active and d.random  # (lidar noise draws)
    assert not Disturbances(command_delay_ticks=2, pushes=d.pushes, floor=d.floor).random


# -- the pure models ------------------------------------------------------------------------------


@given(
    delay=st.integers(0, 5),
    jitter=st.integers(0, 5),
    loss=st.sampled_from([0.0, 0.3]),
    seed=st.integers(0, 2**32 - 1),
    arrivals=st.lists(st.integers(0, 3), min_size=1, max_size=40),
)
def test_commands_take_effect_in_order_delayed_by_delay_plus_at_most_jitter(
    delay: int, jitter: int, loss: float, seed: int, arrivals: list[int]
) -> None:
    ch = CommandChannel(delay, jitter, loss, np.random.default_rng(seed))
    tick, sent, applied = 0, [], []
    for k, gap in enumerate(arrivals):
        tick += gap
        fate = ch.arrive(tick, float(k), 0.0)
        sent.append((k, tick, fate))
        if fate == "now":
            applied.append((k, tick))
    # what the engine does each tick: the latest due command
    last = sent[-1][1] + delay + jitter + 1
    effects: dict[int, int] = dict(applied)
    for t in range(last + 1):
        due = ch.due(t)
        if due is not None:
            effects[int(due[0])] = t
    kept = [(k, t, f) for k, t, f in sent if f != "lost"]
    taken = sorted(effects.items())
    assert [t for _, t in taken] == sorted(t for _, t in taken)  # a later one never before an earlier one
    for k, effect in taken:
        arrived = next(t for kk, t, _ in kept if kk == k)
        assert arrived + delay <= effect  # never early
    assert not any(f == "lost" for k, _, f in sent if k in effects)
    assert ch.due(last + 100) is None


def test_odometry_of_tick_zero_always_goes_out() -> None:
    gate = OdometryGate(1.0, np.random.default_rng(0))
    assert [gate.withheld(t) for t in range(4)] == [False, True, True, True]


def test_a_push_covers_the_physics_steps_of_its_interval() -> None:
    assert push_steps(0.0, 0.01, 240) == (0, 3)
    assert push_steps(1.0, 1e-6, 240) == (240, 241)  # at least one step


# -- the models on the real engine ----------------------------------------------------------------


def drive(d: Disturbances, ticks: int = 150, left: float = 5.0, right: float = 5.0) -> SimEngine:
    """An engine in a 4 m open world, robot at (1, 2) heading +x, commanded each tick; left open."""
    e = SimEngine(World(Bounds(0, 0, 4, 4)), [PlanarPose(1.0, 2.0, 0.0)], disturbances=d)
    for _ in range(ticks):
        e.robots[0].receive_wheel_command(left, right)
        e.step_tick()
    return e


def test_a_push_moves_the_robot_and_the_encoders_do_not_see_it() -> None:
    with (
        drive(Disturbances()) as calm,
        drive(Disturbances(pushes=(Push(0, 1.0, (0.0, 10.0), 0.2),))) as pushed,
    ):
        assert abs(calm.robots[0].ground_truth().pose.y - 2.0) < 1e-3
        g, o = pushed.robots[0].ground_truth(), pushed.robots[0].odometry()
        assert (
            math.hypot(
                g.pose.x - calm.robots[0].ground_truth().pose.x,
                g.pose.y - calm.robots[0].ground_truth().pose.y,
            )
            > 0.05
        )
        assert abs(o.pose.y - 2.0) < 1e-3  # odometry: straight on, as the wheels turned
        assert pushed.robots[0].disturbance_totals()["pushes"] == 1


def test_a_slippery_floor_patch_changes_the_motion_only_where_it_lies() -> None:
    ice = ((0.0, 0.0), (4.0, 0.0), (4.0, 4.0), (0.0, 4.0))
    elsewhere = ((3.5, 3.5), (4.0, 3.5), (4.0, 4.0))
    with (
        drive(Disturbances(), ticks=60, left=10.0, right=10.0) as dry,
        drive(Disturbances(floor=(FloorPatch(ice, 0.02),)), ticks=60, left=10.0, right=10.0) as wet,
        drive(Disturbances(floor=(FloorPatch(elsewhere, 0.02),)), ticks=60, left=10.0, right=10.0) as far,
    ):
        dry_x, wet_x = dry.robots[0].ground_truth().pose.x - 1.0, wet.robots[0].ground_truth().pose.x - 1.0
        assert wet_x < 0.5 * dry_x  # the wheels spin on the ice
        assert (
            wet.robots[0].odometry().pose.x - 1.0 > 1.5 * wet_x
        )  # and the encoders count the spin as travel
        assert wet.robots[0].disturbance_totals()["floor_patch_ticks"] == 60
        # a patch the wheels never touch changes nothing
        assert far.robots[0].ground_truth() == dry.robots[0].ground_truth()
        assert far.robots[0].disturbance_totals()["floor_patch_ticks"] == 0


def test_a_delayed_command_takes_effect_that_many_ticks_late() -> None:
    with SimEngine(
        World(Bounds(0, 0, 4, 4)),
        [PlanarPose(1.0, 2.0, 0.0)],
        disturbances=Disturbances(command_delay_ticks=3),
    ) as e:
        assert e.robots[0].receive_wheel_command(5.0, 5.0) == "delayed"
        targets = []
        for _ in range(5):
            e.step_tick()
            targets.append(e.robots[0].wheel_target())
        # tick 0's command acts from tick 3's physics steps: the target read after steps 0..4
        assert targets == [(0.0, 0.0), (0.0, 0.0), (0.0, 0.0), (5.0, 5.0), (5.0, 5.0)]
        assert e.robots[0].disturbance_totals()["commands_delayed"] == 1


def test_a_lost_command_is_never_applied_and_the_last_one_holds() -> None:
    with SimEngine(
        World(Bounds(0, 0, 4, 4)), [PlanarPose(1.0, 2.0, 0.0)], disturbances=Disturbances(command_loss=1.0)
    ) as e:
        e.robots[0].apply_wheel_command(2.0, 2.0)  # (held, as if applied before)
        for _ in range(5):
            assert e.robots[0].receive_wheel_command(9.0, 9.0) == "lost"
            e.step_tick()
        assert e.robots[0].wheel_target() == (2.0, 2.0)
        assert e.robots[0].disturbance_totals()["commands_lost"] == 5


def test_lidar_noise_moves_returns_only(tmp_path: Path) -> None:
    world = World(Bounds(0, 0, 4, 4))
    with (
        SimEngine(world, [PlanarPose(1.0, 2.0, 0.0)]) as clean,
        SimEngine(world, [PlanarPose(1.0, 2.0, 0.0)], disturbances=Disturbances(lidar_noise_m=0.01)) as noisy,
    ):
        a, b = clean.robots[0].scan(), noisy.robots[0].scan()
        hits = np.array(a.hit)
        diff = np.array(b.ranges) - np.array(a.ranges)
        assert hits.any() and (~hits).any()
        assert np.all(diff[~hits] == 0.0)
        assert 0.005 < float(np.std(diff[hits])) < 0.02


# -- the loop: lockstep, watchdog -----------------------------------------------------------------


def test_lockstep_waits_for_no_command_on_a_tick_whose_odometry_was_lost(tmp_path: Path) -> None:
    scenario = dataclasses.replace(
        load_scenario(open_world(tmp_path)), disturbances=Disturbances(odometry_loss=0.3)
    )
    bus = MemoryBus()
    Driver(bus, left=3.0, right=3.0)
    with sim_loop(bus, scenario, max_ticks=100, tick_deadline_s=0.5) as loop:
        loop.run()
        lost = loop.engine.robots[0].disturbance_totals()["odometry_lost"]
        counters = loop.status().counters
    published = [m.tick for m in bus.of("odom")]
    assert 10 < lost < 60
    assert published[0] == 0 and len(published) == 100 - lost
    assert counters["missed_deadlines"] == 0  # nobody waited for an answer to a message never sent
    events = bus.of("disturbance")
    assert sum(e.odometry_lost for e in events) == lost
    assert not set(published) & {e.tick for e in events if e.odometry_lost}


def test_lost_commands_feed_no_watchdog(tmp_path: Path) -> None:
    scenario = dataclasses.replace(
        load_scenario(open_world(tmp_path)), disturbances=Disturbances(command_loss=0.5)
    )
    bus = MemoryBus()
    Driver(bus, left=3.0, right=3.0, silent=lambda tick: tick >= 20)
    with sim_loop(bus, scenario, max_ticks=60, tick_deadline_s=0.01, cmd_timeout_s=0.1) as loop:
        loop.run()
        totals = loop.engine.robots[0].disturbance_totals()
    assert 0 < totals["commands_lost"] < 20
    [event] = bus.of("watchdog")
    # the last command that was not lost armed the watchdog; 0.1 s = 5 ticks after it, it fired
    assert event.idle_s == pytest.approx(0.1)


# -- reproducible by seed, through simulate ---------------------------------------------------------


def randomised(tmp_path: Path) -> Scenario:
    d = Disturbances(
        command_delay_ticks=1,
        command_delay_jitter_ticks=2,
        command_loss=0.1,
        odometry_loss=0.05,
        encoder_noise_rad=0.001,
    )
    return dataclasses.replace(load_scenario(open_world(tmp_path)), disturbances=d)


def test_the_same_seed_gives_the_same_run_another_seed_another(tmp_path: Path) -> None:
    sc = randomised(tmp_path)
    a, b, c = th.simulate(sc, seed=4), th.simulate(sc, seed=4), th.simulate(sc, seed=5)
    assert a.truth_sha256 == b.truth_sha256 and a.disturbances == b.disturbances
    assert c.truth_sha256 != a.truth_sha256
    counts = a.disturbances
    assert counts["commands_delayed"] > 0 and counts["commands_lost"] > 0 and counts["odometry_lost"] > 0
    assert counts == a.robots[0].disturbances
    assert a.reached


def test_no_block_and_an_all_zero_block_run_bit_for_bit_alike(tmp_path: Path) -> None:
    zeros = (
        "\ndisturbances:\n  command_delay_ticks: 0\n  command_loss: 0\n  odometry_loss: 0.0\n  pushes: []\n"
    )
    plain = th.simulate(open_world(tmp_path))
    zero = th.simulate(open_world(tmp_path, zeros), seed=9)
    assert zero.truth_sha256 == plain.truth_sha256
    assert plain.disturbances == dict.fromkeys(plain.disturbances, 0)


def test_the_recording_carries_the_counts(tmp_path: Path) -> None:
    pytest.importorskip("mcap")
    from turnpath_hil.record.mcapfile import read_recording
    from turnpath_hil.record.summary import summary_of

    sc = randomised(tmp_path)
    live = th.simulate(sc, seed=2, record=tmp_path / "run.mcap")
    again = summary_of(read_recording(tmp_path / "run.mcap"))
    assert again.disturbances == live.disturbances and again.truth_sha256 == live.truth_sha256


DISTURBED = sorted((Path(__file__).parents[2] / "scenarios" / "disturbed").glob("*.yaml"))


@pytest.mark.parametrize("path", DISTURBED, ids=[p.stem for p in DISTURBED])
def test_the_shipped_disturbed_scenarios_pass_and_are_disturbed(path: Path) -> None:
    summary = th.simulate(path)
    assert summary.passed, summary.checks
    assert load_scenario(path).disturbances.active
    assert any(summary.disturbances.values())


def test_simulate_stops_a_robot_whose_commands_are_lost_like_the_simulator(tmp_path: Path) -> None:
    """simulate runs the simulator's watchdog: lost commands do not feed it (bit-identical to run)."""
    sc = dataclasses.replace(load_scenario(open_world(tmp_path)), disturbances=Disturbances(command_loss=0.9))
    summary = th.simulate(sc, seed=1)
    assert summary.watchdog_events > 0
    assert summary.disturbances["commands_lost"] > 10 * summary.watchdog_events


def test_several_robots_draw_their_own_streams_reproducibly() -> None:
    sc = load_scenario(TWO)
    d = Disturbances(command_delay_jitter_ticks=2, command_loss=0.1, odometry_loss=0.05)
    second = sc.robots[1].name
    pushed = dataclasses.replace(d, pushes=(Push(1, 2.0, (0.0, 3.0), 0.1),))
    a = th.simulate(dataclasses.replace(sc, disturbances=pushed), seed=3)
    b = th.simulate(dataclasses.replace(sc, disturbances=pushed), seed=3)
    assert a.truth_sha256 == b.truth_sha256
    by_robot = {r.robot: r.disturbances for r in a.robots}
    assert by_robot[second]["pushes"] == 1 and by_robot[sc.robots[0].name]["pushes"] == 0
    assert by_robot[second]["commands_lost"] > 0 and by_robot[sc.robots[0].name]["commands_lost"] > 0
    assert a.disturbances["commands_lost"] == sum(r["commands_lost"] for r in by_robot.values())
