"""Client plumbing over a real Zenoh network without the Rust services: a Python router and a
Python peer answering as the footstep and wbik services would, with the golden messages."""

from __future__ import annotations

import json
import logging
import socket
import struct
import threading
import time
from pathlib import Path
from typing import Iterator, List

import pytest
import zenoh

from conftest import GOLDEN, REPO
from hybrid_wpg import Client, ClientError, auth, keys, wire
from hybrid_wpg.client import (
    LEASE_BEAT_MS, LINK_LEASE_MS, RESEND_PERIOD_S, STREAMS, AckTimeoutError, StreamTimeoutError,
    session_config,
)

ROBOT = "humanoid28"
#: Offset of `id` in a CommandAck payload: prefix, header (robot "humanoid28", tick, t, origin).
ACK_ID_AT = 4 + 8 + 10 + 8 + 8 + 8


def golden(name: str) -> bytes:
    return (GOLDEN / f"{name}.bin").read_bytes()


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def test_session_config_mirrors_node_args(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    c = session_config()
    assert json.loads(c.get_json("mode")) == "client"  # through the router, listening nowhere
    assert json.loads(c.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(c.get_json("scouting/multicast/enabled")) is False
    assert json.loads(c.get_json("transport/link/tx/lease")) == LINK_LEASE_MS
    node_rs = (REPO / "common" / "node" / "src" / "lib.rs").read_text()
    assert f"pub const LINK_LEASE_MS: u64 = {LINK_LEASE_MS};" in node_rs
    assert f"pub const LEASE_BEAT_MS: u64 = {LEASE_BEAT_MS};" in node_rs
    c = session_config(connect=["tcp/127.0.0.1:7500"], mode="client", listen=["tcp/127.0.0.1:7501"])
    assert json.loads(c.get_json("mode")) == "client"
    assert json.loads(c.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7500"]
    assert json.loads(c.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7501"]
    with pytest.raises(ValueError, match="every session is a client of the router"):
        session_config(mode="peer")
    # A config file decides what the options leave open, but not what safety relies on:
    # each of those it sets otherwise is overridden, with a line saying so.
    f = tmp_path / "zenoh.json5"
    f.write_text('{ mode: "peer", connect: { endpoints: ["tcp/127.0.0.1:7600"] },'
                 ' scouting: { multicast: { enabled: true } },'
                 ' transport: { link: { tx: { lease: 60000 } } } }')
    with caplog.at_level(logging.WARNING, logger="hybrid_wpg"):
        c = session_config(config_file=str(f))
    assert json.loads(c.get_json("mode")) == "client"
    assert json.loads(c.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7600"]
    assert json.loads(c.get_json("scouting/multicast/enabled")) is False
    assert json.loads(c.get_json("transport/link/tx/lease")) == LINK_LEASE_MS
    overridden = [r.getMessage() for r in caplog.records if "overridden" in r.getMessage()]
    assert len(overridden) == 3, overridden
    assert any("transport/link/tx/lease = 60000 overridden: 2000" in m for m in overridden), overridden
    # A file that leaves them alone is not reported.
    caplog.clear()
    f.write_text('{ connect: { endpoints: ["tcp/127.0.0.1:7700"] } }')
    with caplog.at_level(logging.WARNING, logger="hybrid_wpg"):
        c = session_config(config_file=str(f), connect=["tcp/127.0.0.1:7800"])
    assert json.loads(c.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7800"]
    assert not [r for r in caplog.records if "overridden" in r.getMessage()]


def test_credentials_come_from_the_users_file_and_a_shared_file_is_refused(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(auth.SECRETS_ENV, str(tmp_path))
    with pytest.raises(auth.CredentialsError, match="wpg up. creates them"):
        session_config(user="operator")
    users = tmp_path / auth.USERS_FILE
    users.write_text("# made by wpg up\noperator:0123abcd\nobserver:ffee:00\n")
    users.chmod(0o600)
    c = session_config(user="observer")
    assert json.loads(c.get_json("transport/auth/usrpwd/user")) == "observer"
    assert json.loads(c.get_json("transport/auth/usrpwd/password")) == "ffee:00"
    with pytest.raises(auth.CredentialsError, match="no user 'svc-sim'"):
        session_config(user=auth.service_user("sim"))
    # A service's session takes the id derived from its secret (the router blocks only toward
    # those); the Rust side's unit test pins the same value for the same inputs.
    users.write_text("svc-pipeline:00112233445566778899aabbccddeeff\noperator:0123abcd\n")
    c = session_config(user=auth.service_user("pipeline"))
    assert json.loads(c.get_json("id")) == "ca9c4e2adb9babb9b55d3469d6a44233"
    node_rs = (REPO / "common" / "node" / "src" / "auth.rs").read_text()
    assert '"ca9c4e2adb9babb9b55d3469d6a44233"' in node_rs
    assert json.loads(session_config(user="operator").get_json("id")) != json.loads(c.get_json("id"))
    users.chmod(0o644)
    with pytest.raises(auth.CredentialsError, match="readable by others"):
        session_config(user="operator")


def test_every_secret_gives_a_session_id_zenoh_accepts(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Zenoh refuses an id that begins with 0 ("Leading 0s are not valid"): one service
    secret in sixteen drew such a digest. Every id of 10 000 random secrets goes through
    Zenoh's own parser (the Python binding's config, which refuses a bad id), and the secret
    whose digest begins with 000 gives the same digits as the Rust side's unit test."""
    import secrets as random_secrets
    leading_zeros = 0
    for _ in range(10_000):
        secret = random_secrets.token_hex(16)
        sid = auth.session_id("svc-pipeline", secret)
        assert sid is not None and not sid.startswith("0") and len(sid) <= 32
        zenoh.Config().insert_json5("id", json.dumps(sid))  # raises on an id Zenoh refuses
        leading_zeros += auth.session_id("svc-pipeline", secret) != hashlib_digest(secret)
    assert 450 < leading_zeros < 800  # 1/16 of 10 000 = 625: the failing case was drawn
    with pytest.raises(zenoh.ZError):
        zenoh.Config().insert_json5("id", json.dumps("000f8eb0de44d5115d0f6f6ce106ea5e"))
    monkeypatch.setenv(auth.SECRETS_ENV, str(tmp_path))
    users = tmp_path / auth.USERS_FILE
    users.write_text("svc-pipeline:000000000000000000000000000006bc\n")
    users.chmod(0o600)
    c = session_config(user=auth.service_user("pipeline"))
    assert json.loads(c.get_json("id")) == "f8eb0de44d5115d0f6f6ce106ea5e"
    node_rs = (REPO / "common" / "node" / "src" / "auth.rs").read_text()
    assert '"f8eb0de44d5115d0f6f6ce106ea5e"' in node_rs


def hashlib_digest(secret: str) -> str:
    """The first 32 hex digits of a service id's digest, leading zeros kept (the ids before
    they were made valid)."""
    import hashlib
    return hashlib.sha3_256(
        f"hybrid-wpg session id\0svc-pipeline\0{secret}".encode()).hexdigest()[:32]


@pytest.fixture
def endpoint() -> Iterator[str]:
    """A Zenoh router on a free loopback port, as `wpg up` runs one."""
    ep = free_endpoint()
    config = zenoh.Config()
    config.insert_json5("mode", '"router"')
    config.insert_json5("listen/endpoints", json.dumps([ep]))
    config.insert_json5("scouting/multicast/enabled", "false")
    router = zenoh.open(config)
    yield ep
    router.close()


class FakeServices:
    """A peer playing the footstep and wbik services' parts of the protocol: liveliness token,
    an acknowledgement per command (the golden ack carrying the command's id), the RobotInfo
    queryable, and publications of golden references."""

    def __init__(self, endpoint: str) -> None:
        self.session = zenoh.open(session_config([endpoint]))
        self.commands: List[wire.Command] = []
        #: Whether to acknowledge the commands received.
        self.answer = True
        self.token = self.session.liveliness().declare_token(keys.alive(ROBOT, "footstep"))
        self.ack_pub = self.session.declare_publisher(keys.ACK.key(ROBOT))
        self.ref_pub = self.session.declare_publisher(keys.REFERENCE.key(ROBOT))
        self.sim_pub = self.session.declare_publisher(keys.SIM_STATE.key(ROBOT))
        self.cmd_sub = self.session.declare_subscriber(keys.COMMAND.key(ROBOT), self.on_command)
        self.info = self.session.declare_queryable(
            keys.ROBOT_INFO.key(ROBOT), lambda q: q.reply(q.key_expr, golden("RobotInfo"))
        )

    def on_command(self, sample: zenoh.Sample) -> None:
        command = wire.decode_command(sample.payload.to_bytes())
        self.commands.append(command)
        if not self.answer:
            return
        ack = bytearray(golden("CommandAck"))
        struct.pack_into("<Q", ack, ACK_ID_AT, command.id)
        self.ack_pub.put(bytes(ack))

    def close(self) -> None:
        self.session.close()


@pytest.fixture
def services(endpoint: str) -> Iterator[FakeServices]:
    s = FakeServices(endpoint)
    yield s
    s.close()


def test_commands_get_their_own_acknowledgement(endpoint: str, services: FakeServices) -> None:
    with Client(connect=[endpoint], user=None) as c:
        assert c.robot == ROBOT  # the only robot alive
        assert c.robots_alive() == {ROBOT}
        assert c.services_alive() == {"footstep"}
        ack = c.stride(0.9)
        assert services.commands[-1] == wire.Command(ROBOT, ack.id, wire.Stride(stride=0.9))
        assert ack.requested == wire.Stride(stride=0.9)
        assert ack.outcome == wire.Clamped(applied=0.5, reason="stride range [0, 0.5] m")
        first = ack.id
        steer = c.steer(10.0)
        assert steer.id == services.commands[-1].id != first
        assert services.commands[-1].kind == wire.Steer(phi=0.17453292519943295)
        # Someone else's acknowledgement does not answer ours.
        services.answer = False
        other = bytearray(golden("CommandAck"))
        struct.pack_into("<Q", other, ACK_ID_AT, first + 100)
        services.ack_pub.put(bytes(other))
        with pytest.raises(AckTimeoutError):
            c.stop(timeout=0.3)



def test_an_unanswered_command_is_sent_again_with_its_id(
    endpoint: str, services: FakeServices
) -> None:
    with Client(connect=[endpoint], user=None) as c, Client(connect=[endpoint], user=None) as other:
        # Every id is drawn at random (none predictable from the last), never a script's
        # (high half 0): 200 ids of two clients are all distinct.
        ids = [cl.stride(0.2).id for _ in range(100) for cl in (c, other)]
        assert len(set(ids)) == len(ids)
        assert all(i >> 32 != 0 for i in ids)
        services.answer = False
        answered_from: List[float] = []

        def answer() -> None:
            answered_from.append(time.monotonic())
            services.answer = True

        threading.Timer(0.6, answer).start()
        asked = time.monotonic()
        ack = c.request(wire.Stop(), timeout=30.0)
        copies = [cmd for cmd in services.commands if cmd.id == ack.id]
        # Unanswered for at least 0.6 s (longer when the timer runs late on a loaded machine),
        # at one copy per RESEND_PERIOD_S (0.25 s) at most: sent again, and no more often than
        # that while unanswered, plus the copy that was answered.
        unanswered = answered_from[0] - asked
        assert 2 <= len(copies) <= unanswered // RESEND_PERIOD_S + 2, (unanswered, copies)
        assert all(cmd.kind == wire.Stop() for cmd in copies)

def test_robot_info_and_liveliness(endpoint: str, services: FakeServices) -> None:
    with Client(robot=ROBOT, connect=[endpoint], user=None) as c:
        assert c.robot_info() == wire.decode_robot_info(golden("RobotInfo"))
        assert c.dt == 0.01
        c.wait_alive(["footstep"], timeout=2.0)
        with pytest.raises(ClientError, match="lateral, wbik"):
            c.wait_alive(["footstep", "wbik", "lateral"], timeout=0.3)


def test_streams_and_callbacks_deliver_in_order(endpoint: str, services: FakeServices,
                                                caplog: pytest.LogCaptureFixture) -> None:
    reference = golden("CartesianRef")
    with Client(robot=ROBOT, connect=[endpoint], user=None) as c:
        seen: List[wire.CartesianRef] = []
        done = threading.Event()

        def on_reference(r: wire.CartesianRef) -> None:
            seen.append(r)
            if len(seen) == 3:
                done.set()

        subscription = c.on_reference(on_reference)
        with c.stream("reference", timeout=0.5) as refs:
            deadline = time.monotonic() + 2.0
            while not services.ref_pub.matching_status.matching and time.monotonic() < deadline:  # type: ignore[attr-defined]
                time.sleep(0.01)
            time.sleep(0.2)  # both subscriptions known to the publisher
            with caplog.at_level(logging.WARNING, logger="hybrid_wpg"):
                services.ref_pub.put(reference)
                services.ref_pub.put(reference[:-1])  # truncated: skipped and logged
                services.ref_pub.put(golden("Tick"))  # another type: skipped and logged
                services.ref_pub.put(reference)
                services.ref_pub.put(reference)
                got = [next(refs) for _ in range(3)]
                with pytest.raises(StreamTimeoutError):
                    next(refs)
            assert done.wait(2.0)
        subscription.close()
        want = wire.decode_cartesian_ref(reference)
        assert got == [want] * 3 and seen == [want] * 3
        warnings = [r.getMessage() for r in caplog.records if r.name == "hybrid_wpg"]
        assert sum("TruncatedError" in w or "ends early" in w for w in warnings) == 2
        assert sum("where CartesianRef was expected" in w for w in warnings) == 2


def test_sim_states_reach_their_callback_and_stream(endpoint: str, services: FakeServices) -> None:
    # The Python simulator's payload: encoded here, decoded by the client.
    state = wire.decode_sim_state(golden("SimState"))
    with Client(robot=ROBOT, connect=[endpoint], user=None) as c:
        seen: List[wire.SimState] = []
        done = threading.Event()

        def on_sim_state(s: wire.SimState) -> None:
            seen.append(s)
            done.set()

        subscription = c.on_sim_state(on_sim_state)
        with c.stream("sim_state", timeout=2.0) as states:
            deadline = time.monotonic() + 2.0
            while not services.sim_pub.matching_status.matching and time.monotonic() < deadline:  # type: ignore[attr-defined]
                time.sleep(0.01)
            time.sleep(0.2)  # both subscriptions known to the publisher
            services.sim_pub.put(wire.encode_sim_state(state))
            assert next(states) == state
            assert done.wait(2.0)
        subscription.close()
        assert seen == [state]


def test_every_published_topic_is_a_stream() -> None:
    # Every data topic of keys.py but the queryable robot description, with its message type.
    streams = {(key_of("r"), cls.__name__) for key_of, cls in STREAMS.values()}
    for topic in keys.ALL_TOPICS:
        if topic is not keys.ROBOT_INFO:
            assert (topic.key("r"), topic.message) in streams, topic
    assert (keys.status_all("r"), "ServiceStatus") in streams


def test_a_command_nobody_listens_to_is_an_error(endpoint: str) -> None:
    with Client(robot="nobody", connect=[endpoint], user=None) as c:
        with pytest.raises(ClientError, match="nobody subscribes to wpg/nobody/footstep/cmd"):
            c.start()
        with pytest.raises(ClientError, match="no footstep service is alive"):
            Client(connect=[endpoint], user=None)
