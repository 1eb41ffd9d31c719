"""The shipped TLS / mutual-TLS / access-control configs (examples/security/) work, on loopback.

Certificates come from ``examples/security/make-certs.sh`` (the ``openssl`` command) at test
time. The configs are the shipped files with two textual edits only: the LAN endpoint becomes
``127.0.0.1:<free port>`` and ``certs/`` becomes the test's certificate directory. The hub is
opened from ``sim.json5`` in this process, as the simulator would; it subscribes to everything
and serves a status query, as the simulator does.

Delivery that must not happen is checked with an ordering marker where one exists: the same
session then publishes on a key it may use, and Zenoh delivers one session's puts in order, so
once the marker is in, a message that got through would be in too. Where no key is allowed,
the wait is bounded. A session that cannot connect fails to open within a bounded timeout.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
import zenoh

from tests.conftest import REPO, free_port
from turnpath_hil.bus import close_bounded

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command")

SECURITY = REPO / "examples" / "security"
CONFIGS = sorted(SECURITY.glob("*.json5"))
LAN = "192.168.1.10:7447"
OPEN_TIMEOUT_MS = 30_000  # a client that cannot connect fails after this (hang guard)
REFUSED_TIMEOUT_MS = 3000  # a client that must be refused gives up after this, instead of retrying
ABSENCE_WAIT_S = 1.5  # bounded wait where no ordering marker is available


@pytest.mark.parametrize("path", CONFIGS, ids=[p.name for p in CONFIGS])
def test_every_shipped_config_loads(path: Path) -> None:
    conf = zenoh.Config.from_file(str(path))
    assert conf.get_json("scouting/multicast/enabled") == "false"
    assert conf.get_json("scouting/gossip/enabled") == "false"
    assert conf.get_json("transport/link/protocols") == '["tls"]'
    assert conf.get_json("transport/link/tls/enable_mtls") == "true"


def test_the_hub_denies_by_default() -> None:
    conf = zenoh.Config.from_file(str(SECURITY / "sim.json5"))
    assert conf.get_json("access_control/enabled") == "true"
    assert conf.get_json("access_control/default_permission") == '"deny"'


# ---- a private PKI and the configs pointed at it ---------------------------------------------


@pytest.fixture(scope="module")
def pki(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """certs/ from make-certs.sh (plus an 'intruder' signed by the same CA) and rogue/ from another CA."""
    root = tmp_path_factory.mktemp("pki")
    names = "sim planner controller operator intruder"
    env = {**os.environ, "TURNPATH_CERT_NAMES": names, "TURNPATH_CERT_DAYS": "2"}
    for name in ("certs", "rogue"):
        subprocess.run(
            ["sh", str(SECURITY / "make-certs.sh"), str(root / name)],
            check=True,
            env=env,
            capture_output=True,
            timeout=60,
        )
    return root


def config(
    pki: Path, role: str, port: int, *, certs: str = "certs", key_of: str | None = None, **overrides: str
) -> zenoh.Config:
    """The shipped ``<role>.json5`` on loopback ``port``, with ``certs`` as its certificate directory.

    ``key_of`` swaps in another role's key pair (e.g. the intruder's); ``overrides`` are
    ``insert_json5`` edits applied after loading (``/`` spelled ``__`` in the name).
    """
    text = (SECURITY / f"{role}.json5").read_text().replace(LAN, f"127.0.0.1:{port}")
    text = text.replace('"certs/', f'"{pki / certs}/')
    if key_of is not None:
        text = text.replace(f"/{role}.key", f"/{key_of}.key").replace(f"/{role}.pem", f"/{key_of}.pem")
    path = pki / f"{role}-{port}-{certs}-{key_of}.json5"
    path.write_text(text)
    conf = zenoh.Config.from_file(str(path))
    if role != "sim":
        conf.insert_json5("connect/timeout_ms", str(OPEN_TIMEOUT_MS))
        conf.insert_json5("connect/exit_on_failure", "true")
    for key, value in overrides.items():
        conf.insert_json5(key.replace("__", "/"), value)
    return conf


@contextmanager
def session(conf: zenoh.Config) -> Iterator[zenoh.Session]:
    s = zenoh.open(conf)
    try:
        yield s
    finally:
        close_bounded(s)


class Hub:
    """The simulator's side: records every sample it receives, answers a status query."""

    def __init__(self, s: zenoh.Session) -> None:
        self.session = s
        self.received: list[tuple[str, bytes]] = []
        self.cond = threading.Condition()
        self.sub = s.declare_subscriber("turnpath/**", self._on_sample)
        self.queryable = s.declare_queryable(
            "turnpath/sim/srv/status", lambda q: q.reply("turnpath/sim/srv/status", b'{"v":1}')
        )

    def _on_sample(self, sample: zenoh.Sample) -> None:
        with self.cond:
            self.received.append((str(sample.key_expr), sample.payload.to_bytes()))
            self.cond.notify_all()

    def wait_for(self, key: str, payload: bytes, timeout: float) -> bool:
        with self.cond:
            return self.cond.wait_for(lambda: (key, payload) in self.received, timeout)

    def got(self, key: str, payload: bytes) -> bool:
        with self.cond:
            return (key, payload) in self.received


