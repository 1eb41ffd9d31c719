"""Helpers of launcher/children.py: ``precompile`` (our modules get bytecode once, so the children of
a run do not each compile them from source when PYTHONDONTWRITEBYTECODE is set) and ``wait_exit``."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from turnpath_hil.launcher import children


@pytest.fixture
def package(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A small package in a temporary directory, with the once-per-process latch reset."""
    root = tmp_path / "pkg"
    (root / "sub").mkdir(parents=True)
    (root / "__init__.py").write_text("")
    (root / "a.py").write_text("VALUE = 1\n")
    (root / "sub" / "__init__.py").write_text("")
    (root / "sub" / "b.py").write_text("def f():\n    return 2\n")
    monkeypatch.setattr(children, "_precompiled", False)
    monkeypatch.setattr(sys, "dont_write_bytecode", True)
    monkeypatch.delenv(children.PRECOMPILE_ENV, raising=False)
    return root


def _cached(path: Path) -> Path:
    return Path(importlib.util.cache_from_source(str(path)))


def test_compiles_every_module_once_and_python_accepts_the_files(package: Path) -> None:
    assert children.precompile(package) == 4
    sources = sorted(package.rglob("*.py"))
    assert all(_cached(p).is_file() for p in sources)
    # A fresh interpreter that may not write bytecode uses these files instead of compiling:
    # `-X importtime`-free check through the loader's own validation (source_to_code not called).
    probe = (
        "import sys, importlib.machinery as m\n"
        "calls = []\n"
        "orig = m.SourceFileLoader.source_to_code\n"
        "m.SourceFileLoader.source_to_code = lambda self, *a, **k: calls.append(a) or orig(self, *a, **k)\n"
        "sys.path.insert(0, sys.argv[1])\n"
        "import pkg.a, pkg.sub.b\n"
        "print(len(calls), pkg.a.VALUE, pkg.sub.b.f())\n"
    )
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    out = subprocess.run(
        [sys.executable, "-c", probe, str(package.parent)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout.split() == ["0", "1", "2"]

    # Fresh files are not compiled again, in this process or the next.
    children._precompiled = False
    assert children.precompile(package) == 0


def test_an_edited_module_is_compiled_again(package: Path) -> None:
    assert children.precompile(package) == 4
    a = package / "a.py"
    before = _cached(a).read_bytes()
    a.write_text("VALUE = 22\n")  # another size, and a later mtime
    later = time.time() + 5
    os.utime(a, (later, later))
    children._precompiled = False
    assert children.precompile(package) == 1
    assert _cached(a).read_bytes() != before


def test_once_per_process(package: Path) -> None:
    assert children.precompile(package) == 4
    (package / "c.py").write_text("X = 3\n")
    assert children.precompile(package) == 0  # latched: a run's later children cost nothing
    assert not _cached(package / "c.py").exists()


def test_nothing_is_written_when_python_writes_bytecode_itself_or_it_is_turned_off(
    package: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(sys, "dont_write_bytecode", False)
    assert children.precompile(package) == 0
    monkeypatch.setattr(sys, "dont_write_bytecode", True)
    monkeypatch.setenv(children.PRECOMPILE_ENV, "0")
    assert children.precompile(package) == 0
    assert not list(package.rglob("*.pyc"))


def test_an_unwritable_cache_directory_is_left_alone(package: Path) -> None:
    (package / "__pycache__").write_text("not a directory")  # writing below it fails, even as root
    assert children.precompile(package) == 0  # no exception: the run starts anyway
    assert (package / "__pycache__").read_text() == "not a directory"


def test_wait_exit_returns_the_exit_code_and_times_out_like_popen_wait() -> None:
    quick = subprocess.Popen([sys.executable, "-c", "import sys; sys.exit(3)"])
    assert children.wait_exit(quick, 30.0) == 3
    assert children.wait_exit(quick, 0.01) == 3  # already reaped: at once
    slow = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        with pytest.raises(subprocess.TimeoutExpired):
            children.wait_exit(slow, 0.05)
        assert slow.poll() is None
    finally:
        slow.kill()
        slow.wait()


def test_wait_exit_without_pidfds_falls_back_to_popen_wait(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(_pid: int) -> int:
        raise OSError("no pidfds here")

    monkeypatch.setattr(os, "pidfd_open", refuse)
    quick = subprocess.Popen([sys.executable, "-c", "import sys; sys.exit(4)"])
    assert children.wait_exit(quick, 30.0) == 4
    monkeypatch.delattr(os, "pidfd_open")  # a platform without it at all
    slow = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        with pytest.raises(subprocess.TimeoutExpired):
            children.wait_exit(slow, 0.05)
    finally:
        slow.kill()
        slow.wait()


def test_a_module_that_does_not_compile_does_not_stop_the_others(package: Path) -> None:
    (package / "a.py").write_text("def broken(:\n")  # sorted before sub/
    assert children.precompile(package) == 3
    assert not _cached(package / "a.py").exists() and _cached(package / "sub" / "b.py").exists()


def test_hash_based_bytecode_and_other_users_trees_are_left_alone(
    package: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import py_compile

    b = package / "sub" / "b.py"
    py_compile.compile(
        str(b), cfile=str(_cached(b)), invalidation_mode=py_compile.PycInvalidationMode.CHECKED_HASH
    )
    hashed = _cached(b).read_bytes()
    assert children.precompile(package) == 3  # all but b
    assert _cached(b).read_bytes() == hashed
    for p in package.rglob("*.pyc"):
        p.unlink()
    children._precompiled = False
    monkeypatch.setattr(os, "geteuid", lambda: package.stat().st_uid + 1)
    assert children.precompile(package) == 0
    assert not list(package.rglob("*.pyc"))
