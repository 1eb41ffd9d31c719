"""The run's summary recomputed from a recording alone, the way ``run`` computes it.

The launcher (:mod:`turnpath_hil.launcher.drive`) watches the bus and hands what it saw to
:func:`turnpath_hil.verdict.summarise`; here the same inputs are rebuilt from the raw channels:

* the world and R from the world service's reply, what is expected and each robot's goal and time
  limit from ``RunInfo``, how the run ended (early or not, parts lost, missed deadlines) from
  ``RunEnd``;
* per robot: ground-truth samples (its odometry when the recording holds no ground truth of it)
  fed in tick order to a fresh :class:`~turnpath_hil.verdict.RobotJudge` through the run's
  :class:`~turnpath_hil.verdict.Referee` (a contact at or before a sample's tick decides
  *collision* first, then the footprint of ``RunInfo`` against the world and the other robots),
  truth cut at the verdict, the raw payload bytes of those samples for the SHA-256; the path is the latest one
  answering goal ``seq`` 1, and every one of them is measured from the robot's position when it
  was recorded; ``controller_done`` is a
  ControllerStatus in mode ``done`` for that path's ``seq``.

So the outcome and every metric match ``run``'s own to the last digit; wall-clock fields
(``wall_time_s``, ``drive_wall_s``) are not in a recording and come out 0, ``endpoint`` and
``prefix`` are the recorder's.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TypeVar

from turnpath_hil.bus.codec import decode
from turnpath_hil.bus.convert import planned_path, segments_of, world_of
from turnpath_hil.bus.messages import (
    ContactEvent,
    ControllerStatus,
    DisturbanceEvent,
    GroundTruth,
    Odometry,
    PathMessage,
    RunEnd,
    RunInfo,
    WatchdogEvent,
    WorldMessage,
)
from turnpath_hil.errors import MessageError
from turnpath_hil.path_check import clearance_field
from turnpath_hil.planner.path import Segment
from turnpath_hil.record.mcapfile import Recording, RecordingError
from turnpath_hil.record.ros import kind_of
from turnpath_hil.verdict import (
    Expect,
    Footprint,
    Outcome,
    Referee,
    RobotJudge,
    RobotRecord,
    RunFacts,
    RunSummary,
    odometry_as_pose,
    stall_limit,
    summarise,
)

__all__ = ["summary_of"]

PLANNED_STEP_M = 0.005  # the planned path is sampled this densely for the cross-track error (as run)


@dataclass
class _Seen:
    truth: list[GroundTruth] = field(default_factory=list)
    truth_raw: list[bytes] = field(default_factory=list)
    contacts: list[ContactEvent] = field(default_factory=list)
    watchdogs: list[WatchdogEvent] = field(default_factory=list)
    odom: list[Odometry] = field(default_factory=list)
    odom_raw: list[bytes] = field(default_factory=list)
    disturbances: list[DisturbanceEvent] = field(default_factory=list)
    done: set[int] = field(default_factory=set)
    path: PathMessage | None = None
    #: every path for goal seq 1, with the robot's latest recorded position then
    paths: list[tuple[tuple[Segment, ...], tuple[float, float] | None]] = field(default_factory=list)
    path_seqs: set[int] = field(default_factory=set)
    from_odometry: bool = False  # judged from odometry (no ground truth of it recorded)


_M = TypeVar("_M")


def _decode(cls: type[_M], payload: bytes) -> _M | None:
    try:
        return decode(cls, payload)
    except MessageError:
        return None  # the launcher rejects what fails strict decoding too


def summary_of(rec: Recording) -> RunSummary:
    """The run's summary from ``rec``; :class:`RecordingError` when it lacks the world or RunInfo."""
    world: WorldMessage | None = None
    info: RunInfo | None = None
    end: RunEnd | None = None
    seen: dict[str, _Seen] = {}
    for m in rec.raw:
        kind = kind_of(rec.prefix, m.key)
        if kind is None:
            continue
        robot, leaf = kind
        if not robot:
            if leaf == "sim/srv/world" and world is None:
                world = _decode(WorldMessage, m.payload)
            elif leaf == "run/info" and info is None:
                info = _decode(RunInfo, m.payload)
            elif leaf == "run/end" and end is None:
                end = _decode(RunEnd, m.payload)
            continue
        if end is not None:
            continue  # after the run's end: not part of the run
        s = seen.setdefault(robot, _Seen())
        if leaf == "ground_truth":
            g = _decode(GroundTruth, m.payload)
            if isinstance(g, GroundTruth):
                s.truth.append(g)
                s.truth_raw.append(m.payload)
        elif leaf == "odom":
            o = _decode(Odometry, m.payload)
            if isinstance(o, Odometry):
                s.odom.append(o)
                s.odom_raw.append(m.payload)
        elif leaf == "contacts":
            c = _decode(ContactEvent, m.payload)
            if isinstance(c, ContactEvent):
                s.contacts.append(c)
        elif leaf == "watchdog":
            w = _decode(WatchdogEvent, m.payload)
            if isinstance(w, WatchdogEvent):
                s.watchdogs.append(w)
        elif leaf == "disturbance":
            d = _decode(DisturbanceEvent, m.payload)
            if isinstance(d, DisturbanceEvent):
                s.disturbances.append(d)
        elif leaf == "controller/status":
            st = _decode(ControllerStatus, m.payload)
            if isinstance(st, ControllerStatus) and st.mode == "done":
                s.done.add(st.path_seq)
        elif leaf == "path":
            p = _decode(PathMessage, m.payload)
            if isinstance(p, PathMessage) and p.goal_seq == 1:
                if p.status == "ok" and p.seq not in s.path_seqs:
                    s.path_seqs.add(p.seq)
                    pose = s.truth[-1] if s.truth else s.odom[-1] if s.odom else None
                    s.paths.append((segments_of(p), None if pose is None else (pose.x, pose.y)))
                if s.path is None or p.seq >= s.path.seq:
                    s.path = p
    if world is None:
        raise RecordingError(f"{rec.path}: no world in the recording (the world service's reply is missing)")
    if info is None:
        raise RecordingError(
            f"{rec.path}: no RunInfo on {rec.prefix}/run/info: recorded outside `turnpath-hil run`, or"
            " started after its clock"
        )
    expect = Expect(
        outcome=info.expect_outcome,
        goal_tolerance_m=info.goal_tolerance_m,
        max_time_s=info.max_time_s,
        min_clearance_m=info.min_clearance_m,
        max_cross_track_m=info.max_cross_track_m,
        path_g1=info.path_g1,
        max_path_curvature_per_m=info.max_path_curvature_per_m,
        min_robot_separation_m=info.min_robot_separation_m,
    )
    the_world = world_of(world)
    walls = clearance_field(the_world)
    # where each robot starts: before any pose, a path is measured from there
    starts = {r.name: (r.start.x, r.start.y) for r in world.robots}
    ended_early = end is None or bool(end.outcome)
    judges: dict[str, RobotJudge] = {}
    for goal in info.robots:
        s = seen.setdefault(goal.robot, _Seen())
        footprint = Footprint(the_world, goal.footprint_radius_m, walls)
        judges[goal.robot] = RobotJudge(
            goal.goal, info.goal_tolerance_m, limit_s=goal.time_limit_s, footprint=footprint,
            stall_s=stall_limit(world.coordination),
        )
        s.from_odometry = not s.truth and bool(s.odom)
        if s.from_odometry:
            s.truth, s.truth_raw = [odometry_as_pose(o) for o in s.odom], s.odom_raw
        if s.path is not None and s.path.status == "no_path":
            judges[goal.robot].decide(Outcome.NO_PATH, s.path.reason, 0)
    referee = Referee(judges)
    for name in judges:
        referee.offer(name, seen[name].truth, seen[name].contacts)
    # run judges a sample once the next one is in (its tick is complete); a run that ended
    # early has judged every sample but the last one it saw
    referee.judge(complete=not ended_early)
    records = []
    for goal in info.robots:
        s = seen[goal.robot]
        n = referee.count(goal.robot)
        unmoved = starts.get(goal.robot, (world.start.x, world.start.y))  # a world without its robots list
        first = (s.truth[0].x, s.truth[0].y) if s.truth else unmoved
        planned = planned_path(s.path)
        records.append(
            RobotRecord(
                robot=goal.robot,
                goal=goal.goal,
                truth=s.truth[:n],
                truth_raw=s.truth_raw[:n],
                contacts=s.contacts,
                watchdogs=s.watchdogs,
                disturbances=s.disturbances,
                planned_length_m=s.path.length if s.path is not None else 0.0,
                planned_points=planned.sample(PLANNED_STEP_M) if planned is not None else None,
                controller_done=s.path is not None and s.path.seq in s.done,
                limit_s=goal.time_limit_s,
                judge=judges[goal.robot],
                judged_from="odometry" if s.from_odometry else "ground_truth",
                # a path before any pose: the robot where the drive began (paused until then)
                paths=[(segs, xy if xy is not None else first) for segs, xy in s.paths],
            )
        )
    if end is not None:
        facts = RunFacts(
            outcome=_outcome(rec, end.outcome),
            reason=end.reason,
            lost=end.lost,
            missed_deadlines=end.missed_deadlines,
            endpoint=rec.endpoint,
            prefix=rec.prefix,
        )
    else:
        undecided = not referee.done
        facts = RunFacts(
            outcome=Outcome.INTERRUPTED if undecided else None,
            reason="the recording ends before the run's end (no RunEnd)" if undecided else "",
            endpoint=rec.endpoint,
            prefix=rec.prefix,
        )
    return summarise(info.scenario, the_world, expect, world.safety_radius, records, facts)


def _outcome(rec: Recording, text: str) -> Outcome | None:
    """A RunEnd's outcome (``""``: every robot had its verdict); a :class:`RecordingError` for
    one that is no outcome."""
    if not text:
        return None
    try:
        return Outcome(text)
    except ValueError:
        raise RecordingError(f"{rec.path}: run/end: outcome {text!r} is not an outcome") from None
