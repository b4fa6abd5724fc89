"""The Python codec against the Rust golden vectors (common/tests/golden/), and its refusals."""

from __future__ import annotations

import json
import math
import re
import struct
from dataclasses import fields, replace
from typing import Any, Dict, List, Optional, Tuple

import pytest

from conftest import GOLDEN, REPO
from hybrid_wpg import keys, wire
from hybrid_wpg.wire import (
    BadTagError,
    Command,
    CommandKind,
    FeetDistance,
    FootContact,
    Header,
    InvalidUtf8Error,
    Pose,
    SchemaVersionError,
    SimState,
    Start,
    Steer,
    Stop,
    Stride,
    Tick,
    TooShortError,
    TrailingBytesError,
    TruncatedError,
    UnknownTypeError,
    WrongTypeError,
    ZmpSegment,
)

MESSAGE_NAMES = sorted(cls.__name__ for cls in wire.MESSAGE_TYPES.values())


def golden(name: str) -> bytes:
    return (GOLDEN / f"{name}.bin").read_bytes()


def assert_same_json(got: Any, want: Any, path: str = "$") -> None:
    """Equal values of equal JSON types (int is not float), objects with keys in the same
    order, floats bit for bit."""
    assert type(got) is type(want), f"{path}: {type(got).__name__} {got!r} vs {type(want).__name__} {want!r}"
    if isinstance(want, dict):
        assert list(got) == list(want), f"{path}: keys {list(got)} vs {list(want)}"
        for k in want:
            assert_same_json(got[k], want[k], f"{path}.{k}")
    elif isinstance(want, list):
        assert len(got) == len(want), f"{path}: {len(got)} items vs {len(want)}"
        for i, (g, w) in enumerate(zip(got, want)):
            assert_same_json(g, w, f"{path}[{i}]")
    elif isinstance(want, float):
        assert struct.pack("<d", got) == struct.pack("<d", want), f"{path}: {got!r} vs {want!r}"
    else:
        assert got == want, f"{path}: {got!r} vs {want!r}"


def test_there_is_a_golden_vector_of_every_message_type() -> None:
    on_disk = sorted(p.stem for p in GOLDEN.glob("*.json"))
    assert on_disk == MESSAGE_NAMES


@pytest.mark.parametrize("name", MESSAGE_NAMES)
def test_golden_vector_decodes_to_its_json(name: str) -> None:
    data = golden(name)
    cls = next(c for c in wire.MESSAGE_TYPES.values() if c.__name__ == name)
    msg = wire.decode(data, cls)
    assert type(msg) is cls
    want = json.loads((GOLDEN / f"{name}.json").read_text())
    assert_same_json(wire.to_json(msg), want)
    assert wire.decode_any(data) == msg
    per_type = getattr(wire, "decode_" + "".join("_" + c.lower() if c.isupper() else c for c in name).lstrip("_"))
    assert per_type(data) == msg


#: 10° in radians as Rust's f64::to_radians gives it (common/tests/golden.rs).
STEER_PHI = 0.17453292519943295
GOLDEN_COMMANDS: Dict[str, CommandKind] = {
    "start": Start(),
    "stop": Stop(),
    "steer": Steer(phi=STEER_PHI),
    "stride": Stride(stride=0.23),
    "feet_distance": FeetDistance(distance=0.25),
}


def test_every_command_kind_has_a_golden_vector() -> None:
    on_disk = sorted(p.stem[len("Command_"):] for p in GOLDEN.glob("Command_*.bin"))
    assert on_disk == sorted(GOLDEN_COMMANDS)
    assert len(GOLDEN_COMMANDS) == len(wire._COMMAND_KIND_VARIANTS)


@pytest.mark.parametrize("kind", sorted(GOLDEN_COMMANDS))
def test_python_encodes_commands_as_rust_does(kind: str) -> None:
    command = Command(robot="humanoid28", id=1000, kind=GOLDEN_COMMANDS[kind])
    data = golden(f"Command_{kind}")
    assert wire.encode_command(command) == data
    assert wire.decode_command(data) == command


def test_steer_golden_vector_is_ten_degrees() -> None:
    # What `Client.steer(10)` sends: math.radians is Rust's f64::to_radians bit for bit.
    assert math.radians(10.0) == STEER_PHI


