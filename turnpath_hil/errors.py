"""The one error tree of turnpath-hil.

::

    TurnpathError
    ├── ScenarioError (also ValueError)   a scenario file is unreadable or invalid
    ├── RobotModelError (also ValueError) the URDF lacks what the parts need
    ├── MessageError (also ValueError)    a payload on the bus failed strict decoding
    ├── RecordingError (also ValueError)  a file is not a complete turnpath-hil recording
    └── NodeError                         a process could not start or talk to its peers
        ├── Interrupted                   SIGINT/SIGTERM arrived while a process was starting
        ├── ServiceError                  a service (a Zenoh query) answered with an error reply
        └── RunEnded                      a run ended before every robot had its verdict
                                          (outcome failed, interrupted or timeout; the launcher
                                          catches it and reports it as the run's outcome)

Every message names where the problem is (file, field path, value) so a user can fix it
without reading a traceback.
"""

from __future__ import annotations

from typing import Literal

__all__ = [
    "Interrupted",
    "MessageError",
    "NodeError",
    "RecordingError",
    "RobotModelError",
    "RunEnded",
    "ScenarioError",
    "ServiceError",
    "TurnpathError",
]


class TurnpathError(Exception):
    """Root of every error raised on purpose by turnpath-hil."""


class ScenarioError(TurnpathError, ValueError):
    """A scenario file is unreadable or invalid: ``file: field.path: what is wrong, got value``."""


class RobotModelError(TurnpathError, ValueError):
    """The robot description (URDF) lacks a link, joint or geometry the parts need."""


class MessageError(TurnpathError, ValueError):
    """A bus payload failed strict decoding. ``reason`` is a short stable tag used for counting."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


class RecordingError(TurnpathError, ValueError):
    """A file is not a complete turnpath-hil recording: ``FILE: what is wrong``."""


class NodeError(TurnpathError):
    """A node (simulator, planner, controller) could not start or reach its peers."""


class Interrupted(NodeError):
    """A stop signal arrived while the process was still starting (e.g. connecting)."""


class ServiceError(NodeError):
    """A service answered with an error reply: ``key`` asked, ``text`` the server's words."""

    def __init__(self, key: str, text: str) -> None:
        super().__init__(f"{key}: {text}")
        self.key = key
        self.text = text


class RunEnded(NodeError):
    """A run ended before every robot had its verdict: ``outcome`` is the whole run's (the
    :class:`turnpath_hil.verdict.Outcome` of that name), ``reason`` says why."""

    def __init__(self, outcome: Literal["failed", "interrupted", "timeout"], reason: str) -> None:
        super().__init__(reason)
        self.outcome = outcome
        self.reason = reason
