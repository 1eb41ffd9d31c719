"""Loading big scenario files: time and peak memory of ``load_scenario`` against file size.

Run from the repository root::

    PYTHONPATH=. .venv/bin/python bench/load.py                  # 0.5, 5 and 56 MB (about 2 minutes)
    PYTHONPATH=. .venv/bin/python bench/load.py --obstacles 60000

Each size is written twice into a temporary folder: one obstacle per line in flow style (the
layout the line reader takes) and with block-style points (``yaml.safe_dump``'s default, read by
the general event reader). Each load runs in a fresh process, so that its peak resident memory
(``ru_maxrss``) is its own. Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import random
import subprocess
import sys
import tempfile
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from bench._machine import machine_line  # noqa: E402

CHILD = """
import resource, sys, time
t0 = time.perf_counter()
from turnpath_hil.errors import ScenarioError
from turnpath_hil.scenario import load_scenario
try:
    sc = load_scenario(sys.argv[1])
except ScenarioError as exc:
    print("refused", time.perf_counter() - t0, 0, str(exc).replace(" ", "_"))
    sys.exit(0)
rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(len(sc.world.obstacles), time.perf_counter() - t0, rss_mb)
"""


def write_world(path: Path, n: int, *, flow: bool, seed: int = 1) -> None:
    """``n`` squares of 5 cm at random in a 1 km square, start and goal in its corners."""
    rng = random.Random(seed)
    side = 1000.0
    head = (
        f"name: big\nbounds: [0, 0, {side}, {side}]\nsafety_radius: 0.2\n"
        f"robot:\n  start: [0.5, 0.5, 0]\ngoal: [999.5, 0.5]\n"
    )
    squares = []
    for _ in range(n):
        x, y, s = round(rng.uniform(2, side - 2), 3), round(rng.uniform(2, side - 2), 3), 0.05
        squares.append(
            [[x, y], [round(x + s, 3), y], [round(x + s, 3), round(y + s, 3)], [x, round(y + s, 3)]]
        )
    with path.open("w") as f:
        f.write(head)
        if flow:
            f.write("obstacles:\n")
            for sq in squares:
                f.write(f"  - polygon: {sq}\n".replace("'", ""))
        else:
            f.write(yaml.safe_dump({"obstacles": [{"polygon": sq} for sq in squares]}))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--obstacles", type=int, nargs="*", default=[6_000, 60_000, 600_000])
    parser.add_argument("--no-block", action="store_true", help="skip the block-style files")
    args = parser.parse_args()
    print(f"machine: {machine_line()}\n")
    print("| obstacles | layout | file MB | load s | peak RSS MB |")
    print("|---:|---|---:|---:|---:|")
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.obstacles:
            for flow in (True, False):
                if not flow and args.no_block:
                    continue
                f = Path(tmp) / f"w{n}{'f' if flow else 'b'}.yaml"
                write_world(f, n, flow=flow)
                out = subprocess.run(
                    [sys.executable, "-c", CHILD, str(f)],
                    capture_output=True,
                    text=True,
                    check=True,
                    cwd=REPO,
                ).stdout.split()
                layout = "one per line" if flow else "block (safe_dump)"
                size = f.stat().st_size / 1e6
                if out[0] == "refused":
                    print(f"| {n:,} | {layout} | {size:.1f} | refused: {out[3].replace('_', ' ')} | |")
                    continue
                count, seconds, rss = int(out[0]), float(out[1]), float(out[2])
                assert count == n
                print(f"| {n:,} | {layout} | {size:.1f} | {seconds:.2f} | {rss:.0f} |", flush=True)
                f.unlink()


if __name__ == "__main__":
    main()