def test_python_encodes_the_command_tick_sim_state_and_status_golden_vectors() -> None:
    assert wire.encode_command(wire.decode_command(golden("Command"))) == golden("Command")
    assert wire.encode_tick(wire.decode_tick(golden("Tick"))) == golden("Tick")
    assert wire.encode_sim_state(wire.decode_sim_state(golden("SimState"))) == golden("SimState")
    status = golden("ServiceStatus")
    assert wire.encode_service_status(wire.decode_service_status(status)) == status


def test_service_status_encoder_refuses_a_negative_counter() -> None:
    s = wire.decode_service_status(golden("ServiceStatus"))
    with pytest.raises(ValueError, match="lost"):
        wire.encode_service_status(replace(s, lost=-1))


def sim_state() -> SimState:
    """The value of common/tests/golden.rs's SimState, written out in Python: left foot loaded
    (its CoP known), right foot unloaded (``cop`` None), fallen."""

    def foot(y: float, fz: float, cop: Optional[Tuple[float, float]]) -> FootContact:
        return FootContact(sole=Pose((1.3, y, 0.0005), (0.0, 0.001, -0.2, 0.9797954)),
                           force=(3.5, -12.0, fz), torque=(1.5, -2.25, 0.75), cop=cop)

    return SimState(
        header=Header.new("humanoid28", 50, 0.01, 1_765_000_000_123_456_789),
        base=Pose((1.21, -0.23, 0.948), (0.002, 0.011, -0.2, 0.9797)),
        base_twist=(0.33, -0.06, 0.01, 0.05, -0.02, -0.4),
        q=(0.1, -0.351, 0.702),
        q_vel=(0.0, 1.49, -2.01),
        torque=(12.5, -80.25, 150.0),
        com=(1.201, -0.241, 0.884),
        com_vel=(0.34, -0.07, 0.002),
        feet=(foot(-0.15, 640.0, (1.31, -0.152)), foot(-0.33, 2.0, None)),
        cop=(1.31, -0.152),
        fall="base tilted 46.0 deg (limit 45 deg)",
    )


def test_python_builds_and_encodes_the_golden_sim_state() -> None:
    # What the Python simulator publishes, from its own values rather than a decoded payload.
    state = sim_state()
    assert wire.encode_sim_state(state) == golden("SimState")
    assert wire.decode_sim_state(golden("SimState")) == state
    # Upright and unloaded: both options None (tag 0, nothing after it).
    upright = replace(state, cop=None, fall=None)
    data = wire.encode_sim_state(upright)
    assert len(data) == len(golden("SimState")) - 16 - (8 + len(state.fall or ""))
    assert data[-2:] == b"\x00\x00"
    assert wire.decode_sim_state(data) == upright


def test_sim_state_encoder_takes_numpy_arrays() -> None:
    np = pytest.importorskip("numpy")
    state = sim_state()
    arrays = replace(state, base_twist=np.array(state.base_twist), q=np.array(state.q),
                     torque=np.asarray(state.torque), com=np.array(state.com),
                     cop=np.array(state.cop))
    assert wire.encode_sim_state(arrays) == golden("SimState")  # type: ignore[arg-type]


def test_sim_state_encoder_refuses_arrays_of_the_wrong_length() -> None:
    state = sim_state()
    with pytest.raises(ValueError, match="base_twist has 5 values"):
        wire.encode_sim_state(replace(state, base_twist=state.base_twist[:5]))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="feet has 1 contacts"):
        wire.encode_sim_state(replace(state, feet=state.feet[:1]))  # type: ignore[arg-type]
    bad_foot = replace(state.feet[1], cop=(1.0, 2.0, 3.0))
    with pytest.raises(ValueError, match=r"feet\[1\]\.cop has 3 values"):
        wire.encode_sim_state(replace(state, feet=(state.feet[0], bad_foot)))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="header.tick"):
        wire.encode_sim_state(replace(state, header=replace(state.header, tick=-1)))


# -- the 2-D piecewise-linear ZMP reference (ZmpSegment::sample/skip/hold of msgs.rs) ---------


