"""SimLoop through an in-memory bus with a virtual clock: exact ticks, deadlines, watchdog, services.

No network and no sleeping: the clock moves only while the loop waits (tests/sim/membus.py), so
every deadline and pacing target is asserted to the tick. The process shell over Zenoh is tested
in test_sim_node.py and tests/bus/test_conformance.py.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import REPO
from tests.sim.membus import Driver, MemoryBus
from turnpath_hil.bus.convert import world_message
from turnpath_hil.bus.keys import Keys
from turnpath_hil.bus.messages import (
    LoadRequest,
    Odometry,
    PoseMsg,
    ResetRequest,
    RobotDescription,
    RobotUrdf,
    ServiceReply,
    SimStatus,
    StepRequest,
    TeleportRequest,
    WatchdogEvent,
    WorldMessage,
)
from turnpath_hil.scenario import Scenario, load_scenario
from turnpath_hil.sim.lidar import LidarConfig
from turnpath_hil.sim.loop import COUNTERS, SERVICES, CommandIn, SimConfig, SimLoop, robot_namespaces

SCENARIO = """\
name: box
bounds: [0, 0, 4, 3]
safety_radius: 0.2
robot:
  start: [1.0, 1.5, 0.0]
goal: [3.5, 1.5]
obstacles:
  - polygon: [[2, 0.2], [2.5, 0.2], [2.5, 0.7], [2, 0.7]]
  - circle: [3, 2.5, 0.2]
