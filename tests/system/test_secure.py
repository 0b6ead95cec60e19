"""deploy/secure.toml: mutual TLS with the certificates of `placemate certs` and the router's
access control, which enforces the owner table (`runtime.owners`). A session without a
certificate of the robot's CA cannot connect; a process with a valid certificate but another
name cannot move the arm (the arm never sees its command), start trials, report the arm's
state or a trial's end, declare another process's liveliness or answer another's queryable;
the owners can; a trial runs through all of these forgeries unaffected; and a peer cannot
get around the router."""

from __future__ import annotations

import json
import stat
import threading
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgpack
import pytest
import zenoh
from cryptography import x509
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from placemate.app.certs import cli as certs_cli
from placemate.app.certs import generate
from placemate.app.trials import SYSTEM_PROCESSES, make_jobs, run_trials
from placemate.runtime import bus as busmod
from placemate.runtime.bus import zenoh_config
from placemate.runtime.client import Client
from placemate.runtime.config import BusConfig, ConfigError, build, load_deploy
from placemate.runtime.messages import ArmCommand, ArmRecover, ArmState, Header, TrialControl, TrialEvent, encode
from placemate.runtime.owners import Identities
from tests.support.harness import REPO, Inbox, System, free_port, robot_deploy

pytestmark = pytest.mark.timeout(60)
SECURE = REPO / "deploy" / "secure.toml"
NAMES = ["supervisor", "operator", "planner", "tracking", "speech", "arm", "face"]


def secure_bus_table() -> dict[str, Any]:
    table: dict[str, Any] = tomllib.loads(SECURE.read_text())["bus"]
    return table


# --- certificates ---


def _cn(cert: x509.Certificate) -> str:
    return str(cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value)


def test_certs_are_one_per_process_signed_by_the_robot_ca(tmp_path: Path) -> None:
    assert certs_cli([str(tmp_path), "--name", "testnode", "--host", "10.77.0.1"]) == 0
    ca = x509.load_pem_x509_certificate((tmp_path / "ca.pem").read_bytes())
    ca_key = ca.public_key()
    assert isinstance(ca_key, ec.EllipticCurvePublicKey)
    for name in ["supervisor", "operator", "tracking", "speech", "planner", "arm", "face", "testnode"]:
        cert = x509.load_pem_x509_certificate((tmp_path / f"{name}.pem").read_bytes())
        assert _cn(cert) == name
        assert cert.issuer == ca.subject
        cert.verify_directly_issued_by(ca)
        assert stat.S_IMODE((tmp_path / f"{name}.key").stat().st_mode) == 0o600
        usages = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
        # Only the router's certificate may serve, and it names the router's addresses.
        assert (ExtendedKeyUsageOID.SERVER_AUTH in usages) == (name == "supervisor")
    san = x509.load_pem_x509_certificate((tmp_path / "supervisor.pem").read_bytes()).extensions \
        .get_extension_for_class(x509.SubjectAlternativeName).value
    assert [str(ip) for ip in san.get_values_for_type(x509.IPAddress)] == ["10.77.0.1"]
    assert stat.S_IMODE((tmp_path / "ca.key").stat().st_mode) == 0o600
    # Certificates issued later join the same robot: the CA is reused.
    ca_before = (tmp_path / "ca.pem").read_bytes()
    assert certs_cli([str(tmp_path), "--name", "extra"]) == 0
    assert (tmp_path / "ca.pem").read_bytes() == ca_before
    extra = x509.load_pem_x509_certificate((tmp_path / "extra.pem").read_bytes())
    extra.verify_directly_issued_by(ca)


def test_certs_for_a_deploy_file_cover_its_processes_and_router_address(tmp_path: Path) -> None:
    deploy = tmp_path / "d.toml"
    port = free_port()
    deploy.write_text(f'[bus]\nmode = "client"\nconnect = ["tls/192.0.2.7:{port}"]\nlisten = []\n'
                      f'router_listen = ["tls/192.0.2.7:{port}"]\ntls_dir = "x"\n'
                      '[processes.testnode]\nmodule = "tests.support.testnode"\n')
    assert certs_cli([str(tmp_path / "c"), "--deploy", str(deploy)]) == 0
    assert sorted(p.stem for p in (tmp_path / "c").glob("*.pem")) == ["ca", "operator", "supervisor", "testnode"]
    san = x509.load_pem_x509_certificate((tmp_path / "c" / "supervisor.pem").read_bytes()).extensions \
        .get_extension_for_class(x509.SubjectAlternativeName).value
    assert "192.0.2.7" in [str(ip) for ip in san.get_values_for_type(x509.IPAddress)]


