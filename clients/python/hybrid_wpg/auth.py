"""Who a session is: the credentials ``wpg up`` writes, read as ``wpg_node::auth`` reads them.

Every session of a pipeline started by ``wpg up`` authenticates to its router with Zenoh's
user/password scheme; the router's access-control list then decides what each user may put.
The users and passwords are ``user:password`` lines of ``users.txt`` in ``$WPG_SECRETS_DIR``,
else ``$XDG_CONFIG_HOME/hybrid-wpg``, else ``~/.config/hybrid-wpg`` (mode 0600, made by the
first ``wpg up`` on the machine).
"""

from __future__ import annotations

import hashlib
import os
import pwd
import stat
from pathlib import Path

#: Environment variable naming the credentials directory.
SECRETS_ENV = "WPG_SECRETS_DIR"
#: The dictionary file in it.
USERS_FILE = "users.txt"
#: May put commands and hold the walk (the deadman's lease).
OPERATOR = "operator"
#: Read-only.
OBSERVER = "observer"


class CredentialsError(Exception):
    """The credentials file is missing, readable by others, or lacks the user."""


#: How the users the processes of a compose file run as begin.
SERVICE_PREFIX = "svc-"


def service_user(process: str) -> str:
    """The user a process of the compose file runs as."""
    return f"{SERVICE_PREFIX}{process}"


def session_id(user: str, secret: str) -> str | None:
    """The Zenoh session id of a service's session, ``None`` for anyone else: as
    ``wpg_node::auth::session_id``, the first 16 bytes of SHA3-256 over a label, the user and
    its password, as a big-endian number in lowercase hex without leading zeros (Zenoh refuses
    an id that starts with ``0``, and the id 0). The router blocks (never drops) only toward
    these ids."""
    if not user.startswith(SERVICE_PREFIX):
        return None
    digest = hashlib.sha3_256(f"hybrid-wpg session id\0{user}\0{secret}".encode()).digest()
    return format(max(int.from_bytes(digest[:16], "big"), 1), "x")


def secrets_dir() -> Path:
    """The credentials directory, as ``wpg_node::auth::secrets_dir``: ``~`` is ``$HOME`` or,
    where ``HOME`` is unset, the user's entry in the password database."""
    for var, sub in ((SECRETS_ENV, ""), ("XDG_CONFIG_HOME", "hybrid-wpg")):
        value = os.environ.get(var)
        if value:
            return Path(value) / sub if sub else Path(value)
    home = os.environ.get("HOME")
    if not home:
        try:
            home = pwd.getpwuid(os.getuid()).pw_dir
        except KeyError:
            home = ""
    if not home:
        raise CredentialsError(
            f"neither {SECRETS_ENV}, XDG_CONFIG_HOME nor HOME is set, and user {os.getuid()} has "
            f"no home directory in the password database: set {SECRETS_ENV} to a directory for "
            "the credentials")
    return Path(home) / ".config" / "hybrid-wpg"


def tls_files() -> tuple[Path, Path, Path]:
    """The local CA's certificate, this machine's certificate and its key (``tls/``, made by
    ``wpg up`` for ``tls/`` endpoints)."""
    d = secrets_dir() / "tls"
    files = (d / "ca.pem", d / "node.pem", d / "node.key")
    for f in files:
        if not f.is_file():
            raise CredentialsError(
                f"no TLS file {f}: `wpg up` with a tls/ router endpoint creates them; on another "
                "host, copy the tls/ directory there")
    return files


def password(user: str) -> str:
    """The password of ``user``; refuses a file its group or others may read."""
    path = secrets_dir() / USERS_FILE
    try:
        mode = path.stat().st_mode
    except OSError as e:
        raise CredentialsError(
            f"no credentials at {path} ({e.strerror}): `wpg up` creates them on first use on "
            f"this machine; on another host, copy that file there (mode 0600) or set {SECRETS_ENV}"
        ) from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise CredentialsError(f"{path} is readable by others (mode {mode & 0o777:o}): `chmod 600` it")
    for line in path.read_text().splitlines():
        line = line.strip()
        if not line or line.startswith("#") or ":" not in line:
            continue
        name, secret = line.split(":", 1)
        if name == user:
            return secret
    raise CredentialsError(f"{path} has no user {user!r} (`wpg up` adds the users it needs)")
