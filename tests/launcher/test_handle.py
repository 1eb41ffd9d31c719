"""The library handle (turnpath_hil/launcher/handle.py): ``launch()`` validates its options once
and starts nothing; the run starts as its ``with`` is entered (the closed loop itself is tested
through docs/api.md's example and the pytest fixture)."""

from __future__ import annotations

import math
import re

import pytest

import turnpath_hil as th
from tests.conftest import SCENARIOS
from turnpath_hil.errors import NodeError
from turnpath_hil.launcher.handle import Launch, RunState


def test_launch_validates_its_options_once_and_starts_nothing() -> None:
    sc = th.load_scenario(SCENARIOS / "paper" / "fig9a.yaml")
    with pytest.raises(ValueError, match=re.escape("RunConfig.speed_m_s must be a positive finite number")):
        th.launch(sc, speed_m_s=math.nan)
    run = th.launch(sc, controller="external", seed=3)
    assert isinstance(run, Launch) and run.config == th.RunConfig(controller="external", seed=3)
    assert run.state is RunState.NEW and not run.ready(0.0) and run.endpoint == ""
    with pytest.raises(NodeError, match="never started"):
        run.wait(0.0)
    run.close()  # nothing started: nothing to stop
    assert run.state is RunState.NEW
