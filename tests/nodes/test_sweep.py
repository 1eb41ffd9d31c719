"""``turnpath-hil sweep`` on real runs: a small suite with ``expect:`` blocks (a scene that must
reach its goal, an expected no-path scene, one whose time limit it cannot meet, a bad file) swept
in-process and as fresh process runs over loopback Zenoh, sharded, followed by an outside
controller, and sent to a real Dask cluster (a ``dask scheduler`` and two ``dask worker`` processes
on 127.0.0.1)."""

from __future__ import annotations

import contextlib
import json
import re
import subprocess
import sys
import threading
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import REPO, SCENARIOS, free_port

pytestmark = pytest.mark.slow

EXAMPLE = REPO / "examples" / "external_controller.py"
LINE = re.compile(r"connect to (\S+), prefix '([^']+)'")


def sweep(*args: str, timeout: float = 300.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "turnpath_hil.cli", "sweep", *args],
        cwd=REPO,
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.fixture
def suite(tmp_path: Path) -> Path:
    """suite/paper/fig9a.yaml (reached), suite/nopath/enclosed_goal.yaml (expected no_path),
    suite/too_slow.yaml (fig9a within 1 s of sim time: a timeout, FAIL), suite/bad/broken.yaml."""
    root = tmp_path / "suite"
    for sub in ("paper", "nopath", "bad"):
        (root / sub).mkdir(parents=True)
    fig9a = (SCENARIOS / "paper" / "fig9a.yaml").read_text()
    (root / "paper" / "fig9a.yaml").write_text(fig9a + "expect: {outcome: reached, goal_tolerance: 5}\n")
    (root / "nopath" / "enclosed_goal.yaml").write_text(
        (SCENARIOS / "families" / "enclosed_goal.yaml").read_text()
    )
    (root / "too_slow.yaml").write_text(fig9a + "expect: {max_time: 1}\n")
    (root / "bad" / "broken.yaml").write_text("name: broken\nbounds: [0, 0, 1]\n")
    (root / "README.txt").write_text("not a scenario\n")
    return root


NAMES = ["broken.yaml", "enclosed_goal.yaml", "fig9a.yaml", "too_slow.yaml"]


def lines(out: str) -> list[dict]:
    return [json.loads(line) for line in out.splitlines()]


def by_file(rows: list[dict]) -> dict[str, dict]:
    return {Path(r["file"]).name: r for r in rows}


def check_suite_json(rows: list[dict]) -> None:
    got = by_file(rows)
    assert sorted(got) == NAMES
    assert got["broken.yaml"]["error"] == "broken.yaml: safety_radius: is required"
    assert got["broken.yaml"]["error_type"] == "ScenarioError"
    assert got["fig9a.yaml"]["passed"] is True and got["fig9a.yaml"]["outcome"] == "reached"
    assert got["enclosed_goal.yaml"]["passed"] is True and got["enclosed_goal.yaml"]["outcome"] == "no_path"
    slow = got["too_slow.yaml"]
    assert slow["passed"] is False and slow["outcome"] == "timeout"
    assert [c["check"] for c in slow["checks"] if not c["passed"]] == [
        "outcome",
        "goal_error_m",
        "sim_time_s",
    ]


def check_suite_junit(path: Path) -> ET.Element:
    root = ET.parse(path).getroot()
    suite = root.find("testsuite")
    assert suite is not None
    assert (suite.get("tests"), suite.get("failures"), suite.get("errors")) == ("4", "1", "1")
    cases = {c.get("name"): c for c in suite.iter("testcase")}
    assert sorted(cases) == [f"{n} [seed 0]" for n in NAMES]
    broken = cases["broken.yaml [seed 0]"]
    assert broken.get("classname", "").endswith("suite.bad")
    assert broken.find("error").get("message") == "broken.yaml: safety_radius: is required"  # type: ignore[union-attr]
    failure = cases["too_slow.yaml [seed 0]"].find("failure")
    assert failure is not None
    assert failure.get("message", "").startswith("timeout (expected reached): goal not reached after 1.0 s")
    assert "robot: sim_time_s = " in (failure.text or "") and "(limit 1)" in (failure.text or "")
    for name in ("fig9a.yaml [seed 0]", "enclosed_goal.yaml [seed 0]"):
        assert cases[name].find("failure") is None and cases[name].find("error") is None
    return root


def test_in_process_sweep_reports_and_exits_1(suite: Path, tmp_path: Path) -> None:
    junit = tmp_path / "in.xml"
    done = sweep(str(suite), "--in-process", "--jobs", "2", "--json", "--junit", str(junit))
    assert done.returncode == 1, done.stderr
    check_suite_json(lines(done.stdout))
    check_suite_junit(junit)
    # the passing part alone exits 0; the table names every run
    ok = sweep(str(suite / "paper"), str(suite / "nopath"), "--in-process")
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert re.search(r"fig9a\.yaml\s+0\s+pass\s+reached\s+8/8", ok.stdout), ok.stdout
    assert re.search(r"enclosed_goal\.yaml\s+0\s+pass\s+no_path\s+3/3", ok.stdout), ok.stdout
    assert "2 runs: 2 passed, 0 failed, 0 errors in " in ok.stdout