def test_zmp_segment_samples_end_on_its_end() -> None:
    seg = ZmpSegment(start=(1.0, -0.05), end=(1.1, 0.10315), ticks=8)
    # Sample j is start + (end - start)(j + 1)/ticks, computed in that order as Rust does.
    for j in range(seg.ticks):
        s = (j + 1) / 8
        assert seg.sample(j) == (1.0 + (1.1 - 1.0) * s, -0.05 + (0.10315 - -0.05) * s)
    assert seg.sample(7) == seg.end
    with pytest.raises(IndexError):
        seg.sample(8)
    hold = ZmpSegment.hold((0.2, -0.1), 5)
    assert [hold.sample(j) for j in range(5)] == [(0.2, -0.1)] * 5


def test_zmp_segment_skip_keeps_the_remaining_samples() -> None:
    seg = ZmpSegment(start=(0.0, 0.0), end=(1.0, -2.0), ticks=4)
    rest = seg.skip(1)
    assert (rest.start, rest.end, rest.ticks) == ((0.25, -0.5), (1.0, -2.0), 3)
    assert [rest.sample(j) for j in range(3)] == [seg.sample(j) for j in range(1, 4)]
    assert seg.skip(0) == seg
    with pytest.raises(ValueError):
        seg.skip(4)


def test_golden_preview_window_samples() -> None:
    window = wire.decode_lateral_input(golden("LateralInput")).window
    samples = window.samples()
    assert len(samples) == window.horizon == sum(s.ticks for s in window.segments) == 69
    first, second = window.segments
    assert samples[:8] == tuple(first.sample(j) for j in range(8))
    assert samples[7] == first.end == second.start
    assert samples[-1] == second.end == (1.24, 0.10315)
    plan = wire.decode_gait_state(golden("GaitState")).zmp_plan
    assert window.segments == plan.segments
    # The predicted whole-body ZMP error: pieces summing to the horizon too (golden.rs builds
    # the plan and the window from the same pieces, segs() and comp()).
    assert window.compensation == plan.compensation
    assert sum(s.ticks for s in window.compensation) == window.horizon
    assert [s.ticks for s in window.compensation] == [8, 4, 57]
    assert window.compensation[1].end == window.compensation[2].start == (0.061, -0.004)


def test_golden_reference_com_is_the_pattern_plus_the_compensation() -> None:
    # CartesianRef.com = cart_table.com + compensation.com (wpg_lateral::compose), at com_z.
    r = wire.decode_cartesian_ref(golden("CartesianRef"))
    assert r.cart_table.com == (1.2, -0.24)
    assert r.compensation.com == (0.004, -0.001)
    assert r.com == (r.cart_table.com[0] + r.compensation.com[0],
                     r.cart_table.com[1] + r.compensation.com[1], r.sagittal.com_z)
    assert r.compensation.zmp_ref == (-0.052, 0.004)
    assert r.sagittal.waist_yaw_rate == -0.6


def test_header_new_computes_t_from_the_tick() -> None:
    tick = wire.decode_tick(golden("Tick"))
    h = tick.header
    assert Header.new(h.robot, h.tick, 0.01, h.origin_ns) == h
    assert wire.encode_tick(Tick(header=Header.new(h.robot, h.tick, 0.01, h.origin_ns))) == golden("Tick")


def test_the_documented_example_layout() -> None:
    # common/wire.md: Command { robot: "r", id: 7, kind: Steer { phi: -0.5 } }
    want = bytes.fromhex("03000200" "0100000000000000" "72" "0700000000000000" "02000000" "000000000000e0bf")
    assert wire.encode_command(Command(robot="r", id=7, kind=Steer(phi=-0.5))) == want


def test_encoder_refuses_values_outside_their_range() -> None:
    with pytest.raises(ValueError, match="id"):
        wire.encode_command(Command(robot="r", id=-1, kind=Start()))
    with pytest.raises(ValueError, match="id"):
        wire.encode_command(Command(robot="r", id=1 << 64, kind=Start()))
    with pytest.raises(TypeError):
        wire.encode_command(Command(robot="r", id=1, kind="Start"))  # type: ignore[arg-type]


def test_encoding_names_type_and_version() -> None:
    assert wire.encoding(wire.GaitState) == "application/octet-stream;wpg.GaitState.v3"
    assert wire.encoding(wire.SimState) == "application/octet-stream;wpg.SimState.v3"
    assert wire.SCHEMA_VERSION == 3
    assert {c.TYPE_ID: c.__name__ for c in wire.MESSAGE_TYPES.values()} == {
        1: "Tick", 2: "Command", 3: "CommandAck", 4: "GaitState", 5: "LateralInput",
        6: "CartesianRef", 7: "JointState", 8: "RobotInfo", 9: "ServiceStatus", 10: "Snapshot",
        11: "SimState",
    }


