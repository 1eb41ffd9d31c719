"""The fast readers of big scenario files give exactly what PyYAML's full loader and the one-by-one
obstacle checks give: the same data, the same first error."""

from __future__ import annotations

import math
import re
from typing import Any

import pytest
import yaml
from hypothesis import settings
from hypothesis import strategies as st

from tests.conftest import examples
from turnpath_hil.errors import ScenarioError
from turnpath_hil.scenario import _Loader, _obstacle, _obstacles, _read_yaml, _Reader
from turnpath_hil.text import printable
from turnpath_hil.world import Bounds

NUMBER_TEXT = st.one_of(
    st.integers(-300, 300).map(str),
    st.floats(-300, 300, allow_nan=False).map(repr),
    st.sampled_from(["1e3", "-2.5E-1", "1.5e+2", "0", "-0", ".5", "+1", "0x1F", "1_000", "010", "1e400"]),
    st.sampled_from(["yes", "null", "~", "'1.0'", '"2"', "nan", ".inf", "abc"]),
)

#: 75 examples per property in the default suite, 300 under soak; a fixed stream each.
READER = settings(derandomize=True, deadline=None, database=None)


@st.composite
def obstacle_lines(draw: Any) -> str:
    lines = []
    indent = draw(st.sampled_from(["", "  ", "    "]))
    for _ in range(draw(st.integers(0, 5))):
        pts = [f"[{draw(NUMBER_TEXT)}, {draw(NUMBER_TEXT)}]" for _ in range(draw(st.integers(0, 5)))]
        sep = draw(st.sampled_from([", ", ",", " , "]))
        if draw(st.booleans()):
            lines.append(f"{indent}- polygon: [{sep.join(pts)}]")
        else:
            lines.append(f"{indent}- circle: [{draw(NUMBER_TEXT)}, {draw(NUMBER_TEXT)}, {draw(NUMBER_TEXT)}]")
        extra = draw(st.sampled_from(["", "height", "name", "comment", "blank", "polygon", "badindent"]))
        if extra == "height":
            lines.append(f"{indent}  height: {draw(NUMBER_TEXT)}")
        elif extra == "name":
            lines.append(f"{indent}  name: box")
        elif extra == "comment":
            lines.append(f"{indent}  # a comment")
        elif extra == "blank":
            lines.append("")
        elif extra == "polygon":
            lines.append(f"{indent}  polygon: [[0, 0], [1, 0], [1, 1]]  # a repeated key")
        elif extra == "badindent":
            lines.append(f"{indent}   height: 1")
    return "\n".join(lines)


AFTER = st.sampled_from(["", "goal: [1, 2]\n", "\nsafety_radius: 0.2\n"])


@examples(READER, 75, 300, block=obstacle_lines(), after=AFTER)
def test_the_reader_gives_what_the_full_loader_gives(block: str, after: str) -> None:
    text = f"name: t\nbounds: [0, 0, 4, 4]\nobstacles:\n{block}\n{after}"
    try:
        expected: Any = yaml.load(text, Loader=_Loader)
    except yaml.YAMLError:
        with pytest.raises(yaml.YAMLError):
            _read_yaml(text)
        return
    assert _read_yaml(text) == expected


@pytest.mark.parametrize(
    "text",
    [
        "a: &x [1, 2]\nb: *x\n",
        "a: !!str 3\nb: !!float 1\n",
        "base: &b {x: 1}\nder:\n  <<: *b\n  y: 2\n",
        "a: 1\na: 2\n",
        "when: 2024-01-02\nflag: yes\nnone: ~\nhex: 0x10\nsexa: 1:30\n",
        "---\na: 1\n---\nb: 2\n",
        "? [1, 2]\n: x\n",
        "",
        "# only a comment\n",
        "obstacles:\n- polygon: [[0, 0], [1, 0], [1, 1]]\n  height: 2\nname: z\n",
        "obstacles:\r\n  - circle: [1, 2, 3]\r\n",
        "description: |\n  obstacles:\n  - circle: [1, 2, 3]\nobstacles:\n  - circle: [1, 2, 3]\n",
        "obstacles:\n  - circle: [1, 2, 3]\n__turnpath_hil_obstacles_block__: 1\n",
    ],
    ids=[
        "alias",
        "tags",
        "merge-key",
        "duplicate-key",
        "yaml-1.1-scalars",
        "two-documents",
        "unhashable-key",
        "empty",
        "comment",
        "block-then-key",
        "crlf",
        "block-scalar",
        "sentinel",
    ],
)
def test_yaml_features_read_as_the_full_loader_reads_them(text: str) -> None:
    try:
        expected: Any = yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        with pytest.raises(type(exc)):
            _read_yaml(text)
        return
    assert _read_yaml(text) == expected


COORD = st.one_of(
    st.integers(-3, 6),
    st.floats(-1, 5),
    st.sampled_from([math.nan, math.inf, 10**400, 1e6]),
    st.just(True),
    st.just("1"),
)
POINT = st.one_of(
    st.lists(COORD, min_size=2, max_size=2), st.lists(COORD, min_size=1, max_size=3), st.just("p")
)
ITEM = st.one_of(
    st.fixed_dictionaries({"polygon": st.lists(POINT, min_size=0, max_size=6)}),
    st.fixed_dictionaries(
        {"polygon": st.lists(st.lists(st.integers(0, 3), min_size=2, max_size=2), min_size=3, max_size=6)},
        optional={
            "height": st.one_of(st.floats(-1, 2), st.just(0)),
            "name": st.sampled_from(["a", "\x1b", 3]),
        },
    ),
    st.fixed_dictionaries({"circle": st.lists(COORD, min_size=3, max_size=3)}),
    st.fixed_dictionaries({"polygon": st.just([[0, 0], [1, 0], [1, 1]]), "colour": st.just("red")}),
)


@examples(READER, 75, 300, items=st.lists(ITEM, max_size=6), scale=st.sampled_from([1.0, 0.01]))
def test_bulk_obstacle_checks_agree_with_one_by_one(items: list[Any], scale: float) -> None:
    bounds = Bounds(0, 0, 4, 4)
    r = _Reader("t.yaml", scale)
    try:
        expected = tuple(_obstacle(r, item, f"obstacles[{i}]", bounds) for i, item in enumerate(items))
    except ScenarioError as exc:
        with pytest.raises(ScenarioError, match=f"^{re.escape(str(exc))}$"):
            _obstacles(r, items, bounds)
        return
    got, polygons = _obstacles(r, items, bounds)
    assert got == expected
    assert len(polygons) == sum(1 for item in items if "polygon" in item)


def test_printable_escapes_what_a_terminal_would_obey() -> None:
    assert printable("plain café ⛵") == "plain café ⛵"
    assert printable("a\x1b[2Jb\x07\u202e\ud800") == "a\\x1b[2Jb\\x07\\u202e\\ud800"
    printable("lone \udfff").encode("utf-8")  # encodable after


def test_a_title_with_a_lone_surrogate_draws(tmp_path: Any) -> None:
    from turnpath_hil.viz import draw_scene
    from turnpath_hil.world import World

    out = draw_scene(World(Bounds(0, 0, 2, 2)), 0.2, tmp_path / "t.png", title="bad \ud800 \x1b[31m")
    assert out.stat().st_size > 0