def test_certs_bad_input_is_an_error_that_writes_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert certs_cli([str(tmp_path / "c"), "--name", "../evil"]) == 2
    assert "'../evil'" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()
    assert certs_cli([str(tmp_path / "c"), "--days", "0"]) == 2
    assert not (tmp_path / "c").exists()


# --- the deploy file's [bus] ---


def test_secure_deploy_file_is_tls_client_mode_with_access_control() -> None:
    deploy = load_deploy(SECURE)
    bus = deploy.bus
    assert bus.mode == "client" and not bus.listen and not bus.multicast
    assert all(e.startswith("tls/127.0.0.1:") for e in (*bus.connect, *bus.router_listen))
    assert not bus.writers, "the owner table decides who writes what; bus.writers only overrides it"
    assert bus.as_router().writers == bus.writers and bus.as_router().tls_dir == bus.tls_dir


def test_default_deploy_stays_on_loopback() -> None:
    bus = load_deploy(REPO / "deploy" / "sim.toml").bus
    assert not bus.multicast
    assert all(e.split("/", 1)[1].startswith("127.0.0.1:") for e in (*bus.connect, *bus.listen, *bus.router_listen))
    assert not bus.tls_dir and not bus.writers


@pytest.mark.parametrize(("change", "key", "words"), [
    ({"mode": "peer"}, "bus.mode", "past the router"),
    ({"listen": ["tls/127.0.0.1:0"]}, "bus.listen", "past the router"),
    ({"connect": ["tcp/127.0.0.1:7448"]}, "bus.connect", "tls/HOST:PORT"),
    ({"tls_dir": "", "writers": {"arm/command": ["planner"]}}, "bus.writers", "placemate certs"),
    ({"writers": {"arm/comand": ["planner"]}}, "bus.writers", "unknown key 'arm/comand'"),
    ({"writers": {"arm/command": []}}, "bus.writers", "at least one"),
    ({"writers": {"arm/command": ["plan ner"]}}, "bus.writers", "not a process name"),
])
def test_bad_secure_bus_settings_name_the_key(change: dict[str, Any], key: str, words: str) -> None:
    table = {**secure_bus_table(), **change}
    with pytest.raises(ConfigError) as e:
        build(BusConfig, table, "bus")
    assert key in str(e.value) and words in str(e.value)


def test_a_missing_certificate_names_the_file_and_the_fix(tmp_path: Path) -> None:
    bus = build(BusConfig, {**secure_bus_table(), "tls_dir": str(tmp_path)}, "bus")
    with pytest.raises(ValueError, match=r"ca\.pem not found.*placemate certs"):
        zenoh_config(bus, "planner", "placemate/x")
    generate(tmp_path, ["arm"])
    with pytest.raises(ValueError, match=r"no certificate for 'planner'.*operator\.pem.*--name planner"):
        zenoh_config(bus, "planner", "placemate/x")


def _granted(acl: dict[str, Any], name: str, message: str) -> set[str]:
    """The keys `name`'s certificate may send `message` on into the router."""
    subjects = {s["id"] for s in acl["subjects"] if "cert_common_names" not in s or name in s["cert_common_names"]}
    rules = {r for p in acl["policies"] if set(p["subjects"]) & subjects for r in p["rules"]}
    return {k for r in acl["rules"] if r["id"] in rules and r["permission"] == "allow" and "ingress" in r["flows"]
            and message in r["messages"] for k in r["key_exprs"]}