def rust_const(source: str, name: str) -> str:
    m = re.search(rf"pub const {name}: \w+ = ([^;]+);", source)
    assert m is not None, f"no const {name}"
    return m.group(1).strip()


def test_schema_version_and_type_ids_match_the_rust_codec() -> None:
    wire_rs = (REPO / "common" / "src" / "wire.rs").read_text()
    assert int(rust_const(wire_rs, "SCHEMA_VERSION")) == wire.SCHEMA_VERSION
    assert rust_const(wire_rs, "MAX_PAYLOAD") == "1 << 22" and wire.MAX_PAYLOAD == 1 << 22
    table = re.search(r"messages! \{([^}]*)\}", wire_rs)
    assert table is not None
    ids = {int(i): n for n, i in re.findall(r"(\w+) = (\d+)", table.group(1))}
    assert ids == {c.TYPE_ID: c.__name__ for c in wire.MESSAGE_TYPES.values()}


def test_wire_md_lists_every_message_type_with_its_key() -> None:
    """common/wire.md's table of message types against wire.py and keys.py (which
    test_keys checks against keys.rs)."""
    doc = (REPO / "common" / "wire.md").read_text()
    rows = re.findall(r"^\| (\d+) \| `(\w+)` \| `([^`]+)`", doc, re.MULTILINE)
    assert {int(i): n for i, n, _ in rows} == {c.TYPE_ID: c.__name__ for c in wire.MESSAGE_TYPES.values()}
    documented = {n: k for _, n, k in rows}
    for topic in keys.ALL_TOPICS:
        assert documented[topic.message] == topic.key("{r}"), topic
    assert documented["ServiceStatus"] == keys.status("{r}", "{service}")
    assert f"currently {wire.SCHEMA_VERSION})" in doc
    assert f"wpg.GaitState.v{wire.SCHEMA_VERSION}`" in doc


def test_the_documented_offsets_of_schemas_2_and_3() -> None:
    # common/wire.md, "Shared pieces" and "Messages": payload offset = 4 + body offset; the
    # golden robot "humanoid28" gives H = 42, their support is Single (d = 4), k = 2 ZMP
    # pieces, c = 3 compensation pieces and f = 2 footholds, J = 3.
    P, H, d, k, c, f, J = wire.PREFIX_LEN, 32 + len("humanoid28"), 4, 2, 3, 2, 3

    def at(name: str, fmt: str, offset: int) -> Any:
        return struct.unpack_from(fmt, golden(name), P + offset)[0]

    gait = wire.decode_gait_state(golden("GaitState"))
    assert len(golden("GaitState")) == P + H + 244 + d + 36 * (k + c + f)
    assert at("GaitState", "<d", H + 60 + d) == gait.sagittal.waist_yaw
    assert at("GaitState", "<d", H + 68 + d) == gait.sagittal.waist_yaw_rate
    assert at("GaitState", "<d", H + 204 + d) == gait.sagittal.feet_distance_cmd
    assert at("GaitState", "<Q", H + 212 + d) == k
    assert at("GaitState", "<I", H + 212 + d + 8 + 32) == gait.zmp_plan.segments[0].ticks
    assert at("GaitState", "<Q", H + 220 + d + 36 * k) == c
    assert at("GaitState", "<d", H + 228 + d + 36 * k + 36 + 16) == gait.zmp_plan.compensation[1].end[0]
    assert at("GaitState", "<Q", H + 228 + d + 36 * (k + c)) == f
    assert at("GaitState", "<I", H + 236 + d + 36 * (k + c) + 36) == 1  # footholds[1].side: Right
    assert at("GaitState", "<d", H + 236 + d + 36 * (k + c) + 36 + 4 + 24) == gait.zmp_plan.footholds[1].pose.yaw
    assert at("GaitState", "<Q", H + 236 + d + 36 * (k + c + f)) == gait.plan_version
    assert len(golden("LateralInput")) == P + H + 248 + d + 36 * (k + c)
    assert at("LateralInput", "<Q", H + 220 + d + 8 + 36 * k) == c
    assert at("LateralInput", "<I", H + 220 + d + 16 + 36 * (k + c)) == 69  # horizon
    ref = wire.decode_cartesian_ref(golden("CartesianRef"))
    assert len(golden("CartesianRef")) == P + H + 668 + d
    assert at("CartesianRef", "<d", H + 220 + d + 64 + 8) == ref.cart_table.zmp_ref[1]
    assert at("CartesianRef", "<d", H + 348 + d) == ref.compensation.com[0]
    assert at("CartesianRef", "<d", H + 476 + d) == ref.com[0]
    assert at("CartesianRef", "<d", H + 636 + d + 16) == ref.waist_orientation[2]
    sim = wire.decode_sim_state(golden("SimState"))
    feet = H + 176 + 24 * J
    assert at("SimState", "<Q", H + 104) == J
    assert at("SimState", "<d", H + 128 + 24 * J) == sim.com[0]
    assert (at("SimState", "<B", feet + 104), at("SimState", "<B", feet + 121 + 104)) == (1, 0)
    assert at("SimState", "<B", feet + 121 + 105) == 1  # cop Some
    assert at("SimState", "<Q", feet + 226 + 17 + 1) == len(sim.fall or "") == 35
    assert len(golden("SimState")) == P + 577


