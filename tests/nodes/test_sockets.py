"""Safe network defaults, checked on the live processes of a real run.

A run's processes (the launcher, its children, the stand-in robot) are inspected while the loop
is driving: every socket a process holds is found through ``/proc/<pid>/fd`` (``socket:[inode]``)
and looked up in ``/proc/<pid>/net/{tcp,tcp6,udp,udp6}``. Nothing may listen beyond 127.0.0.1,
no UDP socket may be bound to a wildcard address or to Zenoh's scouting port 7446, and every TCP
connection stays on loopback.

The inspector is proved able to fail: a Zenoh session opened on purpose with ``tcp/0.0.0.0:0``
in this test process is reported, and the rules flag each kind of exposure they exist for.
"""

from __future__ import annotations

import ipaddress
import os
import socket
import subprocess
import sys
import threading
import uuid
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.conftest import REPO, SCENARIOS, free_port
from turnpath_hil.bus import BusConfig, Keys, decode, open_session
from turnpath_hil.bus.messages import ControllerStatus
from turnpath_hil.nodes.common import wait_for_liveliness
from turnpath_hil.scenario import load_scenario

SCOUTING_PORT = 7446
TCP_LISTEN = "0A"
TCP_STATES = {
    "01": "ESTABLISHED",
    "02": "SYN_SENT",
    "03": "SYN_RECV",
    "04": "FIN_WAIT1",
    "05": "FIN_WAIT2",
    "06": "TIME_WAIT",
    "07": "CLOSE",
    "08": "CLOSE_WAIT",
    "09": "LAST_ACK",
    "0A": "LISTEN",
    "0B": "CLOSING",
}


@dataclass(frozen=True)
class SocketInfo:
    """One inet socket held by a process, as the kernel lists it."""

    pid: int
    proto: str  # tcp, tcp6, udp, udp6
    local: tuple[str, int]
    remote: tuple[str, int]
    state: str  # TCP state name; UDP sockets report CLOSE (unconnected) or ESTABLISHED

    @property
    def listening(self) -> bool:
        return self.proto.startswith("tcp") and self.state == "LISTEN"

    def __str__(self) -> str:
        (lh, lp), (rh, rp) = self.local, self.remote
        return f"pid {self.pid} {self.proto} {lh}:{lp} -> {rh}:{rp} {self.state}"


def _address(hex_addr: str) -> tuple[str, int]:
    """Decode ``/proc/net`` ``ADDR:PORT`` (address in host-order 32-bit words, little-endian here).

    >>> _address("0100007F:1F90")
    ('127.0.0.1', 8080)
    >>> _address("00000000000000000000000001000000:0050")
    ('::1', 80)
    """
    addr, port = hex_addr.split(":")
    raw = bytes.fromhex(addr)
    words = b"".join(raw[i : i + 4][::-1] for i in range(0, len(raw), 4))
    return str(ipaddress.ip_address(words)), int(port, 16)


def socket_inodes(pid: int) -> set[int]:
    """Inodes of the sockets among ``pid``'s open file descriptors (all its threads share them)."""
    found = set()
    fd_dir = Path(f"/proc/{pid}/fd")
    for fd in fd_dir.iterdir():
        try:
            target = os.readlink(fd)
        except OSError:  # closed between listing and reading
            continue
        if target.startswith("socket:["):
            found.add(int(target[len("socket:[") : -1]))
    return found


def sockets_of(pid: int) -> list[SocketInfo]:
    """Every inet socket ``pid`` holds (unix sockets, not on the network: :func:`unix_sockets_of`)."""
    inodes = socket_inodes(pid)
    out = []
    for proto in ("tcp", "tcp6", "udp", "udp6"):
        table = Path(f"/proc/{pid}/net/{proto}")
        if not table.exists():
            continue
        for line in table.read_text().splitlines()[1:]:
            cols = line.split()
            if int(cols[9]) in inodes:
                state = TCP_STATES.get(cols[3], cols[3])
                out.append(SocketInfo(pid, proto, _address(cols[1]), _address(cols[2]), state))
    return out


def violations(sockets: list[SocketInfo]) -> list[str]:
    """What breaks the safe defaults: non-loopback listeners, wildcard or scouting UDP, remote TCP."""
    bad = []
    for s in sockets:
        host, port = s.local
        loopback = ipaddress.ip_address(host).is_loopback
        if s.listening and host != "127.0.0.1":
            bad.append(f"listening beyond 127.0.0.1: {s}")
        if s.proto.startswith("udp"):
            if port == SCOUTING_PORT:
                bad.append(f"UDP on the Zenoh scouting port {SCOUTING_PORT}: {s}")
            if not loopback:
                bad.append(f"UDP bound beyond loopback: {s}")
        connected = s.proto.startswith("tcp") and not s.listening and s.state != "CLOSE"
        if connected and not (loopback and ipaddress.ip_address(s.remote[0]).is_loopback):
            bad.append(f"TCP connection beyond loopback: {s}")
    return bad