def test_access_control_denies_by_default_and_grants_each_owner_its_own() -> None:
    bus = build(BusConfig, secure_bus_table(), "bus")
    ids = Identities.of(["planner", "tracking", "speech", "arm", "face"], ["b"])
    acl = busmod.access_control(bus, "placemate/r", ids)
    assert acl["enabled"] and acl["default_permission"] == "deny"
    ns = "placemate/r"
    assert _granted(acl, "arm", "put") == {f"{ns}/arm/state"}
    assert _granted(acl, "planner", "put") == {f"{ns}/{k}" for k in ("scene", "planner/belief", "planner/action",
                                                                      "arm/command", "trial/control", "trial/event")}
    assert _granted(acl, "operator", "put") == {f"{ns}/arm/recover", f"{ns}/trial/control"}
    assert _granted(acl, "face", "put") == set()
    assert _granted(acl, "tracking", "liveliness_token") == {f"{ns}/alive/tracking"}
    assert _granted(acl, "operator", "liveliness_token") == set()
    assert _granted(acl, "planner", "reply") == {f"{ns}/scene", f"{ns}/stats/planner"}
    assert _granted(acl, "supervisor-b", "reply") == {f"{ns}/supervisor/status", f"{ns}/stats/supervisor-b"}
    assert f"{ns}/supervisor/status" not in _granted(acl, "tracking", "declare_queryable")
    # anyone of the robot may listen and ask
    assert _granted(acl, "operator", "query") == {f"{ns}/**"}
    # bus.writers replaces a key's publishers
    more = build(BusConfig, {**secure_bus_table(), "writers": {"arm/command": ["planner", "face"]}}, "bus")
    assert f"{ns}/arm/command" in _granted(busmod.access_control(more, ns, ids), "face", "put")


# --- a running secure system ---


@dataclass
class Secure:
    system: System
    certs: Path
    sets: tuple[str, ...]
    clients: dict[str, Client]

    def bus(self) -> BusConfig:
        return load_deploy(self.system.path, self.sets).bus

    def client(self, name: str) -> Client:
        if name not in self.clients:
            self.clients[name] = Client(name, self.system.ns, self.bus())
        return self.clients[name]


@pytest.fixture(scope="module")
def secure(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Secure]:
    """The supervisor (router with the access control of deploy/secure.toml) and the robot
    (the arm's file driver; the face disabled: the tests' watcher has the face's
    certificate), every process a TLS client with its own certificate."""
    tmp = tmp_path_factory.mktemp("secure")
    certs = tmp / "certs"
    generate(certs, NAMES)
    endpoint = f"tls/127.0.0.1:{free_port()}"
    bus = secure_bus_table()
    bus.update(connect=[endpoint], router_listen=[endpoint], tls_dir=str(certs))
    robot = robot_deploy(arm={"driver": "file", "time_scale": 50.0, "cache_dir": str(tmp / "cache")})
    robot["processes"]["face"]["enabled"] = False  # a process of the robot, so its certificate counts
    s = System(tmp, {**robot, "bus": bus})
    state = Secure(s, certs, (), {})
    try:
        s.up()
        state.client("face").wait_alive(["supervisor", *SYSTEM_PROCESSES], timeout=90,
                                        describe=lambda n: f"; log:\n{s.log_tail('supervisor')}")
        yield state
    finally:
        for c in state.clients.values():
            c.close()
        s.close()


def _refusing(conf: zenoh.Config) -> zenoh.Config:
    """Give up connecting after 2 s instead of retrying for ever."""
    conf.insert_json5("connect/timeout_ms", "2000")
    conf.insert_json5("connect/exit_on_failure", "true")
    return conf


def test_a_session_without_a_certificate_cannot_connect(secure: Secure) -> None:
    bus = secure.bus()
    no_cert = _refusing(zenoh_config(bus, "operator", secure.system.ns))
    no_cert.insert_json5("transport/link/tls", json.dumps({"root_ca_certificate": str(secure.certs / "ca.pem")}))
    with pytest.raises(zenoh.ZError):
        zenoh.open(no_cert)
    plain = _refusing(zenoh_config(BusConfig(mode="client", connect=tuple(
        e.replace("tls/", "tcp/") for e in bus.connect), listen=()), "operator"))
    with pytest.raises(zenoh.ZError):
        zenoh.open(plain)
    # The same settings with the operator's certificate connect: the refusals were the certificate's.
    zenoh.open(_refusing(zenoh_config(bus, "operator", secure.system.ns))).close()