#: The golden vectors' variable parts (common/wire.md, "Shared pieces"): H the Header's size
#: (robot "humanoid28"), d the Single support's side tag, k ZMP pieces, c compensation pieces,
#: f footholds.
GOLDEN_SIZES = {"H": 32 + len("humanoid28"), "d": 4, "k": 2, "c": 3, "f": 2}


def md_size(expr: str) -> int:
    """A wire.md offset or size such as ``H + 16 + 36k + 36c``, with the golden values."""
    total = 0
    for term in expr.split("+"):
        m = re.fullmatch(r"\s*(\d*)([Hdkcf]?)\s*", term)
        assert m is not None and term.strip(), f"cannot read {expr!r}"
        count, name = m.groups()
        total += (int(count) if count else 1) * (GOLDEN_SIZES[name] if name else 1)
    return total


def md_table(doc: str, title: str) -> Tuple[str, List[Tuple[int, int, str, List[str]]]]:
    """wire.md's table under ``**title** (...)`` (and the paragraph that may follow): the
    heading's parenthesis, then (offset, size, field name, other cells) per row."""
    m = re.search(rf"^\*\*{title}\*\* \(([^)]*)\).*\n(?:[^\n|*].*\n)*\n((?:\|.*\n)+)", doc,
                  re.MULTILINE)
    assert m is not None, f"wire.md has no table of {title}"
    rows = []
    for line in m.group(2).splitlines()[2:]:
        cells = [cell.strip() for cell in line.strip("|").split("|")]
        field = re.match(r"\w+", cells[2])
        assert field is not None, line
        rows.append((md_size(cells[0]), md_size(cells[1]), field.group(0), cells[3:]))
    return m.group(1), rows


def field_names(cls: type) -> List[str]:
    return [f.name for f in fields(cls)]


#: How wire.md's table of each struct is checked: its type, the golden vector that holds one,
#: and the body offset of that struct (or struct field) in it.
MD_STRUCTS = [
    (wire.SagittalState, "GaitState", lambda m: m.sagittal, "H"),
    (wire.ZmpPlan, "GaitState", lambda m: m.zmp_plan, "H + 212 + d"),
    (wire.PreviewWindow, "LateralInput", lambda m: m.window, "H + 220 + d"),
    (wire.CartTableState, "CartesianRef", lambda m: m.cart_table, "H + 220 + d"),
    (wire.CartTableState, "CartesianRef", lambda m: m.compensation, "H + 348 + d"),
    (wire.GaitState, "GaitState", lambda m: m, "0"),
    (wire.LateralInput, "LateralInput", lambda m: m, "0"),
    (wire.CartesianRef, "CartesianRef", lambda m: m, "0"),
]


@pytest.mark.parametrize("cls, name, part, at", MD_STRUCTS,
                         ids=[f"{c.__name__}@{n}:{a}" for c, n, _, a in MD_STRUCTS])
