"""The process commands under turnpath_hil/commands/: flags with no value given build each
process's default config, so a default lives in one place (the config class)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from turnpath_hil.cli import build_parser


def parse(*argv: str):
    return build_parser(list(argv)).parse_args(list(argv))


def test_view_defaults_are_the_viewer_config() -> None:
    from turnpath_hil.commands.view import config_from_args
    from turnpath_hil.nodes.viewer import ViewerConfig

    assert config_from_args(parse("view")) == ViewerConfig()
    port = config_from_args(parse("view", "--port", "9000", "--allow-origin", "https://app.foxglove.dev"))
    assert (port.port, port.allow_origins) == (9000, ("https://app.foxglove.dev",))


def test_record_defaults_are_the_recorder_config(tmp_path: Path) -> None:
    from turnpath_hil.commands.record import config_from_args
    from turnpath_hil.nodes.recorder import RecorderConfig

    out = tmp_path / "run.mcap"
    assert config_from_args(parse("record", str(out))) == RecorderConfig(file=out)


def test_ros2_defaults_are_the_node_config(monkeypatch: pytest.MonkeyPatch) -> None:
    from turnpath_hil.commands.ros2 import config_from_args
    from turnpath_hil.nodes.ros2_bridge import Ros2NodeConfig

    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)
    assert config_from_args(parse("ros2")) == Ros2NodeConfig()
    stamped = config_from_args(parse("ros2", "--cmd-vel", "stamped", "--ros-connect", "tcp/127.0.0.1:7448"))
    assert stamped.bridge.cmd_vel_types == ("stamped",)
    assert stamped.ros.connect == ("tcp/127.0.0.1:7448",)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (("view", "--prefix", "a b"), "--prefix: prefix must be letters, digits, '_', '-' separated by '/'"),
        (("record", "x.mcap", "--prefix", "a b"), "--prefix: prefix must be letters, digits"),
    ],
    ids=["view", "record"],
)
def test_a_bad_prefix_names_the_flag(argv: tuple[str, ...], message: str) -> None:
    from turnpath_hil.commands import record, view

    module = view if argv[0] == "view" else record
    with pytest.raises(ValueError, match="^" + re.escape(message)) as exc:
        module.config_from_args(parse(*argv))
    assert "\n" not in str(exc.value)