def test_a_certificate_of_another_ca_cannot_connect(secure: Secure, tmp_path: Path) -> None:
    generate(tmp_path, ["planner"])  # a planner certificate, but not of this robot's CA
    bus = secure.bus()
    impostor = _refusing(zenoh_config(bus, "planner", secure.system.ns))
    impostor.insert_json5("transport/link/tls/connect_certificate", json.dumps(str(tmp_path / "planner.pem")))
    impostor.insert_json5("transport/link/tls/connect_private_key", json.dumps(str(tmp_path / "planner.key")))
    with pytest.raises(zenoh.ZError):
        zenoh.open(impostor)


def _wait_matching(session: zenoh.Session, key: str, timeout: float = 10.0) -> None:
    """Wait until `session` knows a subscriber of `key`: a session puts nothing on a key
    before it has learnt of one, which would pass for a refusal."""
    publisher = session.declare_publisher(key)
    matched = threading.Event()
    listener = publisher.declare_matching_listener(lambda status: matched.set() if status.matching else None)
    if publisher.matching_status.matching:
        matched.set()
    try:
        assert matched.wait(timeout), f"no subscriber of {key} known within {timeout} s"
    finally:
        listener.undeclare()
        publisher.undeclare()


def test_only_the_supervisor_certificate_may_serve(tmp_path: Path) -> None:
    """A process's key cannot pose as the router: its certificate is for clients only."""
    generate(tmp_path, ["supervisor", "planner", "operator"])
    endpoint = f"tls/127.0.0.1:{free_port()}"
    bus = build(BusConfig, {**secure_bus_table(), "connect": [endpoint], "router_listen": [endpoint],
                            "tls_dir": str(tmp_path)}, "bus")
    for server, serves in (("planner", False), ("supervisor", True)):
        with zenoh.open(zenoh_config(bus.as_router(), server, "placemate/x")):
            client = _refusing(zenoh_config(bus, "operator", "placemate/x"))
            if serves:
                zenoh.open(client).close()
            else:
                with pytest.raises(zenoh.ZError):
                    zenoh.open(client)


def _as_planner(msg: Any) -> bytes:
    """The message with a header claiming the planner sent it: the arm trusts only the
    planner's `src`, and a header is easy to forge, a certificate is not."""
    return encode(msg, Header(stamp=1.0, src="planner", seq=0))


def _put_then_barrier(client: Client, msgs: list[Any], through: list[str]) -> None:
    """Put `msgs` from `client` (as if from the planner), then query `stats/<p>` of each process in `through`. A
    reply comes back over the links a put that passed the router took before it, so
    whatever of `msgs` got through is already queued at those processes."""
    for m in msgs:
        _wait_matching(client.node.session, busmod.key(client.node.ns, m.KEY))
    done = threading.Event()
    answered: list[str] = []

    def act() -> None:
        for m in msgs:
            client.node.publish_raw(m.KEY, _as_planner(m))
        for p in through:
            if client.node.query(f"stats/{p}", timeout=5.0):
                answered.append(p)
        done.set()

    client.node.post(act)
    assert done.wait(15) and answered == through, f"no stats reply from {set(through) - set(answered)}"


def test_only_the_planner_moves_the_arm(secure: Secure) -> None:
    watcher = secure.client("face")
    watcher.node.serve_stats()
    states: Inbox[ArmState] = watcher.inbox(ArmState)
    controls: Inbox[TrialControl] = watcher.inbox(TrialControl)
    states.get(timeout=10)
    # Valid certificates, other names: tracking may do neither, the operator only trial/control.
    _put_then_barrier(secure.client("tracking"), [ArmCommand(101, "home", None),
                                                  TrialControl("start", 101, "GYR", "simple")], ["arm", "face"])
    _put_then_barrier(secure.client("operator"), [ArmCommand(102, "home", None),
                                                  TrialControl("stop", 102, "GYR", "simple")], ["arm", "face"])
    _put_then_barrier(secure.client("planner"), [ArmCommand(103, "home", None),
                                                 TrialControl("stop", 103, "GYR", "simple")], ["arm", "face"])
    answer = states.get(lambda s: s.last_id == 103, timeout=10)
    assert answer.last_id == 103
    assert not [s for s in states.messages() if s.last_id in (101, 102)], "the arm saw a forbidden command"
    controls.get(lambda c: c.trial == 103, timeout=10)
    assert [c.trial for c in controls.messages()] == [102, 103]
    assert secure.system.procs["supervisor"].poll() is None