def test_wire_md_tables_against_the_golden_vectors(cls: type, name: str, part: Any, at: str) -> None:
    """Each changed table of common/wire.md, read as written: its fields are the dataclass's in
    order, each row starts where the previous one ends, the sizes add up to the heading's (and,
    for a message, to its golden vector), and the bytes at each documented offset of a golden
    vector are the decoded field (scalars, [f64; 2] and Vec counts)."""
    doc = (REPO / "common" / "wire.md").read_text()
    heading, rows = md_table(doc, cls.__name__)
    assert [f for _, _, f, _ in rows] == field_names(cls)
    offset = 0
    for start, size, f, _ in rows:
        assert start == offset, f"{cls.__name__}.{f} at {start}, the previous field ends at {offset}"
        offset += size
    assert md_size(heading.split(" bytes")[0]) == offset
    data = golden(name)
    base = wire.PREFIX_LEN + md_size(at)
    if cls.__name__ == name:
        assert len(data) == base + offset
        m = re.search(rf"`{name}\.bin`: 4 \+ (\d+)", heading)
        assert m is not None and int(m.group(1)) == offset
    value = part(wire.decode(data, getattr(wire, name)))
    checked = 0
    for start, size, f, cells in rows:
        want = getattr(value, f)
        if isinstance(want, float):
            got: Any = struct.unpack_from("<d", data, base + start)[0]
        elif isinstance(want, int) and not isinstance(want, bool):
            got = struct.unpack_from({4: "<I", 8: "<Q"}[size], data, base + start)[0]
        elif isinstance(want, tuple) and size == 16 and all(isinstance(v, float) for v in want):
            got = struct.unpack_from("<2d", data, base + start)
        elif isinstance(want, tuple) and cells[:1] == ["Vec<ZmpSegment>"]:
            got, want = struct.unpack_from("<Q", data, base + start)[0], len(want)
            assert size == 8 + 36 * got
        else:
            continue
        assert got == want, f"{cls.__name__}.{f} at {start}"
        checked += 1
    assert checked >= 1


# -- refusals ---------------------------------------------------------------------------------


@pytest.mark.parametrize("name", MESSAGE_NAMES)
def test_every_truncation_is_refused(name: str) -> None:
    data = golden(name)
    cls = type(wire.decode_any(data))
    for n in range(len(data)):
        if n < wire.PREFIX_LEN:
            with pytest.raises(TooShortError) as short:
                wire.decode(data[:n], cls)
            assert short.value.length == n
        else:
            with pytest.raises(TruncatedError) as truncated:
                wire.decode(data[:n], cls)
            assert truncated.value.type_name == name
            assert truncated.value.available < truncated.value.needed
        with pytest.raises(TooShortError if n < wire.PREFIX_LEN else TruncatedError):
            wire.decode_any(data[:n])


@pytest.mark.parametrize("name", MESSAGE_NAMES)
def test_a_trailing_byte_is_refused(name: str) -> None:
    data = golden(name) + b"\x00"
    with pytest.raises(TrailingBytesError) as e:
        wire.decode_any(data)
    assert (e.value.type_name, e.value.extra) == (name, 1)


@pytest.mark.parametrize("name", MESSAGE_NAMES)
def test_another_schema_version_is_refused(name: str) -> None:
    data = golden(name)
    for version in (0, 1, 2, 4, 0x0300, 0xFFFF):  # 2: the schema before this one
        bad = struct.pack("<H", version) + data[2:]
        with pytest.raises(SchemaVersionError) as e:
            wire.decode_any(bad)
        assert e.value.found == version


@pytest.mark.parametrize("name", MESSAGE_NAMES)
def test_another_type_id_is_refused(name: str) -> None:
    data = golden(name)
    cls = type(wire.decode_any(data))
    for other in list(wire.MESSAGE_TYPES) + [0, 12, 0xFFFF]:
        if other == cls.TYPE_ID:
            continue
        bad = data[:2] + struct.pack("<H", other) + data[4:]
        with pytest.raises(WrongTypeError) as e:
            wire.decode(bad, cls)
        assert (e.value.expected, e.value.found) == (name, other)
    for unknown in (0, 12, 0xFFFF):
        with pytest.raises(UnknownTypeError) as u:
            wire.decode_any(data[:2] + struct.pack("<H", unknown) + data[4:])
        assert u.value.type_id == unknown


def patched(data: bytes, offset: int, fmt: str, value: int) -> bytes:
    out = bytearray(data)
    struct.pack_into(fmt, out, offset, value)
    return bytes(out)


# Offsets in Command.bin: prefix 4, robot length 8 + "humanoid28" 10, id 8, kind tag u32.
ROBOT_AT = 4 + 8
KIND_TAG_AT = ROBOT_AT + 10 + 8


