"""hybrid_wpg.keys against the Rust source of truth, common/src/keys.rs, parsed."""

from __future__ import annotations

import re
from typing import Dict

import pytest

from conftest import REPO
from hybrid_wpg import keys, wire

KEYS_RS = (REPO / "common" / "src" / "keys.rs").read_text()


def search(pattern: str) -> "re.Match[str]":
    """The first match of ``pattern`` in keys.rs, which must have one."""
    m = re.search(pattern, KEYS_RS)
    assert m is not None, f"keys.rs has no match for {pattern}"
    return m


ROOT = search(r'pub const ROOT: &str = "(\w+)";').group(1)


def rust_service_names() -> Dict[str, str]:
    """`Service::Footstep => "footstep"` arms of `Service::name`."""
    return dict(re.findall(r'Service::(\w+) => "(\w+)"', KEYS_RS))


def rust_topics() -> Dict[str, keys.Topic]:
    names = rust_service_names()
    found = re.findall(
        r'pub const (\w+): Topic\s*=\s*Topic \{ service: Service::(\w+), name: "(\w+)", message: "(\w+)" \};',
        KEYS_RS,
    )
    return {const: keys.Topic(names[service], name, message) for const, service, name, message in found}


def expand(template: str, robot: str, service: str) -> str:
    """A Rust `format!` key template with its placeholders filled in."""
    return template.replace("{ROOT}", ROOT).replace("{robot}", robot).replace("{service}", service)


def test_root_and_services() -> None:
    assert ROOT == keys.ROOT
    names = rust_service_names()
    assert tuple(names.values()) == keys.SERVICES
    pipeline = search(r"pub const PIPELINE: \[Service; 4\] =\s*\[([^\]]*)\]").group(1)
    assert tuple(names[s] for s in re.findall(r"Service::(\w+)", pipeline)) == keys.PIPELINE


def test_every_topic_constant() -> None:
    topics = rust_topics()
    consts = re.findall(r"pub const (\w+): Topic\b", KEYS_RS)
    assert sorted(topics) == sorted(consts), "a Topic constant of keys.rs the pattern missed"
    assert len(topics) == 10
    for const, topic in topics.items():
        assert getattr(keys, const) == topic, const
        assert hasattr(wire, topic.message), topic.message
    all_topics = search(r"pub const ALL_TOPICS: \[Topic; \d+\] =\s*\[([^\]]*)\]").group(1)
    assert tuple(topics[c] for c in re.findall(r"\w+", all_topics)) == keys.ALL_TOPICS


def test_topic_key_layout() -> None:
    template = search(r'format!\("(\{ROOT\}/\{robot\}/\{\}/\{\})", self.service, self.name\)').group(1)
    for topic in keys.ALL_TOPICS:
        want = expand(template, "coman", "{}").replace("{}", topic.service, 1).replace("{}", topic.name, 1)
        assert topic.key("coman") == want


def test_every_key_function() -> None:
    functions = re.findall(r'pub fn (\w+)\(robot: &str(, service: Service)?\) -> String \{\s*format!\("([^"]+)"\)', KEYS_RS)
    assert {name for name, _, _ in functions} == {"status", "status_all", "alive", "alive_all",
                                                  "lease_all"}
    for name, has_service, template in functions:
        f = getattr(keys, name)
        for robot in ("humanoid28", "*"):
            if has_service:
                for service in keys.SERVICES:
                    assert f(robot, service) == expand(template, robot, service), name
            else:
                assert f(robot) == expand(template, robot, ""), name


def test_lease_key() -> None:
    template = search(r'pub fn lease\(robot: &str, holder: &str\) -> String \{\s*format!\("([^"]+)"\)').group(1)
    assert keys.lease("coman", "abc") == template.replace("{ROOT}", keys.ROOT).replace(
        "{robot}", "coman").replace("{holder}", "abc")


def test_alive_keys_name_their_service() -> None:
    # The cases of keys.rs's own test.
    assert keys.service_of_alive_key("wpg/coman/alive/sync") == "sync"
    assert keys.service_of_alive_key("wpg/coman/alive/sync/x") is None
    assert keys.service_of_alive_key("wpg/coman/alive/bogus") is None
    assert keys.service_of_alive_key(keys.alive("coman", "sim")) == "sim"
    assert keys.robot_of_key(keys.alive("coman", "wbik")) == "coman"


@pytest.mark.parametrize("bad", ["", "a/b", "a*", "$x", "a b", "x" * 65, "é", "a\n"])
def test_bad_robot_names_are_refused(bad: str) -> None:
    with pytest.raises(keys.BadRobotName):
        keys.check_robot(bad)


def test_good_robot_names_pass() -> None:
    for good in ("humanoid28", "strider31", "A-b_9", "x" * 64):
        assert keys.check_robot(good) == good