"""
KEYS = Keys("t", "r1")
TWO_ROBOTS = REPO / "scenarios" / "families" / "two_robots.yaml"


@pytest.fixture
def box(tmp_path: Path) -> Scenario:
    path = tmp_path / "box.yaml"
    path.write_text(SCENARIO)
    return load_scenario(path)


@contextmanager
def sim_loop(bus: MemoryBus, scenario: Scenario, **config: Any) -> Iterator[SimLoop]:
    """A loop on ``bus`` (its clock both for deadlines and the clock messages); no lidar unless asked."""
    config.setdefault("lidar", None)
    loop = SimLoop(
        scenario, SimConfig(**config), KEYS, bus, bus, stop=bus.stop, clock=bus.clock, wall_clock=bus.clock
    )
    with loop:
        yield loop


def odom_ticks(bus: MemoryBus, robot: int = 0) -> list[int]:
    return [m.tick for m in bus.of("odom", robot)]


def test_tick_limit_is_the_smaller_of_max_ticks_and_duration() -> None:
    assert SimConfig().tick_limit is None
    assert SimConfig(duration_s=0.1).tick_limit == 5
    assert SimConfig(duration_s=0.1, max_ticks=3).tick_limit == 3
    assert SimConfig(duration_s=0.101).tick_limit == 6  # the first tick boundary at or past it


def test_services_are_a_table_in_declaration_order() -> None:
    assert SERVICES == (
        "reset",
        "pause",
        "resume",
        "step",
        "load",
        "status",
        "world",
        "teleport",
        "robot",
        "urdf",
    )


# -- lockstep ---------------------------------------------------------------------------------------
def test_lockstep_publishes_each_tick_then_waits_for_its_command(box: Scenario) -> None:
    bus = MemoryBus()
    Driver(bus, latency_s=0.1)
    with sim_loop(bus, box, max_ticks=10) as loop:
        assert loop.run() == 0
        assert loop.engine.tick == 10
        counters = loop.status().counters
    assert odom_ticks(bus) == list(range(10))
    # Each tick goes out as soon as the previous one's command came: 0.1 s apart, not 0.5 (the deadline).
    assert [t for _, t in bus.when("odom")] == pytest.approx([0.1 * k for k in range(10)])
    assert [p.topic for p in bus.published if p.message.tick == 0] == ["odom", "ground_truth", "clock"]
    assert [m.wall for m in bus.of("clock")] == [t for _, t in bus.when("clock")]
    assert (counters["ticks"], counters["commands"], counters["missed_deadlines"]) == (10, 10, 0)


def test_stale_and_future_ticks_are_rejected_counted_and_change_nothing(box: Scenario) -> None:
    bus = MemoryBus()

    def controller(odo: Odometry) -> None:
        if odo.tick > 0:
            bus.wheels(odo.tick - 1, 9.0, 9.0)  # stale
        bus.wheels(odo.tick + 1, 7.0, 7.0)  # future
        bus.wheels(odo.tick, 2.0, 3.0)

    bus.on("odom", controller)
    with sim_loop(bus, box, max_ticks=5) as loop:
        loop.run()
        counters = loop.status().counters
        assert loop.engine.robots[0].wheel_target() == (2.0, 3.0)
    assert counters[f"rejected:{KEYS.cmd_wheels}:stale_tick"] == 4
    assert counters[f"rejected:{KEYS.cmd_wheels}:future_tick"] == 5
    assert (counters["rejected"], counters["commands"], counters["missed_deadlines"]) == (9, 5, 0)
    assert bus.published[-1].at == 0.0  # every tick's command came at once: no deadline waited for


@pytest.mark.parametrize(("on_miss", "held"), [("hold", (4.0, 4.0)), ("zero", (0.0, 0.0))])
def test_a_missed_deadline_holds_or_zeroes_the_last_command(
    box: Scenario, on_miss: str, held: tuple[float, float]
) -> None:
    bus = MemoryBus()
    Driver(bus, left=4.0, right=4.0, silent=lambda tick: tick == 3)
    with sim_loop(bus, box, max_ticks=6, on_miss=on_miss, tick_deadline_s=0.5) as loop:
        targets: dict[int, tuple[float, float]] = {}
        bus.on("odom", lambda odo: targets.setdefault(odo.tick, loop.engine.robots[0].wheel_target()))
        loop.run()
        counters = loop.status().counters
    assert bus.when("odom") == [(0, 0.0), (1, 0.0), (2, 0.0), (3, 0.0), (4, 0.5), (5, 0.5)]
    assert targets[4] == held  # what tick 3 ran with
    assert (counters["missed_deadlines"], counters["commands"], counters["ticks"]) == (1, 5, 6)


def test_the_watchdog_fires_after_exactly_cmd_timeout_of_sim_time_once_and_rearms(box: Scenario) -> None:
    bus = MemoryBus()
    Driver(bus, left=5.0, right=5.0, silent=lambda tick: 5 <= tick < 30 or tick >= 40)
    with sim_loop(bus, box, max_ticks=70, cmd_timeout_s=0.25, tick_deadline_s=0.05) as loop:
        targets: dict[int, tuple[float, float]] = {}
        bus.on("odom", lambda odo: targets.setdefault(odo.tick, loop.engine.robots[0].wheel_target()))
        loop.run()
        counters = loop.status().counters
    events = bus.of("watchdog")
    # Last commands at ticks 4 and 39; 0.25 s is 12.5 ticks at 50 Hz: the first boundary past it is +13.
    assert [e.tick for e in events] == [17, 52]
    assert all(isinstance(e, WatchdogEvent) and e.idle_s == pytest.approx(0.26) for e in events)
    assert events[0].reason == "no valid command for 0.260 s of sim time (timeout 0.25 s)"
    assert targets[17] == (5.0, 5.0) and targets[18] == (0.0, 0.0)  # tick 17 ran with the wheels at zero
    assert counters["watchdog_events"] == 2
    assert counters["missed_deadlines"] == (30 - 5) + (70 - 40)


def test_the_watchdog_waits_for_a_first_command(box: Scenario) -> None:
    bus = MemoryBus()
    Driver(bus, silent=lambda tick: tick < 40)
    with sim_loop(bus, box, max_ticks=45, tick_deadline_s=0.01) as loop:
        loop.run()
        assert loop.status().counters["watchdog_events"] == 0
    assert bus.of("watchdog") == []


# -- pause, step, resume --------------------------------------------------------------------------
def test_step_n_answers_after_n_ticks_and_stays_paused_until_resume(box: Scenario) -> None:
    bus = MemoryBus()
    refused = []
    bus.on("odom", lambda odo: refused.append(bus.call("step", StepRequest(n=2))) if odo.tick == 6 else None)
    Driver(bus)
    step = bus.call("step", StepRequest(n=3))
    busy = bus.call("step", StepRequest(n=1))
    resume = bus.call("resume", delay_s=2.0)
    with sim_loop(bus, box, max_ticks=8, start_paused=True) as loop:
        loop.run()
    reply = bus.reply_of(step)
    assert (reply.ok, reply.tick, reply.t) == (True, 3, pytest.approx(0.06))
    assert bus.answer(step).at == 0.0
    assert bus.reply_of(busy).error == "busy: a step request is still running"
    assert bus.when("odom")[2:5] == [(2, 0.0), (3, 2.0), (4, 2.0)]  # nothing while paused
    assert odom_ticks(bus) == list(range(8))
    assert bus.reply_of(resume).ok
    assert bus.reply_of(refused[0]) == ServiceReply(
        ok=False, error="not_paused: step needs a paused simulator (call pause first)", tick=6, t=0.12
    )


def test_a_pause_while_waiting_abandons_the_tick_and_publishes_it_again(box: Scenario) -> None:
    bus = MemoryBus()
    seen: list[int] = []

    def pause_at_2(odo: Odometry) -> None:
        seen.append(odo.tick)
        if odo.tick == 2 and seen.count(2) == 1:
            bus.call("pause")
            bus.call("resume", delay_s=1.0)

    bus.on("odom", pause_at_2)  # before the driver: the pause is handled before tick 2's command
    Driver(bus)
    with sim_loop(bus, box, max_ticks=4) as loop:
        loop.run()
        counters = loop.status().counters
    assert bus.when("odom") == [(0, 0.0), (1, 0.0), (2, 0.0), (2, 1.0), (3, 1.0)]
    assert (counters["ticks"], counters["missed_deadlines"], counters["rejected"]) == (4, 0, 0)
    # Tick 2's first command, queued behind the pause, is taken while paused (it is for the tick the
    # loop is at), the second one on the replay: 0, 1, 2, 2, 3.
    assert counters["commands"] == 5


# -- reset, teleport, load ------------------------------------------------------------------------
def test_reset_restarts_the_tick_at_the_pose_and_disarms_the_watchdog(box: Scenario) -> None:
    bus = MemoryBus()
    calls = {}

    def reset_at_10(odo: Odometry) -> None:
        if odo.tick == 10 and "reset" not in calls:
            calls["outside"] = bus.call("reset", ResetRequest(PoseMsg(9.0, 1.0, 0.0)))
            calls["reset"] = bus.call("reset", ResetRequest(PoseMsg(2.0, 1.0, 0.5)))
            driver.silent = lambda tick: True  # silent from now on: the watchdog would fire if armed

    bus.on("odom", reset_at_10)  # before the driver's reaction
    driver = Driver(bus, left=5.0, right=5.0)
    with sim_loop(bus, box, max_ticks=40, tick_deadline_s=0.01) as loop:
        loop.run()
        counters = loop.status().counters
    assert odom_ticks(bus) == list(range(11)) + list(range(30))
    reply = bus.reply_of(calls["reset"])
    assert (reply.ok, reply.tick, reply.t) == (True, 0, 0.0)
    assert bus.reply_of(calls["outside"]).error == "out_of_bounds: pose (9, 1) is outside the world"
    first = bus.of("odom")[11]
    assert (first.tick, first.x, first.y, first.yaw, first.v_m_s) == (0, 2.0, 1.0, 0.5, 0.0)
    assert bus.of("watchdog") == []  # 30 silent ticks after the reset: disarmed
    assert (counters["ticks"], counters["commands"], counters["missed_deadlines"]) == (40, 10, 30)
    assert counters["srv:reset"] == 2


def test_a_reset_interrupts_a_running_step(box: Scenario) -> None:
    bus = MemoryBus(horizon_s=1.0)
    Driver(bus, silent=lambda tick: tick == 2)
    step = bus.call("step", StepRequest(n=5))
    reset = bus.call("reset", delay_s=0.2)  # arrives while tick 2 waits for its command
    with sim_loop(bus, box, max_ticks=3, start_paused=True, tick_deadline_s=0.5) as loop:
        loop.run()
        assert loop.paused
    interrupted = ServiceReply(ok=False, error="interrupted: the simulator was reset", tick=0, t=0.0)
    assert bus.reply_of(step) == interrupted
    assert bus.reply_of(reset).ok
    assert odom_ticks(bus) == [0, 1, 2]


def test_teleport_keeps_tick_and_odometry_and_publishes_the_tick_again(box: Scenario) -> None:
    bus = MemoryBus()
    calls = {}

    def teleport_at_5(odo: Odometry) -> None:
        if odo.tick == 5 and "teleport" not in calls:
            calls["outside"] = bus.call("teleport", TeleportRequest(PoseMsg(1.0, -1.0, 0.0)))
            calls["teleport"] = bus.call("teleport", TeleportRequest(PoseMsg(3.0, 2.0, 0.5)))

    bus.on("odom", teleport_at_5)
    Driver(bus, left=5.0, right=5.0)
    with sim_loop(bus, box, max_ticks=8) as loop:
        loop.run()
        counters = loop.status().counters
    assert odom_ticks(bus) == [0, 1, 2, 3, 4, 5, 5, 6, 7]
    odo, truth = bus.of("odom"), bus.of("ground_truth")
    estimate = [(o.x, o.y, o.yaw, o.v_m_s, o.w_rad_s) for o in odo]
    assert estimate[6] == estimate[5]  # the encoders cannot see a teleport (the wheels stopped, though)
    assert (truth[6].x, truth[6].y, truth[6].yaw) == pytest.approx((3.0, 2.0, 0.5), abs=1e-6)
    assert bus.reply_of(calls["teleport"]) == ServiceReply(ok=True, error="", tick=5, t=0.1)
    assert bus.reply_of(calls["outside"]).error == "out_of_bounds: pose (1, -1) is outside the world"
    # Tick 5's command, queued behind the teleport, is taken on the replay; the replay's own one is stale.
    assert (counters["ticks"], counters["commands"]) == (8, 8)
    assert counters[f"rejected:{KEYS.cmd_wheels}:stale_tick"] == 1


def test_load_swaps_the_world_and_restarts_time(box: Scenario, tmp_path: Path) -> None:
    other = tmp_path / "other.yaml"
    other.write_text(SCENARIO.replace("name: box", "name: other").replace("1.0, 1.5, 0.0", "0.5, 0.5, 0.0"))
    bus = MemoryBus()
    calls = [
        bus.call("load", LoadRequest(str(tmp_path / "none.yaml"))),
        bus.call("load", LoadRequest("/etc/passwd")),
        bus.call("load", LoadRequest(str(TWO_ROBOTS))),
        bus.call("load", LoadRequest(str(other))),
        bus.call("world"),
        bus.call("status"),
    ]
    with sim_loop(bus, box, max_ticks=1, start_paused=True) as loop:
        loop.run_once()
        assert loop.engine.robots[0].start.x == 0.5
    missing, wrong, two, good, world, status = (bus.answer(c).message for c in calls)
    assert missing.error == f"scenario: {tmp_path / 'none.yaml'}: no such file"
    assert wrong.error == "bad_value: scenario files end in .yaml or .yml, got '/etc/passwd'"
    assert two.error == "bad_value: this simulator serves robots ['r1'], the scenario has ['r1', 'r2']"
    assert good == ServiceReply(ok=True, error="", tick=0, t=0.0)
    assert isinstance(world, WorldMessage) and world == world_message(load_scenario(other))
    assert isinstance(status, SimStatus)
    assert (status.scenario, status.tick, status.paused) == ("other", 0, True)
    assert status.counters["srv:load"] == 4


def _drive(bus: MemoryBus) -> list[tuple[str, Any]]:
    """Every per-tick output after the last time the tick restarted at 0, as (topic, message)."""
    kept = ("odom", "ground_truth", "scan", "contacts")
    out = [(p.topic, p.message) for p in bus.published if p.topic in kept]
    starts = [k for k, (topic, m) in enumerate(out) if topic == "odom" and m.tick == 0]
    return out[starts[-1] :]


def test_load_runs_the_new_scenario_bit_for_bit_as_a_fresh_simulator(box: Scenario, tmp_path: Path) -> None:
    """``load`` with a seed = a simulator started on that file with that seed: every odometry
    (noisy encoders: the generator is reseeded), ground truth, scan and contact of the drive is
    equal to the last bit, after another scenario ran in the same loop with another seed."""
    other = tmp_path / "other.yaml"
    other.write_text(SCENARIO.replace("name: box", "name: other").replace("1.0, 1.5, 0.0", "1.4, 0.45, 0.05"))
    noisy = {
        "encoder_noise_rad": 0.002,
        "wheel_slip": 0.02,
        "lidar": LidarConfig(beams=90),
        "tick_deadline_s": 0.01,
    }
    fresh_bus = MemoryBus()
    Driver(fresh_bus, left=7.0, right=7.0)
    with sim_loop(fresh_bus, load_scenario(other), max_ticks=150, seed=7, **noisy) as loop:
        loop.run()
    fresh = _drive(fresh_bus)

    warm_bus = MemoryBus()
    calls: dict[str, Any] = {}

    def load_at_40(odo: Odometry) -> None:
        if odo.tick == 40 and "load" not in calls:
            calls["pause"] = warm_bus.call("pause")
            calls["load"] = warm_bus.call("load", LoadRequest(str(other), seed=7))
            calls["resume"] = warm_bus.call("resume")

    warm_bus.on("odom", load_at_40)
    Driver(warm_bus, left=7.0, right=7.0)
    with sim_loop(warm_bus, box, max_ticks=40 + 150, seed=3, **noisy) as loop:
        loop.run()
        assert loop.scenario.name == "other" and loop.status().tick == 150
    assert warm_bus.reply_of(calls["load"]) == ServiceReply(ok=True, error="", tick=0, t=0.0)
    warm = _drive(warm_bus)
    assert [m.tick for t, m in warm if t == "odom"] == list(range(150))
    assert any(t == "contacts" for t, _ in fresh)  # the drive ends against the obstacle
    assert warm == fresh
    # without the seed the simulator's own --seed (3) is used: the noise differs
    again = MemoryBus()
    Driver(again, left=7.0, right=7.0)
    load = again.call("load", LoadRequest(str(other)))
    with sim_loop(again, box, max_ticks=150, seed=3, **noisy) as loop:
        loop.run()
    assert again.reply_of(load).ok
    assert [m for t, m in _drive(again) if t == "odom"] != [m for t, m in fresh if t == "odom"]


# -- the answering services and the counters ------------------------------------------------------
def test_robot_and_world_services_answer_what_the_engine_runs(box: Scenario) -> None:
    bus = MemoryBus()
    robot, urdf, world = bus.call("robot"), bus.call("urdf"), bus.call("world")
    with sim_loop(bus, box, start_paused=True, max_wheel_accel_rad_s2=60.0, control_hz=40) as loop:
        loop.run_once()
        model = loop.engine.robots[0].model
    description = bus.answer(robot).message
    assert isinstance(description, RobotDescription)
    assert description == RobotDescription(
        name="r1",
        wheel_radius_m=model.wheel_radius_m,
        wheel_separation_m=model.wheel_separation_m,
        max_wheel_speed_rad_s=model.max_wheel_speed_rad_s,
        max_wheel_accel_rad_s2=60.0,
        max_wheel_torque_nm=model.max_wheel_torque_nm,
        footprint_radius_m=model.footprint_radius_m,
        control_hz=40,
    )
    # The URDF text is a service of its own (the description fits a small client's buffer).
    assert bus.answer(urdf).message == RobotUrdf(
        name="r1", urdf=Path(model.urdf_path).read_text(encoding="utf-8")
    )
    assert bus.answer(world).message == world_message(box)


def test_malformed_inputs_are_rejected_by_reason_and_counted(box: Scenario) -> None:
    bus = MemoryBus()
    for payload in (b"not json", b'{"v":1,"tick":0,"left_rad_s":NaN,"right_rad_s":0}'):
        bus.send(CommandIn("wheels", payload))
    bus.send(CommandIn("twist", b"[]"))
    pause = bus.call("pause", raw=b"abc")
    step = bus.call("step", raw=b"{")
    teleport = bus.call("teleport", raw=b'{"v":1,"pose":{"x":NaN,"y":0,"yaw":0}}')
    status = bus.call("status")
    with sim_loop(bus, box, start_paused=True) as loop:
        loop.run_once()
    assert bus.answer(pause).error == "rejected:unexpected_payload: pause takes no payload, got 3 bytes"
    assert bus.answer(step).error is not None and bus.answer(step).error.startswith("rejected:not_json: ")
    assert bus.answer(teleport).error == "rejected:not_finite: JSON constant NaN is not allowed"
    assert bus.answer(status).message.counters == {
        **dict.fromkeys(COUNTERS, 0),
        "inbox_overflow": 0,
        "rejected": 6,
        f"rejected:{KEYS.cmd_wheels}:not_json": 1,
        f"rejected:{KEYS.cmd_wheels}:not_finite": 1,
        f"rejected:{KEYS.cmd_twist}:bad_type": 1,
        f"rejected:{KEYS.sim_service('pause')}:unexpected_payload": 1,
        f"rejected:{KEYS.sim_service('step')}:not_json": 1,
        f"rejected:{KEYS.teleport}:not_finite": 1,
        "srv:status": 1,
    }


def test_inbox_overflow_shows_in_the_status(box: Scenario) -> None:
    bus = MemoryBus(limit=2)
    for _ in range(5):
        bus.send(CommandIn("wheels", b"x"))
    status = bus.call("status", delay_s=0.4)  # the second wait on the inbox
    with sim_loop(bus, box, start_paused=True) as loop:
        loop.run_once()
        loop.run_once()
    counters = bus.answer(status).message.counters
    assert (counters["inbox_overflow"], counters["rejected"]) == (3, 2)


# -- realtime ---------------------------------------------------------------------------------------
def test_realtime_paces_ticks_by_the_clock_and_takes_any_tick(box: Scenario) -> None:
    bus = MemoryBus()
    bus.on("odom", lambda odo: bus.wheels(999, 3.0, 3.0, delay_s=0.002) if odo.tick == 2 else None)
    with sim_loop(bus, box, mode="realtime", rtf=2.0, max_ticks=6) as loop:
        loop.run()
        counters = loop.status().counters
        assert loop.engine.robots[0].wheel_target() == (3.0, 3.0)
    assert [t for _, t in bus.when("odom")] == pytest.approx([0.01 * k for k in range(6)])  # 50 Hz at 2x
    assert (counters["commands"], counters["rejected"], counters["realtime_overruns"]) == (1, 0, 0)


def test_realtime_far_behind_reanchors_instead_of_racing(box: Scenario) -> None:
    bus = MemoryBus()

    def slow_host(odo: Odometry) -> None:
        if odo.tick == 5:
            bus.now += 1.0

    bus.on("odom", slow_host)
    with sim_loop(bus, box, mode="realtime", max_ticks=8) as loop:
        loop.run()
        assert loop.status().counters["realtime_overruns"] == 1
    times = [t for _, t in bus.when("odom")]
    assert times == pytest.approx([0.0, 0.02, 0.04, 0.06, 0.08, 0.10, 1.12, 1.14])


# -- several robots -----------------------------------------------------------------------------------
def test_lockstep_waits_for_every_robot_and_counts_a_miss_per_robot() -> None:
    two = load_scenario(TWO_ROBOTS)
    bus = MemoryBus()
    Driver(bus, robot=0)
    Driver(bus, robot=1, silent=lambda tick: tick == 2, latency_s=0.1)
    with sim_loop(bus, two, max_ticks=5, tick_deadline_s=0.5) as loop:
        loop.run()
        counters = loop.status().counters
        assert loop.names == ["r1", "r2"]
    assert [t for _, t in bus.when("odom", robot=1)] == pytest.approx([0.0, 0.1, 0.2, 0.7, 0.8])
    assert [p.topic for p in bus.published if p.message.tick == 0] == [
        "odom", "odom", "ground_truth", "ground_truth", "clock"
    ]  # fmt: skip
    missed = [counters[f"missed_deadlines{suffix}"] for suffix in ("", ":r1", ":r2")]
    assert missed == [1, 0, 1]
    assert (counters["commands:r1"], counters["commands:r2"], counters["commands"]) == (5, 4, 9)


# -- stop -----------------------------------------------------------------------------------------------
def test_a_stop_wakes_a_lockstep_wait_and_a_pending_step_is_answered(box: Scenario) -> None:
    bus = MemoryBus()
    step = bus.call("step", StepRequest(n=3))
    bus.on("odom", lambda odo: bus.signal(delay_s=0.1) if odo.tick == 1 else None)
    Driver(bus, silent=lambda tick: tick >= 1)
    with sim_loop(bus, box, start_paused=True) as loop:
        assert loop.run() == 0
        assert loop.engine.tick == 1 and loop.status().counters["missed_deadlines"] == 0
        assert bus.now == pytest.approx(0.1)  # woken, not timed out (the deadline is 0.5 s)
    assert bus.reply_of(step) == ServiceReply(ok=False, error="simulator stopped", tick=1, t=0.02)


def test_a_lidar_sweep_goes_out_every_control_hz_over_rate_ticks(box: Scenario) -> None:
    bus = MemoryBus()
    Driver(bus)
    with sim_loop(bus, box, max_ticks=21, lidar=LidarConfig(rate_hz=5.0, range_max_m=3.0)) as loop:
        loop.run()
    scans = bus.of("scan")
    assert [s.tick for s in scans] == [0, 10, 20]
    assert all(len(s.ranges) == 360 and s.range_max == 3.0 for s in scans)


def _drive_counting_rays(box: Scenario, heard: bool) -> tuple[list[tuple[float, ...]], int, int, int]:
    """21 ticks with a 5 Hz lidar: (ground truth, scans published, scans cast, clock messages)."""
    bus = MemoryBus()
    if not heard:
        bus.unheard.update(("scan", "clock"))
    Driver(bus)
    cast = []
    with sim_loop(bus, box, max_ticks=21, lidar=LidarConfig(rate_hz=5.0, range_max_m=3.0)) as loop:
        real_scans = loop.engine.scans

        def counted(robots: Any) -> Any:
            cast.extend(robot.index for robot in robots)
            return real_scans(robots)

        loop.engine.scans = counted  # type: ignore[method-assign]  # counting the sweeps cast
        loop.run()
    truth = [(g.tick, g.x, g.y, g.yaw) for g in bus.of("ground_truth")]
    return truth, len(bus.of("scan")), len(cast), len(bus.of("clock"))


def test_no_clock_and_no_rays_for_what_nobody_subscribes_to(box: Scenario) -> None:
    """A clock or scan message nobody would receive is skipped (no lidar rays cast for it), and
    nothing else changes: the ground truth of the drive is the same tick for tick."""
    heard, unheard = _drive_counting_rays(box, True), _drive_counting_rays(box, False)
    assert heard[1:] == (3, 3, 21) and unheard[1:] == (0, 0, 0)
    assert heard[0] == unheard[0] and len(heard[0]) == 21


def test_each_robot_is_served_under_its_name_and_robot_is_renamed_by_the_robot_flag(box: Scenario) -> None:
    two = load_scenario(TWO_ROBOTS)
    assert robot_namespaces(box) == ["robot"] and robot_namespaces(box, "r7") == ["r7"]
    assert robot_namespaces(two) == ["r1", "r2"] == robot_namespaces(two, "r7")  # no robot named robot
    renamed = dataclasses.replace(
        two, robots=(dataclasses.replace(two.robots[0], name="robot"), two.robots[1])
    )
    assert robot_namespaces(renamed, "r3") == ["r3", "r2"]
    clash = "robot namespaces must differ, got ['r2', 'r2'] (--robot r2)"
    with pytest.raises(ValueError, match=re.escape(clash)):
        robot_namespaces(renamed, "r2")