def test_invalid_utf8_is_refused() -> None:
    data = bytearray(golden("Command"))
    data[ROBOT_AT + 3] = 0xFF
    with pytest.raises(InvalidUtf8Error) as e:
        wire.decode_command(bytes(data))
    assert e.value.offset == 4


def test_bad_enum_tags_are_refused() -> None:
    command = golden("Command")
    with pytest.raises(BadTagError) as e:
        wire.decode_command(patched(command, KIND_TAG_AT, "<I", 5))
    assert (e.value.enum_name, e.value.tag, e.value.offset) == ("CommandKind", 5, KIND_TAG_AT)

    # CommandAck: header (4 + 8 + 10 + 8 + 8 + 8), id 8, then the Option tag of `requested`.
    ack = golden("CommandAck")
    option_at = 4 + 8 + 10 + 8 + 8 + 8 + 8
    with pytest.raises(BadTagError) as e:
        wire.decode_command_ack(patched(ack, option_at, "<B", 2))
    assert (e.value.enum_name, e.value.tag) == ("Option", 2)
    outcome_at = option_at + 1 + 4 + 8  # Some, Stride tag, stride
    with pytest.raises(BadTagError) as e:
        wire.decode_command_ack(patched(ack, outcome_at, "<I", 3))
    assert e.value.enum_name == "AckOutcome"

    # GaitState: header, then SagittalState: state tag, step, support tag, side tag.
    gait = golden("GaitState")
    state_at = 4 + 8 + 10 + 8 + 8 + 8
    for offset, enum_name, tag in [(state_at, "WalkState", 5), (state_at + 8, "Support", 2),
                                   (state_at + 12, "Side", 2)]:
        with pytest.raises(BadTagError) as e:
            wire.decode_gait_state(patched(gait, offset, "<I", tag))
        assert (e.value.enum_name, e.value.tag) == (enum_name, tag)


def test_an_absurd_length_is_refused_without_allocating() -> None:
    data = patched(golden("Command"), 4, "<Q", (1 << 64) - 1)
    with pytest.raises(TruncatedError) as e:
        wire.decode_command(data)
    assert e.value.needed == (1 << 64) - 1
    joints = golden("JointState")
    q_len_at = 4 + 8 + 10 + 8 + 8 + 8 + 7 * 8
    assert struct.unpack_from("<Q", joints, q_len_at)[0] == 4
    with pytest.raises(TruncatedError):
        wire.decode_joint_state(patched(joints, q_len_at, "<Q", 1 << 60))


def test_bodies_over_max_payload_are_refused() -> None:
    # Same boundary as the Rust test `bodies_over_max_payload_are_refused`. Command body:
    # robot (8 + n) + id 8 + kind tag 4 + phi 8.
    def with_body(size: int) -> Command:
        return Command(robot="r" * (size - 28), id=1, kind=Steer(phi=0.1))

    fits = wire.encode_command(with_body(wire.MAX_PAYLOAD))
    assert len(fits) - wire.PREFIX_LEN == wire.MAX_PAYLOAD
    assert wire.decode_command(fits) == with_body(wire.MAX_PAYLOAD)
    with pytest.raises(wire.PayloadTooLargeError) as e:
        wire.decode_command(wire.encode_command(with_body(wire.MAX_PAYLOAD + 1)))
    assert e.value.size == wire.MAX_PAYLOAD + 1


def test_json_view_writes_nan_as_null() -> None:
    status = wire.decode_service_status(golden("ServiceStatus"))
    unmeasured = replace(status, latency_p50_us=math.nan, degraded=None)
    view = wire.to_json(unmeasured)
    assert (view["latency_p50_us"], view["latency_p99_us"], view["degraded"]) == (None, 480.0, None)


def test_every_error_is_a_wire_error_and_a_value_error() -> None:
    errors: List[Exception] = []
    for bad in (b"", b"\x01\x00\x01\x00", b"\x03\x00\x63\x00", golden("Tick") + b"\x01"):
        try:
            wire.decode_any(bad)
        except wire.WireError as e:
            errors.append(e)
    assert len(errors) == 4 and all(isinstance(e, ValueError) for e in errors)
    assert [type(e) for e in errors] == [TooShortError, SchemaVersionError, UnknownTypeError,
                                         TrailingBytesError]
    assert "shorter than the 4-byte prefix" in str(errors[0])