@pytest.fixture
def hub(pki: Path, port: int) -> Iterator[Hub]:
    with session(config(pki, "sim", port)) as s:
        yield Hub(s)


# ---- TLS and mutual TLS ------------------------------------------------------------------------


def test_with_the_right_certificates_put_and_get_go_through(pki: Path, port: int, hub: Hub) -> None:
    with session(config(pki, "controller", port)) as controller:
        controller.put("turnpath/robot/cmd/wheels", b"from controller")
        assert hub.wait_for("turnpath/robot/cmd/wheels", b"from controller", 10.0)
    with session(config(pki, "operator", port)) as operator:
        replies = list(operator.get("turnpath/sim/srv/status", timeout=5.0))
        assert [r.ok.payload.to_bytes() for r in replies if r.ok is not None] == [b'{"v":1}']


def _refused(conf: zenoh.Config, hub: Hub, key: str = "turnpath/robot/cmd/wheels") -> None:
    """``conf`` cannot open a session to the hub, and (should it open) nothing it puts arrives."""
    conf.insert_json5("connect/timeout_ms", str(REFUSED_TIMEOUT_MS))
    try:
        s = zenoh.open(conf)
    except zenoh.ZError as exc:
        assert "Unable to connect" in str(exc)
        assert not hub.got(key, b"refused?")
        return
    try:
        s.put(key, b"refused?")
        assert not hub.wait_for(key, b"refused?", ABSENCE_WAIT_S), "a refused client got a message through"
    finally:
        close_bounded(s)
    pytest.fail("a client that must be refused opened a session")


def test_without_a_client_certificate_nothing_gets_through(pki: Path, port: int, hub: Hub) -> None:
    conf = config(
        pki,
        "controller",
        port,
        transport__link__tls__enable_mtls="false",
        transport__link__tls__connect_private_key="null",
        transport__link__tls__connect_certificate="null",
    )
    _refused(conf, hub)


def test_with_a_certificate_from_another_ca_nothing_gets_through(pki: Path, port: int, hub: Hub) -> None:
    conf = config(
        pki,
        "controller",
        port,
        transport__link__tls__connect_private_key=f'"{pki / "rogue" / "controller.key"}"',
        transport__link__tls__connect_certificate=f'"{pki / "rogue" / "controller.pem"}"',
    )
    _refused(conf, hub)


def test_a_client_refuses_a_hub_its_ca_did_not_sign(pki: Path, port: int, hub: Hub) -> None:
    rogue_ca = pki / "rogue" / "ca.pem"
    conf = config(pki, "controller", port, transport__link__tls__root_ca_certificate=f'"{rogue_ca}"')
    _refused(conf, hub)


def test_plain_tcp_to_the_tls_port_gets_nothing_through(pki: Path, port: int, hub: Hub) -> None:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", f'["tcp/127.0.0.1:{port}"]')
    conf.insert_json5("connect/timeout_ms", str(OPEN_TIMEOUT_MS))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    _refused(conf, hub)


def test_the_hub_opens_no_plain_listener(pki: Path, port: int) -> None:
    """protocols: ["tls"] makes a tcp/ endpoint in the hub's config an error, not an open port."""
    conf = config(pki, "sim", port, listen__endpoints=f'["tcp/127.0.0.1:{free_port()}"]')
    with pytest.raises(zenoh.ZError):
        zenoh.open(conf).close()


# ---- access control (cert_common_names subjects, default deny) ---------------------------------


def _denied_then_marker(s: zenoh.Session, hub: Hub, denied: str, marker: str) -> None:
    s.put(denied, b"denied?")
    s.put(marker, b"marker")
    assert hub.wait_for(marker, b"marker", 10.0), f"allowed {marker} never arrived"
    assert not hub.got(denied, b"denied?"), f"{denied} got through the access control"


@pytest.mark.parametrize(
    "denied",
    [
        "turnpath/robot2/cmd/wheels",
        "turnpath/robot/goal",
        "turnpath/robot/path",
        "turnpath/robot/odom",
        "turnpath/sim/clock",
        "other/robot/cmd/wheels",
    ],
)
def test_the_controller_may_publish_only_commands_for_its_robot(
    pki: Path, port: int, hub: Hub, denied: str
) -> None:
    with session(config(pki, "controller", port)) as controller:
        _denied_then_marker(controller, hub, denied, "turnpath/robot/cmd/wheels")


def test_the_planner_may_not_command_the_wheels(pki: Path, port: int, hub: Hub) -> None:
    with session(config(pki, "planner", port)) as planner:
        _denied_then_marker(planner, hub, "turnpath/robot/cmd/wheels", "turnpath/robot/path")


