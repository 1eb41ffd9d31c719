"""The files turnpath-hil ships: the robot URDF and the scenarios, found through :mod:`importlib.resources`.

In the repository they live at the top level (``urdf/``, ``scenarios/``); the package reaches them as
``turnpath_hil/_bundled/urdf`` and ``turnpath_hil/_bundled/scenarios``, two symbolic links. A wheel
or an sdist carries them as plain files at those places (``[tool.setuptools.package-data]`` in
``pyproject.toml``), and an editable install follows the links to the repository's own files: one
lookup for every kind of install, from any working directory.

A bundled scenario has a name: its path under ``scenarios/`` without the suffix (``paper/fig9a``).
:func:`resolve_scenario` turns what a user typed into a file: an existing path first, else a
bundled name (``.yaml`` optional), else a :class:`~turnpath_hil.errors.ScenarioError` with the
closest names.

>>> resolve_scenario("paper/fig9a").name
'fig9a.yaml'
>>> "paper/fig9a" in scenario_names()
True
"""

from __future__ import annotations

import difflib
import os
import shutil
from importlib.resources import files
from pathlib import Path

from turnpath_hil.errors import ScenarioError

__all__ = [
    "SCENARIO_SUFFIXES",
    "copy_scenarios",
    "resolve_scenario",
    "resolve_scenario_dir",
    "robot_urdf",
    "scenario_description",
    "scenario_files",
    "scenario_names",
    "scenarios_root",
]

#: Suffixes of scenario files (the ones ``sweep`` collects from a directory).
SCENARIO_SUFFIXES = (".yaml", ".yml")


def _bundled() -> Path:
    root = files("turnpath_hil") / "_bundled"
    if not isinstance(root, Path):  # a zipped install: PyBullet and the loader need real files
        raise ScenarioError(f"turnpath-hil is installed as an archive ({root}); install it as files")
    return root


def robot_urdf() -> Path:
    """The bundled robot, ``urdf/diffbot.urdf`` (absolute, links resolved)."""
    return (_bundled() / "urdf" / "diffbot.urdf").resolve()


def scenarios_root() -> Path:
    """The folder of the bundled scenarios (absolute, links resolved)."""
    return (_bundled() / "scenarios").resolve()


def _shipped(root: Path) -> list[Path]:
    """The files under ``root`` that a wheel carries: not Python sources nor caches (the folder of
    an editable install also holds ``generate.py`` and its ``__pycache__``)."""
    out = []
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith((".", "__")))
        for name in sorted(filenames):
            if not name.startswith(".") and not name.endswith((".py", ".pyc")):
                out.append(Path(dirpath) / name)
    return out


def scenario_files() -> dict[str, Path]:
    """Bundled name -> its file (absolute), sorted by name."""
    root = scenarios_root()
    found = {f.relative_to(root).with_suffix("").as_posix(): f
             for f in _shipped(root) if f.suffix in SCENARIO_SUFFIXES}  # fmt: skip
    return dict(sorted(found.items()))


def scenario_names() -> list[str]:
    """The names of the bundled scenarios, sorted (``families/c_shape``, ..., ``paper/fig9a``, ...)."""
    return list(scenario_files())


def _suggest(text: str, names: list[str]) -> list[str]:
    """The bundled names of the file ``text`` ends in (``fig9a``, ``scenarios/paper/fig9a.yaml``),
    else up to three close to it (difflib)."""
    stem = text.removesuffix(".yaml").removesuffix(".yml").strip("/")
    same_file = [n for n in names if n.rsplit("/", 1)[-1] == stem.rsplit("/", 1)[-1]]
    return same_file[:3] or difflib.get_close_matches(stem, names, n=3, cutoff=0.6)


def resolve_scenario(text: str | os.PathLike[str]) -> Path:
    """The scenario file that ``text`` names: an existing path as it is (relative to the working
    directory), else a bundled scenario by name (``paper/fig9a``, ``paper/fig9a.yaml``).

    Raises :class:`~turnpath_hil.errors.ScenarioError` naming ``text``, with the closest bundled
    names ("did you mean") when some are close.
    """
    p = Path(text)
    if p.exists() or p.is_absolute():
        if not p.exists():
            raise ScenarioError(f"{p}: no such file")
        return p
    name = p.as_posix().removesuffix(p.suffix) if p.suffix in SCENARIO_SUFFIXES else p.as_posix()
    bundled = scenario_files()
    if name in bundled:
        return bundled[name]
    close = _suggest(p.as_posix(), list(bundled))
    hint = (
        f"did you mean {' or '.join(repr(n) for n in close)}?"
        if close
        else "`turnpath-hil scenarios` lists the bundled ones"
    )
    raise ScenarioError(f"{p}: no such file, nor a bundled scenario name; {hint}")


def resolve_scenario_dir(text: str | os.PathLike[str]) -> Path | None:
    """The folder ``text`` names: an existing directory, else a folder of bundled scenarios
    (``paper``, ``families``); None when it is neither.

    >>> resolve_scenario_dir("paper").name
    'paper'
    """
    p = Path(text)
    if p.is_dir():
        return p
    if p.is_absolute() or p.exists():
        return None
    root = scenarios_root()
    candidate = (root / p).resolve()
    inside = candidate == root or root in candidate.parents
    return candidate if inside and candidate.is_dir() else None


def scenario_description(path: Path) -> str:
    """The file's top-level ``description:`` on one line ("" without one or when unreadable): read
    as plain YAML, without the checks of :func:`~turnpath_hil.scenario.load_scenario`."""
    import yaml

    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return ""
    text = data.get("description", "") if isinstance(data, dict) else ""
    return " ".join(str(text).split())


def copy_scenarios(dest: str | os.PathLike[str], *, overwrite: bool = False) -> list[Path]:
    """Copy every bundled scenario, and every file beside them that they reference, into ``dest``
    with their relative paths (``dest/paper/fig9a.yaml``); the copies load from there. The files
    written, in order.

    Refuses (``FileExistsError``, nothing written) when one of them exists in ``dest`` already,
    unless ``overwrite``.
    """
    root = scenarios_root()
    out = Path(dest)
    pairs = [(f, out / f.relative_to(root)) for f in _shipped(root)]
    if not overwrite:
        taken = [target for _, target in pairs if target.exists()]
        if taken:
            raise FileExistsError(f"{taken[0]}: exists already ({len(taken)} of {len(pairs)} files)")
    for source, target in pairs:
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(source, target)
    return [target for _, target in pairs]