def test_only_the_operator_recovers_the_arm(secure: Secure) -> None:
    """Tracking's and the planner's certificates ask the arm to recover: the router refuses
    both; the operator's request reaches the arm, which answers it (the file driver has
    nothing to recover)."""
    watcher = secure.client("face")
    watcher.node.serve_stats()
    states: Inbox[ArmState] = watcher.inbox(ArmState, sources=("arm",))
    states.get(timeout=10)
    for identity, rid in (("tracking", 201), ("planner", 202), ("operator", 203)):
        _put_then_barrier(secure.client(identity), [ArmRecover(rid)], ["arm", "face"])
    answer = states.get(lambda s: s.recover_id == 203, timeout=10)
    assert answer.fault is None
    assert not [s for s in states.messages() if s.recover_id in (201, 202)], "a forbidden recovery reached the arm"


def _forger(secure: Secure, identity: str) -> zenoh.Session:
    """A session presenting `identity`'s certificate, for forgeries the Client does not make."""
    return zenoh.open(zenoh_config(secure.bus(), identity, secure.system.ns))


def _reached_router(session: zenoh.Session, ns: str) -> None:
    """Ask the arm for its stats: the router takes what a link sends in order, and sends a
    declaration no later than a query after it, so once the arm's answer is back the
    router has judged every declaration `session` made before."""
    assert list(session.get(f"{ns}/stats/arm", timeout=5.0)), "the arm's stats did not answer"


def test_a_forged_arm_state_is_refused(secure: Secure) -> None:
    """The operator's and tracking's certificates put a 'place done' arm state claiming to be
    the arm's: neither gets past the router; the arm's own states do."""
    watcher = secure.client("face")
    watcher.node.serve_stats()
    states: Inbox[ArmState] = watcher.inbox(ArmState, sources=("arm",))
    real = states.get(timeout=10)
    forged = ArmState(joints=real.joints, ee=real.ee, holding=False, busy=False, last_id=999, last_ok=True,
                      error=None, target=(0.9, 0.1), placed=(0.9, 0.1))
    for identity in ("operator", "tracking"):
        forger = secure.client(identity)
        _wait_matching(forger.node.session, busmod.key(secure.system.ns, ArmState.KEY))
        forger.node.post(lambda f=forger: f.node.publish_raw(ArmState.KEY, encode(forged, Header(1.0, "arm", 0))))
        _put_then_barrier(forger, [], ["face"])
    after = len(states)
    states.get(lambda s: True, timeout=10, start=after)  # the arm's own states still arrive
    assert not [s for s in states.messages() if s.last_id == 999], "a forged arm state got through"


def test_a_forged_trial_event_is_refused(secure: Secure) -> None:
    """Tracking's certificate reports a trial 'placed' as the planner: `placemate trial` never
    sees it (it takes events from the planner only, and the router refused the put)."""
    watcher = secure.client("face")
    watcher.node.serve_stats()
    events: Inbox[TrialEvent] = watcher.inbox(TrialEvent)
    forger = secure.client("tracking")
    _wait_matching(forger.node.session, busmod.key(secure.system.ns, TrialEvent.KEY))
    forged = TrialEvent(trial=77, kind="placed", step=3, xy=(0.5, 0.5), duration=1.0)
    forger.node.post(lambda: forger.node.publish_raw(TrialEvent.KEY, encode(forged, Header(1.0, "planner", 0))))
    _put_then_barrier(forger, [], ["face"])
    assert not events.messages(), "a forged trial event got through"


def test_a_forged_liveliness_token_is_refused(secure: Secure) -> None:
    """Tracking's certificate declares `alive/face` (no face runs here): the router refuses
    it, so no one counts the face alive; the face's own certificate may declare it."""
    ns = secure.system.ns
    observer = _forger(secure, "operator")
    try:
        for identity, admitted in (("tracking", False), ("face", True)):
            with _forger(secure, identity) as session:
                token = session.liveliness().declare_token(f"{ns}/alive/face")
                _reached_router(session, ns)
                seen = [str(r.ok.key_expr) for r in observer.liveliness().get(f"{ns}/alive/face", timeout=5.0)
                        if r.ok is not None]
                assert bool(seen) == admitted, f"{identity}: alive/face seen {seen}"
                token.undeclare()
    finally:
        observer.close()


