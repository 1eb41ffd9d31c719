"""Every numeric flag of every sub-command is validated: 0, -1, nan, inf and a word get a one-line
error and exit 2 unless the flag's own type accepts them; none reaches the code as a traceback."""

from __future__ import annotations

import argparse
import subprocess
import sys

import pytest

from turnpath_hil import argtypes
from turnpath_hil.cli import COMMANDS, build_parser

BAD = ("0", "-1", "nan", "inf", "soon")


def numeric_flags() -> list[tuple[str, str, argparse.Action]]:
    found = []
    for command in COMMANDS:
        parser = build_parser([command])
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        for action in sub.choices[command]._actions:
            if action.type is None or not action.option_strings:
                continue
            found.append((command, action.option_strings[-1], action))
    return found


FLAGS = numeric_flags()


def test_every_flag_with_a_type_uses_a_validator() -> None:
    loose = [(c, f) for c, f, a in FLAGS if a.type in (int, float)]
    assert not loose, f"plain int/float flags: {loose}"
    numeric = [(c, f) for c, f, a in FLAGS if a.type in argtypes.ALL_TYPES]
    assert len(numeric) >= 25, numeric  # run, sim, controller, plan and goal all have some


POSITIONALS = {
    "run": ["x.yaml"],
    "sim": ["x.yaml"],
    "plan": ["x.yaml"],
    "goal": ["1", "1"],
    "sweep": ["x.yaml"],
    "record": ["x.mcap"],
    "report": ["x.mcap"],
    "replay": ["x.mcap"],
}


@pytest.mark.parametrize(
    ("command", "flag"), [(c, f) for c, f, a in FLAGS if a.type in argtypes.ALL_TYPES], ids=lambda v: v
)
@pytest.mark.parametrize("value", BAD)
def test_bad_numbers_are_refused_by_the_parser(command: str, flag: str, value: str, capsys) -> None:
    action = next(a for c, f, a in FLAGS if (c, f) == (command, flag))
    try:
        action.type(value)  # type: ignore[misc]
        accepted = True
    except (argparse.ArgumentTypeError, ValueError):
        accepted = False
    nargs = action.nargs if isinstance(action.nargs, int) else 1
    argv = [command, *POSITIONALS.get(command, []), flag, *([value] * nargs)]
    if command == "goal":
        argv = [command, flag, *([value] * nargs), "--", "1", "1"]
    parser = build_parser(argv)
    if accepted:
        parser.parse_args(argv)  # a value the flag's type allows (e.g. --seed 0) parses
        return
    with pytest.raises(SystemExit) as exc:
        parser.parse_args(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert flag in err


@pytest.mark.parametrize(
    "argv",
    [
        ["controller", "--control-hz", "0"],
        ["controller", "--speed", "nan"],
        ["run", "scenarios/paper/fig9a.yaml", "--timeout", "inf"],
        ["sim", "scenarios/paper/fig9a.yaml", "--physics-hz", "-1"],
        ["plan", "scenarios/paper/fig9a.yaml", "--goal", "1", "soon"],
        ["run", "scenarios/paper/fig9a.yaml", "--port", "0"],
        ["--log-level", "LOUD", "plan", "scenarios/paper/fig9a.yaml"],
    ],
    ids=lambda a: " ".join(a),
)
def test_the_real_command_prints_one_line_and_exits_2(argv: list[str]) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "turnpath_hil.cli", *argv],
        capture_output=True,
        text=True,
        timeout=60,
        stdin=subprocess.DEVNULL,
    )
    assert done.returncode == 2, done.stderr
    assert "Traceback" not in done.stderr + done.stdout
    ours = [line for line in done.stderr.strip().splitlines() if not line.startswith("pybullet build time")]
    assert len(ours) == 1, done.stderr
