"""A path in parts small enough for any client: :func:`path_parts` splits, :class:`PathAssembler` joins.

A long path is tens of kilobytes of JSON (a 200-segment path about 30 KB), more than a
microcontroller-class Zenoh client (zenoh-pico's default build reassembles at most 4096 bytes) can
take in one message. So the planner publishes every path twice: whole on ``P/N/path``
(:class:`PathMessage`, for recorders, viewers and the launcher) and in parts on
``P/N/path/part/<k>`` (:class:`PathPart`, each at most :data:`PATH_PART_BYTES` bytes), which is
what a controller reads. Every part repeats the path's scalar fields and carries a run of its
segments, then of its turning points, so ``assemble(path_parts(msg)) == msg`` exactly.

The assembly rule (the same in docs/protocol.md, "Path parts", for clients in other languages):

1. A part whose ``seq`` is below or equal to the path held is old: ignored.
2. A part whose ``seq`` is above the one being assembled starts a new assembly; the parts of the
   older one are dropped (a newer plan supersedes it). A part below it is ignored.
3. A part of the ``seq`` being assembled must repeat its first part's scalar fields and counts;
   one that does not is rejected (``bad_value``). A part already held is ignored.
4. When every part ``0 .. parts-1`` is in and the runs tile ``0 .. segment_count-1`` and
   ``0 .. turning_point_count-1`` without gap or overlap, the path is complete and held.

A part lost on the way is fetched again by a query on ``P/N/path/part/*``: the planner answers
with every part of its latest path, one reply per part, and the replies go through the same
assembler.

>>> from turnpath_hil.bus.messages import LineSegmentMsg, PathMessage
>>> msg = PathMessage(5, 1, "ok", "", (0.0, 0.0), (3.0, 0.0), 0.2, 3.0, 0.2, 0.1, (),
...                   tuple(LineSegmentMsg((float(i), 0.0), (i + 1.0, 0.0)) for i in range(3)))
>>> parts = path_parts(msg, budget=400)
>>> [len(p.segments) for p in parts]
[1, 1, 1]
>>> a = PathAssembler()
>>> [a.offer(p) is not None for p in reversed(parts)]
[False, False, True]
>>> a.held == msg
True
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterable

from turnpath_hil.bus.codec import encode, to_wire
from turnpath_hil.bus.messages import ArcSegmentMsg, LineSegmentMsg, PathMessage, PathPart
from turnpath_hil.errors import MessageError
from turnpath_hil.limits import PATH_PART_BYTES

__all__ = ["PathAssembler", "assemble", "path_parts"]

#: Bytes kept free in a part for the digits of ``parts``, which is only known once all are packed.
_COUNT_SLACK = 8


def _item_bytes(item: object) -> int:
    return len(json.dumps(to_wire(item), separators=(",", ":"), allow_nan=False))


def _header(msg: PathMessage) -> dict[str, object]:
    return {
        "seq": msg.seq,
        "goal_seq": msg.goal_seq,
        "status": msg.status,
        "reason": msg.reason,
        "start": msg.start,
        "goal": msg.goal,
        "safety_radius": msg.safety_radius,
        "length": msg.length,
        "min_clearance": msg.min_clearance,
        "planning_ms": msg.planning_ms,
    }


def path_parts(msg: PathMessage, budget: int = PATH_PART_BYTES) -> tuple[PathPart, ...]:
    """``msg`` as parts of at most ``budget`` encoded bytes each, in order (a no-path or empty path
    is one part). Segments are packed first, then turning points, each part as full as fits.

    Raises ``ValueError`` when even one item does not fit ``budget`` beside the scalar fields.
    """
    head = _header(msg)
    n_seg, n_tp = len(msg.segments), len(msg.turning_points)
    items: list[tuple[str, object]] = [("s", s) for s in msg.segments] + [
        ("t", t) for t in msg.turning_points
    ]
    runs: list[tuple[int, int, int, int]] = []  # (first_segment, segments, first_tp, tps) per part
    i = 0
    while True:
        first_seg, first_tp = min(i, n_seg), max(0, i - n_seg)
        empty = PathPart(
            **head,  # type: ignore[arg-type]  # the header's values are PathMessage's, typed alike
            part=len(runs),
            parts=1,
            segment_count=n_seg,
            first_segment=first_seg,
            segments=(),
            turning_point_count=n_tp,
            first_turning_point=first_tp,
            turning_points=(),
        )
        used = len(encode(empty)) + _COUNT_SLACK
        segs = tps = 0
        while i < len(items):
            kind, item = items[i]
            cost = _item_bytes(item) + (1 if (segs if kind == "s" else tps) else 0)
            if used + cost > budget:
                break
            used += cost
            segs, tps = (segs + 1, tps) if kind == "s" else (segs, tps + 1)
            i += 1
        if segs == tps == 0 and i < len(items):
            raise ValueError(f"path seq {msg.seq}: one item does not fit a part of {budget} bytes")
        runs.append((first_seg, segs, first_tp, tps))
        if i >= len(items):
            break
    parts = tuple(
        PathPart(
            **head,  # type: ignore[arg-type]
            part=k,
            parts=len(runs),
            segment_count=n_seg,
            first_segment=fs,
            segments=msg.segments[fs : fs + ns],
            turning_point_count=n_tp,
            first_turning_point=ft,
            turning_points=msg.turning_points[ft : ft + nt],
        )
        for k, (fs, ns, ft, nt) in enumerate(runs)
    )
    return parts


def _same_path(a: PathPart, b: PathPart) -> bool:
    """Whether two parts of one seq agree on every field but their own runs."""
    fixed = ("segments", "turning_points", "part", "first_segment", "first_turning_point")
    return all(
        getattr(a, f.name) == getattr(b, f.name) for f in dataclasses.fields(PathPart) if f.name not in fixed
    )


def _join(parts: list[PathPart]) -> PathMessage:
    """The path of a complete set of parts (index order); MessageError when the runs do not tile."""
    first = parts[0]
    segments: list[LineSegmentMsg | ArcSegmentMsg] = []
    points: list[tuple[float, float]] = []
    for p in parts:
        if p.first_segment != len(segments) or p.first_turning_point != len(points):
            raise MessageError("bad_value", f"path seq {p.seq}: part {p.part} leaves a gap or overlaps")
        segments.extend(p.segments)
        points.extend(p.turning_points)
    if len(segments) != first.segment_count or len(points) != first.turning_point_count:
        raise MessageError("bad_value", f"path seq {first.seq}: the parts do not add up to the counts")
    return PathMessage(
        seq=first.seq,
        goal_seq=first.goal_seq,
        status=first.status,
        reason=first.reason,
        start=first.start,
        goal=first.goal,
        safety_radius=first.safety_radius,
        length=first.length,
        min_clearance=first.min_clearance,
        planning_ms=first.planning_ms,
        turning_points=tuple(points),
        segments=tuple(segments),
    )


def assemble(parts: Iterable[PathPart]) -> PathMessage:
    """The path of one seq's parts, in any order; MessageError when they are not one whole path."""
    assembler = PathAssembler()
    out = None
    for p in parts:
        out = assembler.offer(p) or out
    if out is None:
        raise MessageError("bad_value", "the parts are not one complete path")
    return out