def test_a_certificate_of_the_right_ca_but_an_unknown_name_can_do_nothing(
    pki: Path, port: int, hub: Hub
) -> None:
    with session(config(pki, "controller", port, key_of="intruder")) as intruder:
        intruder.put("turnpath/robot/cmd/wheels", b"intruder")
        replies = list(intruder.get("turnpath/sim/srv/status", timeout=ABSENCE_WAIT_S))
        assert [r for r in replies if r.ok is not None] == []
        assert not hub.got("turnpath/robot/cmd/wheels", b"intruder")


def test_odometry_reaches_the_controller_but_not_an_intruder(pki: Path, port: int, hub: Hub) -> None:
    got = {"controller": threading.Event(), "intruder": threading.Event()}
    with (
        session(config(pki, "controller", port)) as controller,
        session(config(pki, "controller", port, key_of="intruder")) as intruder,
    ):
        subs = [
            controller.declare_subscriber("turnpath/robot/odom", lambda _s: got["controller"].set()),
            intruder.declare_subscriber("turnpath/robot/odom", lambda _s: got["intruder"].set()),
        ]
        for _ in range(100):  # until the controller's subscription has reached the hub
            hub.session.put("turnpath/robot/odom", b'{"v":1}')
            if got["controller"].wait(0.1):
                break
        assert got["controller"].is_set()
        hub.session.put("turnpath/robot/odom", b'{"v":1}')
        assert not got["intruder"].wait(ABSENCE_WAIT_S)
        for sub in subs:
            sub.undeclare()


# ---- the closed loop over mutual TLS under the shipped access-control policy ---------------------


def _config_file(pki: Path, role: str, port: int) -> Path:
    """The shipped ``<role>.json5`` as a file on loopback ``port`` with the test's certificates."""
    text = (SECURITY / f"{role}.json5").read_text().replace(LAN, f"127.0.0.1:{port}")
    path = pki / f"{role}-{port}.json5"
    path.write_text(text.replace('"certs/', f'"{pki / "certs"}/'))
    return path


@pytest.mark.slow
def test_the_loop_reaches_the_goal_over_mtls_with_access_control(
    pki: Path, port: int, tmp_path: Path
) -> None:
    """Simulator, planner and controller as processes, each on its shipped config; the test is
    the operator. The policy lets every part do its job: the robot reaches the goal."""
    from turnpath_hil.bus import decode, encode
    from turnpath_hil.bus.messages import ControllerStatus, GoalRequest, PathMessage
    from turnpath_hil.nodes.common import wait_for_liveliness
    from turnpath_hil.scenario import load_scenario

    scenario = REPO / "scenarios" / "paper" / "fig9a.yaml"
    (robot,) = load_scenario(scenario).robots
    goal = robot.goal
    assert goal is not None
    argv = {
        "sim": ["sim", str(scenario), "--lidar-rate", "0"],
        "planner": ["planner"],
        "controller": ["controller"],
    }
    procs: dict[str, subprocess.Popen[bytes]] = {}
    try:
        for role, args in argv.items():
            with open(tmp_path / f"{role}.log", "wb") as out:
                procs[role] = subprocess.Popen(
                    [
                        sys.executable,
                        "-m",
                        "turnpath_hil.cli",
                        *args,
                        "--zenoh-config",
                        str(_config_file(pki, role, port)),
                    ],
                    cwd=REPO,
                    stdin=subprocess.DEVNULL,
                    stdout=out,
                    stderr=out,
                )
        cond = threading.Condition()
        seen: dict[str, list[object]] = {"path": [], "status": []}

        def keep(kind: str, cls: type) -> Callable[[zenoh.Sample], None]:
            def on_sample(sample: zenoh.Sample) -> None:
                with cond:
                    seen[kind].append(decode(cls, sample.payload.to_bytes()))
                    cond.notify_all()

            return on_sample

        operator_conf = config(pki, "operator", port, connect__timeout_ms="60000")
        with session(operator_conf) as operator:
            subs = [
                operator.declare_subscriber("turnpath/robot/path", keep("path", PathMessage)),
                operator.declare_subscriber(
                    "turnpath/robot/controller/status", keep("status", ControllerStatus)
                ),
            ]
            for key in ("turnpath/alive/sim", "turnpath/alive/planner", "turnpath/robot/alive/controller"):
                assert wait_for_liveliness(operator, key, 60.0), f"{key} never came up\n{_logs(tmp_path)}"
            for _ in range(60):  # resent until the planner answers
                operator.put("turnpath/robot/goal", encode(GoalRequest(goal[0], goal[1], seq=1)))
                with cond:
                    if cond.wait_for(lambda: bool(seen["path"]), 1.0):
                        break
            with cond:
                reached = cond.wait_for(lambda: any(s.mode == "done" for s in seen["status"]), 120.0)
            assert reached, _logs(tmp_path)
            for sub in subs:
                sub.undeclare()
        assert all(p.poll() is None for p in procs.values()), _logs(tmp_path)
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.terminate()
        for p in procs.values():
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def _logs(tmp_path: Path) -> str:
    return "\n".join(
        f"--- {log.name}\n{log.read_text(errors='replace')[-1500:]}" for log in tmp_path.glob("*.log")
    )
