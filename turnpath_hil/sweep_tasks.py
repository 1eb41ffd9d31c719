"""The pure parts of ``turnpath-hil sweep``: which files, which shard, which runs, and the reports.

No process, no network, no zenoh or pybullet import: the command (:mod:`turnpath_hil.commands.sweep`)
runs the :class:`Task` list this module builds and hands back one :class:`Result` per task; this
module turns them into the table, the JSON lines and the JUnit XML (docs/sweeps.md).

Sharding (``--shard I/N``, ``I`` in 1..N): the collected file list (every argument in order, a
directory's files sorted by path) is split by position, file ``k`` (0-based) going to shard
``k mod N + 1``. Every file lands in exactly one shard, shard sizes differ by at most one, and
every job of a CI matrix that passes the same arguments computes the same split without talking
to the others. All seeds and repeats of a file stay in its shard.

>>> shard([f"s{k}.yaml" for k in range(5)], 2, 2)
['s1.yaml', 's3.yaml']
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

from turnpath_hil.bundled import SCENARIO_SUFFIXES, resolve_scenario, resolve_scenario_dir, scenarios_root
from turnpath_hil.errors import ScenarioError
from turnpath_hil.text import printable
from turnpath_hil.verdict import RunSummary, finite_or_null

__all__ = [
    "INTERRUPTED",
    "SCENARIO_SUFFIXES",
    "PassRate",
    "Result",
    "Task",
    "collect",
    "exit_code",
    "failed_checks",
    "interrupted",
    "json_line",
    "junit_xml",
    "parse_shard",
    "pass_rate_table",
    "pass_rates",
    "progress_line",
    "scenario_file",
    "shard",
    "table",
    "tasks",
    "wilson_interval",
]


Mode = Literal["process", "in-process"]


@dataclass(frozen=True)
class Task:
    """One run of a sweep: a scenario file with a seed (and which repeat of that pair it is)."""

    file: str  # as the user named it or as found under a named directory
    path: str  # absolute, for a worker whose working directory differs (Dask)
    seed: int = 0  # seed of the scenario's random disturbances (simulate's seed, sim --seed)
    repeat: int = 1  # 1..K of --repeat K
    repeats: int = 1  # K
    mode: Mode = "process"
    controller: Literal["internal", "external"] = "internal"

    @property
    def label(self) -> str:
        """``fig9a.yaml [seed 0]``, with the repeat when there are several: ``[seed 0, run 2/3]``."""
        run = f", run {self.repeat}/{self.repeats}" if self.repeats > 1 else ""
        return f"{Path(self.file).name} [seed {self.seed}{run}]"


@dataclass(frozen=True)
class Result:
    """What a task gave: a :class:`RunSummary`, or the error that kept it from running."""

    task: Task
    summary: RunSummary | None = None
    error: str = ""  # a bad scenario file (or a run that raised): the one-line reason
    error_type: str = ""  # the exception's class name
    wall_time_s: float = 0.0  # [s] of this task, start-up included

    @property
    def passed(self) -> bool:
        return self.summary is not None and self.summary.passed

    @property
    def status(self) -> Literal["pass", "FAIL", "ERROR"]:
        if self.summary is None:
            return "ERROR"
        return "pass" if self.summary.passed else "FAIL"

    @property
    def outcome(self) -> str:
        """The run's outcome; ``error`` for a run that could not be carried out, ``interrupted`` for
        one a signal kept from running (:func:`interrupted`)."""
        if self.summary is not None:
            return self.summary.outcome
        return "interrupted" if self.error_type == INTERRUPTED else "error"


#: ``Result.error_type`` of a run that a stop signal kept from starting (or from reporting back).
INTERRUPTED = "Interrupted"


def interrupted(task: Task) -> Result:
    """The result of a run the sweep never got: stopped by a signal before it started or before its
    result came back. An error testcase, so an interrupted sweep never reads as a passed one.

    >>> interrupted(Task("a.yaml", "/a.yaml")).outcome
    'interrupted'
    """
    return Result(task, error="stopped by a signal before its result came back", error_type=INTERRUPTED)


# ---- which runs -----------------------------------------------------------------------------------


def collect(paths: Iterable[str | os.PathLike[str]]) -> list[str]:
    """The scenario files of ``paths`` in order: a file as named (even a missing or bad one: it
    becomes an error testcase), a directory searched recursively for ``*.yaml``/``*.yml``,
    sorted by path. A path that does not exist may name bundled scenarios instead: one
    (``paper/fig9a``) or a folder of them (``paper``), listed by name (:mod:`turnpath_hil.bundled`).
    A file named twice is run once.

    >>> collect(["scenarios/paper"])[:2]
    ['scenarios/paper/fig10a.yaml', 'scenarios/paper/fig10b.yaml']
    >>> collect(["paper/fig9a", "paper"])[:3]
    ['paper/fig9a', 'paper/fig10a', 'paper/fig10b']
    """
    out: list[str] = []
    seen: set[str] = set()
    for raw in paths:
        for name, file in _expand(raw):
            key = os.path.realpath(file)
            if key not in seen:
                seen.add(key)
                out.append(name)
    return out


def _expand(raw: str | os.PathLike[str]) -> list[tuple[str, str]]:
    """(name to show, its file) for each scenario one argument of :func:`collect` names."""

    def under(folder: Path) -> list[Path]:
        found = (f for f in folder.rglob("*") if f.suffix in SCENARIO_SUFFIXES and f.is_file())
        return sorted(found, key=lambda f: f.as_posix())

    p, named = Path(raw), os.fspath(raw)
    if p.is_dir():
        return [(f.as_posix(), f.as_posix()) for f in under(p)]
    if not p.exists():
        folder = resolve_scenario_dir(p)
        if folder is not None:
            root = scenarios_root()
            return [(f.relative_to(root).with_suffix("").as_posix(), os.fspath(f)) for f in under(folder)]
        with contextlib.suppress(ScenarioError):  # else left as named: the run reports the error
            return [(named, os.fspath(resolve_scenario(p)))]
    return [(named, named)]


def scenario_file(name: str) -> str:
    """The absolute file of a name :func:`collect` returned (a path, or a bundled scenario's name);
    the name made absolute when it is neither (the run reports it missing)."""
    if not os.path.exists(name):
        with contextlib.suppress(ScenarioError):
            return os.fspath(resolve_scenario(name))
    return os.path.abspath(name)


_SHARD = re.compile(r"\s*(\d+)\s*/\s*(\d+)\s*")


def parse_shard(text: str) -> tuple[int, int]:
    """``"I/N"`` with ``1 <= I <= N`` as ``(I, N)``; ``ValueError`` with the reason otherwise.

    >>> parse_shard("2/3")
    (2, 3)
    """
    m = _SHARD.fullmatch(text)
    if not m:
        raise ValueError(f"expected I/N (e.g. 1/4), got {text!r}")
    index, count = int(m.group(1)), int(m.group(2))
    if count < 1 or not 1 <= index <= count:
        raise ValueError(f"needs 1 <= I <= N, got {text!r}")
    return index, count


def shard(files: Sequence[str], index: int, count: int) -> list[str]:
    """Shard ``index`` of ``count`` (1-based): the files at positions ``index - 1``,
    ``index - 1 + count``, ... of ``files`` (the module docstring says why)."""
    if count < 1 or not 1 <= index <= count:
        raise ValueError(f"shard {index}/{count}: needs 1 <= I <= N")
    return list(files[index - 1 :: count])


def tasks(
    files: Sequence[str],
    seeds: Sequence[int] = (0,),
    repeat: int = 1,
    mode: Mode = "process",
    controller: Literal["internal", "external"] = "internal",
) -> list[Task]:
    """Every run of the sweep, file by file, then seed by seed, then repeat by repeat.

    >>> [t.label for t in tasks(["a.yaml"], seeds=(0, 7), repeat=2)][1:3]
    ['a.yaml [seed 0, run 2/2]', 'a.yaml [seed 7, run 1/2]']
    """
    if repeat < 1:
        raise ValueError(f"repeat must be at least 1, got {repeat}")
    return [
        Task(f, scenario_file(f), seed, k, repeat, mode, controller)
        for f in files
        for seed in seeds
        for k in range(1, repeat + 1)
    ]


#: The two-sided 95 % quantile of the standard normal distribution (the Wilson interval's z).
Z_95 = 1.959963984540054


def wilson_interval(passed: int, runs: int, z: float = Z_95) -> tuple[float, float]:
    """The Wilson score interval of a pass rate ``passed / runs`` (95 % by default): unlike
    p ± z·sqrt(p(1-p)/n) it stays within [0, 1] and is not empty at 0 or n passes.

    >>> [round(v, 4) for v in wilson_interval(5, 10)], [round(v, 4) for v in wilson_interval(10, 10)]
    ([0.2366, 0.7634], [0.7225, 1.0])
    """
    if not 0 <= passed <= runs or runs < 1:
        raise ValueError(f"need 0 <= passed <= runs and runs >= 1, got {passed} of {runs}")
    p = passed / runs
    z2 = z * z
    centre = (p + z2 / (2 * runs)) / (1 + z2 / runs)
    half = z / (1 + z2 / runs) * math.sqrt(p * (1 - p) / runs + z2 / (4 * runs * runs))
    # exact at the ends (0 or n passes: the bound is 0 or 1, not a rounding error away from it)
    return min(max(0.0, centre - half), p), max(min(1.0, centre + half), p)


@dataclass(frozen=True)
class PassRate:
    """How often one scenario file met its ``expect:`` over the sweep's seeds and repeats (a run
    that could not start counts as not met, as in the exit code)."""

    file: str
    runs: int
    passed: int

    @property
    def rate(self) -> float:
        return self.passed / self.runs

    @property
    def wilson95(self) -> tuple[float, float]:
        return wilson_interval(self.passed, self.runs)

    def as_dict(self) -> dict[str, Any]:
        """The ``pass_rate`` object of a ``--json`` line."""
        low, high = self.wilson95
        return {"runs": self.runs, "passed": self.passed, "rate": self.rate, "wilson95": [low, high]}


def pass_rates(results: Sequence[Result]) -> list[PassRate]:
    """One :class:`PassRate` per scenario file, in the order the files first appear.

    >>> ok, bad = Result(Task("a.yaml", "/a.yaml")), Result(Task("a.yaml", "/a.yaml"), error="x")
    >>> pass_rates([bad, bad])
    [PassRate(file='a.yaml', runs=2, passed=0)]
    """
    runs: dict[str, list[bool]] = {}
    for r in results:
        runs.setdefault(r.task.file, []).append(r.passed)
    return [PassRate(f, len(v), sum(v)) for f, v in runs.items()]


def _pct(value: float) -> str:
    return f"{100.0 * value:.1f} %"


def pass_rate_table(rates: Sequence[PassRate]) -> str:
    """The pass rate block of the table: per scenario, runs, passes, rate and its 95 % interval.

    >>> print(pass_rate_table([PassRate("a.yaml", 10, 9)]))
    scenario  runs  passed  pass rate  95 % interval (Wilson)
    a.yaml      10       9     90.0 %  59.6 % .. 98.2 %
    """
    head = ("scenario", "runs", "passed", "pass rate", "95 % interval (Wilson)")
    rows = [
        (
            printable(r.file),
            str(r.runs),
            str(r.passed),
            _pct(r.rate),
            f"{_pct(r.wilson95[0])} .. {_pct(r.wilson95[1])}",
        )
        for r in rates
    ]
    widths = [max(len(row[i]) for row in [head, *rows]) for i in range(len(head))]
    lines = []
    for row in [head, *rows]:
        cells = [
            c.ljust(w) if i in (0, 4) else c.rjust(w)
            for i, (c, w) in enumerate(zip(row, widths, strict=True))
        ]
        lines.append("  ".join(cells).rstrip())
    return "\n".join(lines)


def _several(rates: Sequence[PassRate]) -> bool:
    """Whether any scenario ran more than once (seeds, repeats): then the pass rates are reported."""
    return any(r.runs > 1 for r in rates)


def exit_code(results: Sequence[Result]) -> int:
    """0 exactly when every run met its scenario's ``expect:`` (an error is not met), else 1."""
    return 0 if all(r.passed for r in results) else 1


