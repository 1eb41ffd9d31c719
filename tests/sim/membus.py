"""An in-memory bus with a virtual clock for unit tests of :class:`~turnpath_hil.sim.loop.SimLoop`.

It is the loop's inbox, outbox and wall clock at once, on the virtual time of
``tests/virtual_time.py``: handling and physics take no time at all. So a deadline or
a realtime pacing target is met to the last bit, and a test can assert exact ticks and times
without sleeping. Reactions (a scripted controller) see every output as it is published and can
schedule inputs, also with a delay.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from tests.virtual_time import VirtualInbox
from turnpath_hil.bus.codec import encode
from turnpath_hil.bus.messages import Odometry, ServiceReply, TwistCommand, WheelCommand
from turnpath_hil.sim.loop import WAKE, CommandIn, InboxItem, ServiceCall, Topic


@dataclass(frozen=True)
class Published:
    """One output of the loop: where, when (virtual wall seconds) and what."""

    at: float
    topic: Topic
    robot: int
    message: Any


@dataclass(frozen=True)
class Answer:
    """A service answer: the message replied, or the text of an error reply (``message`` None)."""

    at: float
    call: ServiceCall
    message: Any
    error: str | None = None


class _Signal:
    """Scheduled in place of an item: a stop signal (sets ``stop``, then delivers WAKE)."""


class MemoryBus(VirtualInbox):
    """Inbox + outbox + virtual clock. ``horizon_s``: past this virtual time the bus sets ``stop``."""

    def __init__(self, *, horizon_s: float = 120.0, limit: int | None = None) -> None:
        super().__init__(horizon_s=horizon_s)
        self.published: list[Published] = []
        self.answers: list[Answer] = []
        self.reactions: list[Callable[[Published], None]] = []
        self.unheard: set[Topic] = set()  # topics nobody subscribes to (listened() says so)
        self.overflow = 0
        self._limit = limit

    # -- the loop's inbox and outbox -------------------------------------------------------------
    def _arrive(self, item: InboxItem | _Signal) -> None:
        if isinstance(item, _Signal):
            self.stop.set()  # what the shell's signal handler does: stop, then wake the loop
            item = WAKE
        if self._limit is not None and len(self._ready) >= self._limit:
            self.overflow += 1
        else:
            self._ready.append(item)

    def publish(self, topic: Topic, robot: int, message: Any) -> None:
        out = Published(self.now, topic, robot, message)
        self.published.append(out)
        for react in list(self.reactions):
            react(out)

    def reply(self, call: ServiceCall, message: Any) -> None:
        self.answers.append(Answer(self.now, call, message))

    def reject(self, call: ServiceCall, text: str) -> None:
        self.answers.append(Answer(self.now, call, None, text))

    def listened(self, topic: Topic, robot: int) -> bool:
        return topic not in self.unheard

    # -- what a test sends (also send()) --------------------------------------------------------
    def signal(self, delay_s: float = 0.0) -> None:
        """A stop signal ``delay_s`` virtual seconds from now (``stop`` set, then WAKE delivered)."""
        self.send(_Signal(), delay_s)

    def wheels(self, tick: int, left: float, right: float, *, robot: int = 0, delay_s: float = 0.0) -> None:
        self.send(CommandIn("wheels", encode(WheelCommand(tick, left, right)), robot), delay_s)

    def twist(self, tick: int, v: float, w: float, *, robot: int = 0, delay_s: float = 0.0) -> None:
        self.send(CommandIn("twist", encode(TwistCommand(tick, v, w)), robot), delay_s)

    def call(
        self,
        name: str,
        request: Any = None,
        *,
        robot: int = 0,
        delay_s: float = 0.0,
        raw: bytes | None = None,
    ) -> ServiceCall:
        """Call service ``name`` (``raw``: this payload, not ``request`` encoded); the answer lands
        in :attr:`answers` with this call."""
        payload = raw if raw is not None else (b"" if request is None else encode(request))
        call = ServiceCall(name, payload, robot, token=next(self._seq))
        self.send(call, delay_s)
        return call

    # -- reading what came out -------------------------------------------------------------------
    def of(self, topic: Topic, robot: int | None = None) -> list[Any]:
        """The messages published on ``topic`` (of robot ``robot`` if given), in order."""
        return [p.message for p in self.published if p.topic == topic and robot in (None, p.robot)]

    def when(self, topic: Topic, robot: int = 0) -> list[tuple[int, float]]:
        """(tick, virtual time) of every message published on ``topic`` of robot ``robot``."""
        return [(p.message.tick, p.at) for p in self.published if p.topic == topic and p.robot == robot]

    def answer(self, call: ServiceCall) -> Answer:
        found = [a for a in self.answers if a.call.token == call.token]
        assert len(found) == 1, f"{call.name}: {len(found)} answers"
        return found[0]

    def reply_of(self, call: ServiceCall) -> ServiceReply:
        message = self.answer(call).message
        assert isinstance(message, ServiceReply), message
        return message

    def on(self, topic: Topic, react: Callable[[Any], None], robot: int | None = None) -> None:
        """Call ``react(message)`` for every message on ``topic`` (of robot ``robot`` if given)."""

        def run(out: Published) -> None:
            if out.topic == topic and robot in (None, out.robot):
                react(out.message)

        self.reactions.append(run)


@dataclass
class Driver:
    """A scripted lockstep controller: answers each odometry of its robot with a wheel command for
    the same tick, after ``latency_s``, unless ``silent(tick)``; ``wheels(tick)`` picks the speeds."""

    bus: MemoryBus
    robot: int = 0
    latency_s: float = 0.0
    left: float = 1.0
    right: float = 1.0
    silent: Callable[[int], bool] = lambda tick: False

    def __post_init__(self) -> None:
        self.bus.on("odom", self._answer, robot=self.robot)

    def _answer(self, odo: Odometry) -> None:
        if not self.silent(odo.tick):
            self.bus.wheels(odo.tick, self.left, self.right, robot=self.robot, delay_s=self.latency_s)