def test_process_sweep_matches_in_process_bit_for_bit(suite: Path, tmp_path: Path) -> None:
    """Process runs on two warm workers through Zenoh: the same results and the same ground truth
    (truth_sha256) as simulate() of the same files."""
    junit = tmp_path / "proc.xml"
    proc = sweep(str(suite), "--jobs", "2", "--json", "--junit", str(junit))
    assert proc.returncode == 1, proc.stderr
    rows = lines(proc.stdout)
    check_suite_json(rows)
    check_suite_junit(junit)
    prefixes = {r["prefix"] for r in rows if "prefix" in r}
    assert 1 <= len(prefixes) <= 2  # a key prefix per warm worker, kept from run to run
    local = by_file(lines(sweep(str(suite), "--in-process", "--json").stdout))
    for name, row in by_file(rows).items():
        if "error" not in row:
            assert row["truth_sha256"] == local[name]["truth_sha256"], name
            assert row["outcome"] == local[name]["outcome"], name


def test_shards_cover_every_file_exactly_once(suite: Path) -> None:
    seen: list[str] = []
    for i in (1, 2, 3):
        done = sweep(str(suite), "--in-process", "--json", "--shard", f"{i}/3")
        assert done.returncode in (0, 1), done.stderr
        seen += [Path(r["file"]).name for r in lines(done.stdout)]
    assert sorted(seen) == NAMES
    # by position over the sorted list: broken, enclosed_goal, fig9a, too_slow -> 1, 2, 3, 1
    first = sweep(str(suite), "--in-process", "--json", "--shard", "1/3")
    assert [Path(r["file"]).name for r in lines(first.stdout)] == ["broken.yaml", "too_slow.yaml"]


def test_seeds_and_repeats_are_testcases_of_their_own(suite: Path, tmp_path: Path) -> None:
    junit = tmp_path / "seeds.xml"
    done = sweep(
        str(suite / "paper"),
        "--in-process",
        "--seeds",
        "3,5",
        "--repeat",
        "2",
        "--json",
        "--junit",
        str(junit),
    )
    assert done.returncode == 0, done.stderr
    rows = lines(done.stdout)
    assert [(r["seed"], r["repeat"]) for r in rows] == [(3, 1), (3, 2), (5, 1), (5, 2)]
    assert len({r["truth_sha256"] for r in rows}) == 1  # noise-free encoders: the seed changes nothing
    names = [c.get("name") for c in ET.parse(junit).getroot().iter("testcase")]
    assert names == [
        "fig9a.yaml [seed 3, run 1/2]",
        "fig9a.yaml [seed 3, run 2/2]",
        "fig9a.yaml [seed 5, run 1/2]",
        "fig9a.yaml [seed 5, run 2/2]",
    ]


