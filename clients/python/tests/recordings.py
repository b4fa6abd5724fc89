"""What the MCAP and live-view tests share: the packages that read recordings and speak to
the live view (or the skip that names them), the scene's constants for humanoid28, and the JSON channels' check."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Dict, List, Tuple

import pytest

try:
    from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
    from jsonschema import Draft202012Validator
    from mcap.reader import make_reader
    from websockets.sync.client import connect
except ImportError as e:  # pragma: no cover - the test command installs them
    if os.environ.get("WPG_REQUIRE_LIVE"):
        raise
    pytest.skip(f"the viz test packages are missing: {e} (pip install './clients/python[test]')",
                allow_module_level=True)

__all__ = ["FrameTransforms", "SceneUpdate", "make_reader", "connect", "LOG_TIME_BASE_NS", "LINKS",
           "VISUALS", "read_all", "check_channels"]

#: Generator time 0 in a recording: 2000-01-01T00:00:00Z [ns since the UNIX epoch].
LOG_TIME_BASE_NS = 946_684_800_000_000_000
#: <link> elements of models/humanoid28/humanoid28.urdf.
LINKS = 33
#: <visual> elements of models/humanoid28/humanoid28.urdf (all primitives).
VISUALS = 39
PROTOBUF = {"foxglove.FrameTransforms": FrameTransforms, "foxglove.SceneUpdate": SceneUpdate}


def read_all(path: Path) -> List[Tuple[Any, Any, Any]]:
    """(schema, channel, message) of every message of recording `path`."""
    with open(path, "rb") as f:
        return list(make_reader(f).iter_messages())


def check_channels(path: Path) -> Dict[str, int]:
    """Every channel of recording `path` has a schema and every message decodes by it: the
    protobuf ones with the Foxglove schemas, the JSON ones validated against their JSON schema
    (draft 2020-12, as the recorder writes them). Returns the message count per topic."""
    validators: Dict[int, Draft202012Validator] = {}
    counts: Dict[str, int] = {}
    for schema, channel, message in read_all(path):
        assert schema is not None and schema.data, channel.topic
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
        if channel.message_encoding == "protobuf":
            assert schema.encoding == "protobuf"
            assert PROTOBUF[schema.name].FromString(message.data).ListFields(), channel.topic
        else:
            assert (channel.message_encoding, schema.encoding) == ("json", "jsonschema")
            if channel.id not in validators:
                validators[channel.id] = Draft202012Validator(json.loads(schema.data))
            errors = list(validators[channel.id].iter_errors(json.loads(message.data)))
            assert not errors, f"{channel.topic}: {errors[0].message} at {errors[0].json_path}"
        assert message.log_time >= LOG_TIME_BASE_NS
    return counts