# ---- reports ----------------------------------------------------------------------------------------


def _checks(summary: RunSummary) -> tuple[int, int]:
    return sum(1 for c in summary.checks if c["passed"]), len(summary.checks)


def _num(value: object) -> str:
    """A check's limit or value as text: floats to 4 significant decimals, NaN/None as 'n/a'."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def failed_checks(summary: RunSummary) -> list[str]:
    """One line per failed check: ``robot: check = value (limit L)``."""
    lines = []
    for c in summary.checks:
        if not c["passed"]:
            who = f"{c['robot']}: " if c["robot"] else ""
            lines.append(f"{who}{c['check']} = {_num(c['value'])} (limit {_num(c['limit'])})")
    return lines


def table(results: Sequence[Result], wall_time_s: float | None = None) -> str:
    """The table printed at the end: one row per run, then a totals line.

    >>> print(table([Result(Task("a.yaml", "/a.yaml"), error="a.yaml: no such file")], 2.0))
    scenario  seed  result  outcome  checks  sim s  wall s
    a.yaml       0  ERROR   error         -      -    0.00
    1 run: 0 passed, 0 failed, 1 error in 2.00 s wall (30.0 runs/min)
    """
    head = ("scenario", "seed", "result", "outcome", "checks", "sim s", "wall s")
    rows: list[tuple[str, ...]] = []
    for r in results:
        name = r.task.file + (f" #{r.task.repeat}" if r.task.repeats > 1 else "")
        if r.summary is None:
            rows.append((name, str(r.task.seed), r.status, r.outcome, "-", "-", f"{r.wall_time_s:.2f}"))
            continue
        ok, total = _checks(r.summary)
        rows.append(
            (
                name,
                str(r.task.seed),
                r.status,
                r.summary.outcome,
                f"{ok}/{total}",
                f"{r.summary.sim_time_s:.2f}",
                f"{r.wall_time_s:.2f}",
            )
        )
    rows = [tuple(printable(c) for c in row) for row in rows]
    widths = [max(len(row[i]) for row in [head, *rows]) for i in range(len(head))]
    left = {0, 2, 3}  # text columns; numbers to the right

    def fmt(row: tuple[str, ...]) -> str:
        cells = [
            c.ljust(w) if i in left else c.rjust(w) for i, (c, w) in enumerate(zip(row, widths, strict=True))
        ]
        return "  ".join(cells).rstrip()

    lines = [fmt(head), *(fmt(row) for row in rows)]
    n = len(results)
    passed = sum(r.passed for r in results)
    errors = sum(r.summary is None for r in results)
    totals = f"{n} run{'s' if n != 1 else ''}: {passed} passed, {n - passed - errors} failed,"
    totals += f" {errors} error{'s' if errors != 1 else ''}"
    if wall_time_s is not None:
        rate = 60.0 * n / wall_time_s if wall_time_s > 0 else math.nan
        totals += f" in {wall_time_s:.2f} s wall ({rate:.1f} runs/min)"
    rates = pass_rates(results)
    if _several(rates):
        return "\n".join([*lines, totals, "", pass_rate_table(rates)])
    return "\n".join([*lines, totals])


def json_line(result: Result, rate: PassRate | None = None) -> dict[str, Any]:
    """One ``--json`` line: the :class:`RunSummary` of ``run --json`` plus ``file``, ``seed``,
    ``repeat`` and the task's ``wall_time_s`` (start-up included); a run that could not start has
    ``error`` and ``error_type`` instead of the summary. ``rate``: the file's pass rate over the
    sweep, as ``pass_rate`` (every line of that file carries the same object).

    >>> json_line(Result(Task("a.yaml", "/a.yaml"), error="no file", error_type="E"))
    {'file': 'a.yaml', 'seed': 0, 'repeat': 1, 'passed': False, 'error': 'no file', 'error_type': 'E'}
    """
    t = result.task
    head: dict[str, Any] = {"file": t.file, "seed": t.seed, "repeat": t.repeat}
    if rate is not None:
        head["pass_rate"] = rate.as_dict()
    if result.summary is None:
        return {**head, "passed": False, "error": result.error, "error_type": result.error_type}
    body = finite_or_null(asdict(result.summary))
    assert isinstance(body, dict)
    return {**head, **body, "task_wall_time_s": result.wall_time_s}


def _classname(file: str) -> str:
    """The JUnit ``classname``: the file's directory with dots, as CI systems group by it.

    >>> _classname("scenarios/paper/fig9a.yaml"), _classname("fig9a.yaml"), _classname("/tmp/x/a.yaml")
    ('scenarios.paper', 'sweep', 'tmp.x')
    """
    parts = [p for p in Path(file).parent.as_posix().split("/") if p not in ("", ".", "..")]
    return ".".join(parts) or "sweep"


def _clean(text: str) -> str:
    """XML 1.0 cannot carry most control characters even escaped: replaced, like printable does."""
    return re.sub(r"[\x00-\x08\x0b\x0c\x0e-\x1f\ud800-\udfff\ufffe\uffff]", "\ufffd", text)


def junit_xml(results: Sequence[Result], wall_time_s: float = 0.0, name: str = "turnpath-hil sweep") -> str:
    """JUnit XML as Jenkins, GitLab and GitHub test reporters read it: one ``<testcase>`` per run
    (``classname`` the file's directory, ``name`` the file and seed), a ``<failure>`` listing the
    failed checks with limit and value, an ``<error>`` for a file that could not be run."""
    failures = sum(r.summary is not None and not r.passed for r in results)
    errors = sum(r.summary is None for r in results)
    counts = {"tests": str(len(results)), "failures": str(failures), "errors": str(errors)}
    root = ET.Element("testsuites", {"name": name, **counts, "time": f"{wall_time_s:.3f}"})
    suite = ET.SubElement(
        root, "testsuite", {"name": name, **counts, "skipped": "0", "time": f"{wall_time_s:.3f}"}
    )
    rates = pass_rates(results)
    if _several(rates):  # <property name="<file>:pass_rate" value="0.9"/> and its runs and interval
        props = ET.SubElement(suite, "properties")
        for rate in rates:
            low, high = rate.wilson95
            for key, value in (
                ("runs", str(rate.runs)),
                ("passed", str(rate.passed)),
                ("pass_rate", f"{rate.rate:.4f}"),
                ("pass_rate_wilson95_low", f"{low:.4f}"),
                ("pass_rate_wilson95_high", f"{high:.4f}"),
            ):
                ET.SubElement(props, "property", {"name": _clean(f"{rate.file}:{key}"), "value": value})
    for r in results:
        case = ET.SubElement(
            suite,
            "testcase",
            {
                "classname": _clean(_classname(r.task.file)),
                "name": _clean(r.task.label),
                "file": _clean(r.task.file),
                "time": f"{r.wall_time_s:.3f}",
            },
        )
        s = r.summary
        if s is None:
            err = ET.SubElement(case, "error", {"message": _clean(r.error), "type": r.error_type or "error"})
            err.text = _clean(r.error)
            continue
        if not s.passed:
            lines = failed_checks(s)
            expected = next((c["limit"] for c in s.checks if c["check"] == "outcome"), "")
            message = f"{s.outcome} (expected {expected})" + (f": {s.reason}" if s.reason else "")
            message += f"; {len(lines)} of {len(s.checks)} checks failed"
            fail = ET.SubElement(case, "failure", {"message": _clean(message), "type": "expect"})
            fail.text = _clean("\n".join(lines))
        out = ET.SubElement(case, "system-out")
        out.text = _clean(
            f"{s.scenario}: {s.outcome}, {_checks(s)[0]}/{len(s.checks)} checks,"
            f" {s.sim_time_s:.2f} s sim, truth {s.truth_sha256[:16]}"
        )
    ET.indent(root)
    return '<?xml version="1.0" encoding="utf-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def progress_line(done: int, total: int, failed: int, elapsed_s: float, width: int = 24) -> str:
    """The progress bar on a terminal (stderr), redrawn with ``\\r``.

    >>> progress_line(3, 12, 1, 4.0)
    'sweep [######                  ] 3/12  1 not passed  4.0 s'
    """
    filled = width * done // total if total else width
    bar = "#" * filled + " " * (width - filled)
    return f"sweep [{bar}] {done}/{total}  {failed} not passed  {elapsed_s:.1f} s"