@pytest.mark.parametrize("fresh", [False, True], ids=["warm", "fresh"])
def test_an_outside_controller_follows_the_announced_runs(suite: Path, fresh: bool) -> None:
    """`--controller external`: each run is announced on stderr (the scenario, then run's own
    "connect to ..., prefix ..." line). An outside controller is started for each endpoint and
    prefix announced: with warm workers the second run is announced with the same endpoint and
    prefix, so the one controller follows both runs (it learns of the second from RunEnd, the new
    path and the tick restarting at 0); with --fresh each run has its own."""
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "turnpath_hil.cli",
            "sweep",
            str(suite / "paper"),
            str(suite / "nopath"),
            "--controller",
            "external",
            "--json",
            *(["--fresh"] if fresh else []),
        ],
        cwd=REPO,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    controllers: list[subprocess.Popen[bytes]] = []
    stderr: list[str] = []
    followed: set[tuple[str, str]] = set()

    def follow() -> None:
        for line in proc.stderr:  # type: ignore[union-attr]
            stderr.append(line)
            m = LINE.search(line)
            if m and (m.group(1), m.group(2)) not in followed:
                followed.add((m.group(1), m.group(2)))
                controllers.append(
                    subprocess.Popen(
                        [sys.executable, str(EXAMPLE), "--connect", m.group(1), "--prefix", m.group(2)],
                        stdin=subprocess.DEVNULL,
                        stdout=subprocess.DEVNULL,
                        stderr=subprocess.DEVNULL,
                    )
                )

    out: list[str] = []
    readers = [
        threading.Thread(target=follow, daemon=True),
        threading.Thread(target=lambda: out.append(proc.stdout.read()), daemon=True),  # type: ignore[union-attr]
    ]
    for r in readers:
        r.start()
    try:
        proc.wait(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        for r in readers:
            r.join(10)
        proc.stdout.close()  # type: ignore[union-attr]
        proc.stderr.close()  # type: ignore[union-attr]
        for c in controllers:
            c.terminate()
        for c in controllers:
            try:
                c.wait(5)
            except subprocess.TimeoutExpired:
                c.kill()
                c.wait()
    assert proc.returncode == 0, "".join(stderr)
    rows = by_file(lines("".join(out)))
    assert rows["fig9a.yaml"]["outcome"] == "reached" and rows["fig9a.yaml"]["passed"]
    assert rows["enclosed_goal.yaml"]["outcome"] == "no_path"
    announced = [line for line in stderr if line.startswith("sweep: run ")]
    assert [Path(a.split(": ", 2)[2].split(" [")[0]).name for a in announced] == [
        "fig9a.yaml",
        "enclosed_goal.yaml",
    ]
    prefixes = [LINE.search(line).group(2) for line in stderr if LINE.search(line)]  # type: ignore[union-attr]
    assert prefixes == [rows["fig9a.yaml"]["prefix"], rows["enclosed_goal.yaml"]["prefix"]]
    assert len(controllers) == (2 if fresh else 1)
    assert len(set(prefixes)) == len(controllers)


# ---- a real Dask cluster on loopback ----------------------------------------------------------------


@contextlib.contextmanager
def dask_cluster(workers: int = 2, unreachable: int = 0) -> Iterator[Any]:
    """``dask scheduler`` and ``workers`` x ``dask worker`` (one thread, no nanny) on 127.0.0.1;
    yields the scheduler's address once every worker has joined; stops each by PID.

    With ``unreachable`` > 0, that many more workers advertise a contact address on 127.0.0.1 that
    nobody listens on (``--contact-address``, a closed port; they listen elsewhere): they take
    and finish runs, but their results cannot be fetched. Yields ``(address, the first such
    worker's advertised address)`` then."""
    distributed = pytest.importorskip("distributed")
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs: list[subprocess.Popen[bytes]] = []
    quiet = {"stdin": subprocess.DEVNULL, "stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    dask = [sys.executable, "-m", "dask"]
    worker = [*dask, "worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard"]
    nowhere = [f"tcp://127.0.0.1:{free_port()}" for _ in range(unreachable)]
    try:
        procs.append(
            subprocess.Popen(
                [*dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                cwd=REPO,
                **quiet,
            )
        )
        for _ in range(workers):
            procs.append(subprocess.Popen([*worker, "--host", "127.0.0.1"], cwd=REPO, **quiet))
        for contact in nowhere:
            listen = ["--listen-address", f"tcp://127.0.0.1:{free_port()}", "--contact-address", contact]
            procs.append(subprocess.Popen([*worker, *listen], cwd=REPO, **quiet))
        with distributed.Client(address, timeout="60s", set_as_default=False) as client:
            client.wait_for_workers(workers + unreachable, timeout=120)
        yield (address, nowhere[0]) if nowhere else address
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(5)  # an unreachable worker keeps trying to say goodbye: killed after 5 s
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


@pytest.mark.soak  # a scheduler and two workers: 20-27 s of both cores
def test_a_dask_cluster_gives_the_local_results(suite: Path, tmp_path: Path) -> None:
    local_xml, dask_xml = tmp_path / "local.xml", tmp_path / "dask.xml"
    local = sweep(str(suite), "--in-process", "--json", "--junit", str(local_xml))
    with dask_cluster(2) as address:
        remote = sweep(str(suite), "--in-process", "--json", "--junit", str(dask_xml), "--dask", address)
        process = sweep(str(suite / "nopath"), str(suite / "bad"), "--json", "--dask", address)
    assert remote.returncode == local.returncode == 1, remote.stderr
    check_suite_json(lines(remote.stdout))
    check_suite_junit(dask_xml)
    strip = re.compile(r' time="[0-9.]+"')
    assert strip.sub("", dask_xml.read_text()) == strip.sub("", local_xml.read_text())
    for name, row in by_file(lines(remote.stdout)).items():
        loc = by_file(lines(local.stdout))[name]
        assert row.get("truth_sha256") == loc.get("truth_sha256"), name
    # process runs on the workers: each worker starts the run's processes itself
    assert process.returncode == 1, process.stderr
    rows = by_file(lines(process.stdout))
    assert rows["enclosed_goal.yaml"]["outcome"] == "no_path" and rows["enclosed_goal.yaml"]["passed"]
    assert rows["enclosed_goal.yaml"]["prefix"].startswith("turnpath-")
    assert "error" in rows["broken.yaml"]