def descendants(pid: int) -> list[int]:
    """``pid``'s children, grandchildren, ... (from /proc, no psutil)."""
    parent_of = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            parent_of[int(entry.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    found, frontier = [], [pid]
    while frontier:
        kids = [p for p, parent in parent_of.items() if parent in frontier]
        found += kids
        frontier = kids
    return found


@dataclass(frozen=True)
class UnixSocket:
    """One unix stream socket held by a process (``/proc/<pid>/net/unix``)."""

    pid: int
    path: str  # the bound path ("" for a client's end)
    listening: bool
    connected: bool

    def __str__(self) -> str:
        state = "LISTEN" if self.listening else "CONNECTED" if self.connected else "unconnected"
        return f"pid {self.pid} unix {self.path or '-'} {state}"


SO_ACCEPTCON = 0x10000  # /proc/net/unix Flags of a listening socket
SS_CONNECTED = "03"


def unix_sockets_of(pid: int) -> list[UnixSocket]:
    """Every unix stream socket ``pid`` holds (SOCK_STREAM = type 0001)."""
    inodes = socket_inodes(pid)
    out = []
    for line in Path(f"/proc/{pid}/net/unix").read_text().splitlines()[1:]:
        cols = line.split()
        if int(cols[6]) in inodes and cols[4] == "0001":
            path = cols[7] if len(cols) > 7 else ""
            out.append(UnixSocket(pid, path, bool(int(cols[3], 16) & SO_ACCEPTCON), cols[5] == SS_CONNECTED))
    return out


def _role(pid: int) -> str:
    """The sub-command of a ``python -m turnpath_hil.cli ... ROLE ...`` process ('' if none)."""
    argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    return next((a.decode() for a in argv if a in (b"run", b"sim", b"planner", b"controller")), "")


# ---- the inspector can fail ------------------------------------------------------------------


def test_a_session_listening_on_all_interfaces_is_detected() -> None:
    before = {s.local for s in sockets_of(os.getpid())}
    with open_session(BusConfig(listen=("tcp/0.0.0.0:0",))):
        mine = [s for s in sockets_of(os.getpid()) if s.local not in before]
        problems = violations(mine)
    assert any(s.listening and s.local[0] == "0.0.0.0" for s in mine), [str(s) for s in mine]
    assert any(p.startswith("listening beyond 127.0.0.1") for p in problems), problems


def test_a_loopback_session_passes_and_its_listener_is_seen() -> None:
    port = free_port()
    with open_session(BusConfig(listen=(f"tcp/127.0.0.1:{port}",))):
        mine = sockets_of(os.getpid())
        assert any(s.listening and s.local == ("127.0.0.1", port) for s in mine), [str(s) for s in mine]
        assert violations(mine) == []


def test_udp_sockets_are_seen() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp:
        udp.bind(("127.0.0.1", 0))
        port = udp.getsockname()[1]
        assert any(s.proto == "udp" and s.local == ("127.0.0.1", port) for s in sockets_of(os.getpid()))


@pytest.mark.parametrize(
    ("sock", "problem"),
    [
        (SocketInfo(1, "tcp", ("0.0.0.0", 7447), ("0.0.0.0", 0), "LISTEN"), "listening beyond 127.0.0.1"),
        (SocketInfo(1, "tcp6", ("::", 7447), ("::", 0), "LISTEN"), "listening beyond 127.0.0.1"),
        (SocketInfo(1, "tcp6", ("::1", 7447), ("::", 0), "LISTEN"), "listening beyond 127.0.0.1"),
        (SocketInfo(1, "tcp", ("192.168.1.5", 7447), ("0.0.0.0", 0), "LISTEN"), "listening beyond 127.0.0.1"),
        (SocketInfo(1, "udp", ("0.0.0.0", 7446), ("0.0.0.0", 0), "CLOSE"), "UDP on the Zenoh scouting port"),
        (
            SocketInfo(1, "udp", ("127.0.0.1", 7446), ("0.0.0.0", 0), "CLOSE"),
            "UDP on the Zenoh scouting port",
        ),
        (SocketInfo(1, "udp6", ("::", 40000), ("::", 0), "CLOSE"), "UDP bound beyond loopback"),
        (
            SocketInfo(1, "tcp", ("10.0.0.2", 50000), ("10.0.0.3", 7447), "ESTABLISHED"),
            "TCP connection beyond loopback",
        ),
    ],
    ids=[
        "tcp-any",
        "tcp6-any",
        "tcp6-loopback",
        "tcp-lan",
        "udp-scouting-any",
        "udp-scouting-lo",
        "udp6-any",
        "tcp-remote",
    ],
)
def test_the_rules_flag_each_exposure(sock: SocketInfo, problem: str) -> None:
    assert [p for p in violations([sock]) if p.startswith(problem)], violations([sock])


# ---- a real run ----------------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("sim", ["internal", "external"], ids=["pybullet-sim", "fake-robot"])
def test_no_process_of_a_run_exposes_anything_beyond_loopback(sim: str) -> None:
    """The launcher's run, with its PyBullet simulator or with examples/fake_robot.py in its place."""
    scenario = SCENARIOS / "paper" / "fig9a.yaml"
    (robot,) = load_scenario(scenario).robots
    start = robot.start
    port, prefix = free_port(), f"t{uuid.uuid4().hex[:8]}"
    endpoint = f"tcp/127.0.0.1:{port}"
    keys = Keys(prefix)
    launcher = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "turnpath_hil.cli",
            "run",
            str(scenario),
            "--sim",
            sim,
            "--json",
            "--quiet",
            "--port",
            str(port),
            "--prefix",
            prefix,
            "--speed",
            "0.05",
            "--wall-timeout",
            "120",
            "--realtime",
        ],  # a drive of ~45 s: the checks below surely happen mid-drive
        cwd=REPO,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    robot: subprocess.Popen[bytes] | None = None
    try:
        driving = threading.Event()

        def on_status(sample) -> None:  # type: ignore[no-untyped-def]
            if decode(ControllerStatus, sample.payload.to_bytes()).mode in ("align", "line", "arc"):
                driving.set()

        with open_session(BusConfig(connect=(endpoint,), connect_timeout_s=60.0)) as session:
            assert wait_for_liveliness(session, keys.alive_planner, 60.0), "planner never came up"
            if sim == "external":
                robot = subprocess.Popen(
                    [
                        sys.executable,
                        str(REPO / "examples" / "fake_robot.py"),
                        "--connect",
                        endpoint,
                        "--prefix",
                        prefix,
                        "--start",
                        str(start.x),
                        str(start.y),
                        str(start.yaw),
                    ],
                    cwd=REPO,
                    stdin=subprocess.DEVNULL,
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
            for key in (keys.alive_sim, keys.alive_controller):
                assert wait_for_liveliness(session, key, 60.0), f"{key} never came up"
            sub = session.declare_subscriber(keys.controller_status, on_status)
            assert driving.wait(60.0), "the robot never started to drive"
            sub.undeclare()
            pids = [launcher.pid, *descendants(launcher.pid), *([robot.pid] if robot is not None else [])]
            assert len(pids) == 1 + 3, pids  # the launcher; simulator (or stand-in), planner, controller
            found = [s for pid in pids for s in sockets_of(pid)]
            local = [u for pid in pids for u in unix_sockets_of(pid)]
        listeners = [s for s in found if s.listening]
        report = "\n".join([*(str(s) for s in found), *(str(u) for u in local)])
        # one listener, the hub's, on loopback: the simulator the launcher started, or with
        # --sim external the launcher itself (for the outside simulator to connect to)
        hub_pid = launcher.pid if sim == "external" else next(pid for pid in pids if _role(pid) == "sim")
        assert [(s.pid, s.local) for s in listeners] == [(hub_pid, ("127.0.0.1", port))], report
        assert violations(found) == [], report
        print(f"\n{len(pids)} processes, {len(found)} inet sockets:\n{report}")
        # Our own children may be on the hub's unix socket instead (the launcher chose its path, in
        # a directory only this user can enter); nobody else listens on one.
        unix_listeners = [u for u in local if u.listening and u.path]
        assert all(u.pid == hub_pid for u in unix_listeners), report
        for u in unix_listeners:
            assert os.stat(os.path.dirname(u.path)).st_mode & 0o077 == 0, report
        for pid in pids:  # each part really is on the bus (a connection to the hub), not hiding elsewhere
            hub = ("127.0.0.1", port)
            on_tcp = any(hub in (s.remote, s.local) for s in found if s.pid == pid)
            on_unix = bool(unix_listeners) and any(u.connected for u in local if u.pid == pid)
            assert on_tcp or on_unix, report
    finally:
        procs = [p for p in (launcher, robot) if p is not None]
        for proc in procs:
            if proc.poll() is None:
                proc.terminate()
        for proc in procs:
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