class PathAssembler:
    """Joins :class:`PathPart` s into paths by the rule of the module docstring (not thread-safe:
    one owner). :attr:`held` is the newest complete path, :attr:`held_seq` its seq (-1 before)."""

    def __init__(self) -> None:
        self.held: PathMessage | None = None
        self._seq = -1  # the seq being assembled (-1: none)
        self._parts: dict[int, PathPart] = {}

    @property
    def held_seq(self) -> int:
        return self.held.seq if self.held is not None else -1

    @property
    def assembling_seq(self) -> int:
        """The seq whose parts are coming in, not all there yet (-1: none)."""
        return self._seq

    def reset(self) -> None:
        """Forget the held path and any assembly (a new run: the next path is taken whatever its seq)."""
        self.held, self._seq, self._parts = None, -1, {}

    def offer(self, part: PathPart) -> PathMessage | None:
        """Take one part; the path when this part completed it, else None.

        Raises MessageError (``bad_value``) for a part that contradicts the others of its seq or
        completes a set whose runs do not tile; the assembly of that seq is dropped then.
        """
        if part.seq <= self.held_seq or part.seq < self._seq:
            return None
        if part.seq > self._seq:
            self._seq, self._parts = part.seq, {}
        elif self._parts and not _same_path(part, next(iter(self._parts.values()))):
            raise MessageError(
                "bad_value", f"path seq {part.seq}: part {part.part} disagrees with the others"
            )
        if part.part in self._parts:
            return None
        self._parts[part.part] = part
        if len(self._parts) < part.parts:
            return None
        ordered = [self._parts[k] for k in range(part.parts)]
        self._seq, self._parts = -1, {}
        self.held = _join(ordered)
        return self.held