def test_a_forged_status_reply_is_refused(secure: Secure) -> None:
    """Tracking's certificate serves `supervisor/status` with every process at pid 1: the
    router neither routes a query to it nor admits its reply; `placemate status` shows the
    real supervisor's answer."""
    ns = secure.system.ns
    forged = msgpack.packb({n: {"state": "running", "pid": 1, "restarts": 0, "uptime": 1.0, "last_exit": None}
                            for n in SYSTEM_PROCESSES})
    with _forger(secure, "tracking") as session:
        queryable = session.declare_queryable(f"{ns}/supervisor/status", lambda q: q.reply(q.key_expr, forged))
        _reached_router(session, ns)
        replies = secure.client("operator").node.query("supervisor/status", timeout=5.0)
        queryable.undeclare()
    assert len(replies) == 1, f"{len(replies)} status replies"
    status = msgpack.unpackb(replies[0][1], raw=False)
    assert all(status[n]["pid"] not in (None, 1) for n in SYSTEM_PROCESSES), status


def test_a_trial_runs_through_the_forgeries(secure: Secure) -> None:
    """A trial with every forgery above made while it runs ends as it would have: placed
    where the planner put it, one start and one end reported."""
    operator = secure.client("operator")
    deploy = load_deploy(secure.system.path)
    (job,) = make_jobs(deploy, ["GYR-HF"], [("simple", 1)], seed=3, first_trial=500)
    events: Inbox[TrialEvent] = operator.inbox(TrialEvent, sources=("planner",))
    result: list[Any] = []
    runner = threading.Thread(target=lambda: result.extend(run_trials(operator, [job], timeout_s=60)))
    runner.start()
    events.get(lambda e: e.trial == 500 and e.kind == "started", timeout=30)
    tracking = secure.client("tracking")
    fake_end = TrialEvent(trial=500, kind="placed", step=1, xy=(0.1, 0.1), duration=0.1)
    tracking.node.post(lambda: tracking.node.publish_raw(TrialEvent.KEY, encode(fake_end, Header(1.0, "planner", 0))))
    with _forger(secure, "tracking") as session:
        token = session.liveliness().declare_token(f"{secure.system.ns}/alive/planner")
        runner.join(70)
        token.undeclare()
    (outcome,) = result
    assert outcome.placed and outcome.event.xy != (0.1, 0.1), outcome
    assert [e.kind for e in events.messages() if e.trial == 500] == ["started", "placed"]


def test_a_peer_cannot_go_around_the_router(secure: Secure) -> None:
    """Peers meet through the router's gossip and would then talk directly, past its access
    control: a peer with a valid certificate, listening, still reaches the arm only through
    the router, because every process of the robot is the router's client."""
    watcher = secure.client("face")
    states: Inbox[ArmState] = watcher.inbox(ArmState)
    states.get(timeout=10)
    bus = secure.bus()
    conf = zenoh_config(bus, "tracking", secure.system.ns)
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", json.dumps([f"tls/127.0.0.1:{free_port()}"]))
    conf.insert_json5("transport/link/tls/listen_certificate", json.dumps(str(secure.certs / "supervisor.pem")))
    conf.insert_json5("transport/link/tls/listen_private_key", json.dumps(str(secure.certs / "supervisor.key")))
    ns = secure.system.ns
    with zenoh.open(conf) as peer:
        command = ArmCommand(201, "home", None)
        _wait_matching(peer, f"{ns}/{ArmCommand.KEY}")
        peer.put(f"{ns}/{ArmCommand.KEY}", _as_planner(command))
        assert list(peer.get(f"{ns}/stats/arm", timeout=5.0)), "the arm's stats did not answer the peer"
        _put_then_barrier(secure.client("planner"), [ArmCommand(202, "home", None)], ["arm"])
        states.get(lambda s: s.last_id == 202, timeout=10)
        assert not [s for s in states.messages() if s.last_id == 201], "a peer's command went around the router"
