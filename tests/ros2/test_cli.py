"""`turnpath-hil ros2` refuses bad settings in one line, exit 2, before it opens any session."""

from __future__ import annotations

import pytest

from turnpath_hil.cli import main


def run(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exc:  # argparse's own refusals exit from inside parse_args
        return int(exc.code or 0)


@pytest.mark.parametrize(
    ("argv", "env", "message"),
    [
        (["--ros-namespace", "robot1"], {}, "turnpath-hil ros2: namespace must be '/' or '/name[/name...]'"),
        ([], {"ROS_DOMAIN_ID": "seven"}, "turnpath-hil ros2: ROS_DOMAIN_ID must be an integer, got 'seven'"),
        (["--ros-domain", "300"], {}, "turnpath-hil ros2: domain_id must be 0..232, got 300"),
        (
            ["--ros-node-name", "a-b"],
            {},
            "turnpath-hil ros2: node name must be letters, digits and '_', got 'a-b'",
        ),
        (
            ["--rtf", "-2"],
            {},
            "turnpath-hil ros2: error: argument --rtf: must be zero or a positive finite number",
        ),
        (["--ros-distro", "iron"], {}, "argument --ros-distro: invalid choice: 'iron'"),
    ],
    ids=["namespace", "env_domain", "domain", "node_name", "rtf", "distro"],
)
def test_bad_settings(
    argv: list[str],
    env: dict[str, str],
    message: str,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    for name, value in env.items():
        monkeypatch.setenv(name, value)
    code = run(["ros2", *argv])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and message in err, err


BLOCK = (  # a Python that has neither rosbags nor xxhash
    "import sys; sys.modules['rosbags'] = None; sys.modules['xxhash'] = None\n"
    "from turnpath_hil.cli import main\n"
)


def test_without_the_ros2_extra_the_command_says_what_to_install_and_the_rest_works() -> None:
    import subprocess
    import sys

    missing = subprocess.run(
        [sys.executable, "-c", BLOCK + "sys.exit(main(['ros2']))"], capture_output=True, text=True, timeout=60
    )
    assert missing.returncode == 2, missing.stderr
    assert missing.stderr == (
        "turnpath-hil ros2: needs the ros2 extra (rosbags is missing): pip install 'turnpath-hil[ros2]'\n"
    )
    helped = subprocess.run(
        [sys.executable, "-c", BLOCK + "sys.exit(main(['--help']))"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert helped.returncode == 0 and "ros2" in helped.stdout, helped.stderr
