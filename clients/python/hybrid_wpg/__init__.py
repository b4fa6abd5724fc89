"""Python client of hybrid-wpg, the walking pattern generator for humanoid robots whose
services talk over Zenoh.

- :mod:`hybrid_wpg.wire`: the messages and their byte layout (no third-party dependency);
- :mod:`hybrid_wpg.keys`: the key expressions;
- :mod:`hybrid_wpg.client`: :class:`Client`, a Zenoh session talking to one robot;
- :mod:`hybrid_wpg.gait`, :mod:`hybrid_wpg.record`: step timing, landings and CSV rows read
  from the published messages.
"""

from .client import AckTimeoutError, Client, ClientError, StreamTimeoutError, describe_ack
from .wire import SCHEMA_VERSION, WireError, decode, decode_any

__all__ = [
    "AckTimeoutError",
    "Client",
    "ClientError",
    "SCHEMA_VERSION",
    "StreamTimeoutError",
    "WireError",
    "decode",
    "decode_any",
    "describe_ack",
]
__version__ = "0.1.0"
