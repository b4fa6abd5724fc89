"""Resource URIs of a URDF as robot description packages ship them: the robot config's ``urdf``
key and the mesh filenames of ``<visual>`` / ``<collision>`` geometry. The same rules, search
order and error messages as the Rust side (``common/model/src/resources.rs``):

- ``package://PKG/rest``: ``D/PKG/rest`` for the first directory D of the search path where
  that file exists.
- ``file:///abs/path`` (or ``file://rel``, taken relative like a plain path): that file.
- A plain path: relative to the base directory (the URDF's for its meshes, the robot
  config's for its ``urdf`` key); absolute paths as they are.

Any other scheme (``http://``, ...) is refused. The search path is, in order: the robot config's
``package_path`` (directories that contain packages, relative to the config file),
``WPG_PACKAGE_PATH`` and ``ROS_PACKAGE_PATH`` (directories that contain packages, separated by
``os.pathsep``), and ``AMENT_PREFIX_PATH`` (install prefixes: ``P/share/PKG/rest``).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable, Iterable, Mapping

__all__ = ["AMENT_PREFIX_PATH", "ROS_PACKAGE_PATH", "ResourceError", "WPG_PACKAGE_PATH",
           "resolve", "search_path"]

#: Directories that contain packages (``D/PKG``).
WPG_PACKAGE_PATH = "WPG_PACKAGE_PATH"
#: ROS 1's package path, read with the same meaning as WPG_PACKAGE_PATH.
ROS_PACKAGE_PATH = "ROS_PACKAGE_PATH"
#: ROS 2's install prefixes: a package is ``P/share/PKG``.
AMENT_PREFIX_PATH = "AMENT_PREFIX_PATH"


class ResourceError(Exception):
    """A resource URI that cannot be resolved; the message names the URI and, for a package,
    the package and every directory searched."""

    def __init__(self, uri: str, message: str):
        self.uri = uri
        super().__init__(f"`{uri}`: {message}")


def search_path(package_dirs: Iterable[Path | str] = (),
                env: Mapping[str, str] | Callable[[str], str | None] | None = None) -> list[Path]:
    """The directories a ``package://PKG/...`` URI is looked up in, in order: `package_dirs`
    (the robot config's ``package_path``, already resolved against its directory), then the
    environment's WPG_PACKAGE_PATH, ROS_PACKAGE_PATH and AMENT_PREFIX_PATH (as ``P/share``).
    `env` is ``os.environ`` unless given (a test's environment)."""
    if env is None:
        env = os.environ
    get = env if callable(env) else env.get

    def split(name: str) -> list[Path]:
        return [Path(p) for p in (get(name) or "").split(os.pathsep) if p]

    dirs = [Path(d) for d in package_dirs]
    dirs += split(WPG_PACKAGE_PATH)
    dirs += split(ROS_PACKAGE_PATH)
    dirs += [p / "share" for p in split(AMENT_PREFIX_PATH)]
    return dirs


def resolve(uri: str, base_dir: Path | str, search: Iterable[Path | str]) -> Path:
    """The existing file a URDF resource URI names (module doc): `uri` is a mesh filename or
    the robot config's ``urdf`` key, `base_dir` the directory plain relative paths start from,
    `search` the package search path (:func:`search_path`). Raises :class:`ResourceError`."""
    base_dir = Path(base_dir)

    def existing(path: Path) -> Path:
        if path.is_file():
            return path
        raise ResourceError(uri, f"{path} does not exist")

    if uri.startswith("package://"):
        package, _, file = uri[len("package://"):].partition("/")
        if package in ("", ".", ".."):
            raise ResourceError(uri, "no package name after `package://`")
        if not file:
            raise ResourceError(uri, "no file after the package name")
        searched = []
        for d in search:
            root = Path(d) / package
            if (root / file).is_file():
                return root / file
            searched.append(root)
        where = (", ".join(str(d) for d in searched) if searched
                 else "none (the search path is empty)")
        raise ResourceError(
            uri, f"package `{package}` has no such file in any directory of the search path "
                 f"(robot config `package_path`, ${WPG_PACKAGE_PATH}, ${ROS_PACKAGE_PATH}, "
                 f"${AMENT_PREFIX_PATH}/share); searched: {where}")
    if uri.startswith("file://"):
        rest = uri[len("file://"):]
        if not rest:
            raise ResourceError(uri, "no path after `file://`")
        return existing(base_dir / rest)
    scheme, sep, _ = uri.partition("://")
    if sep:
        raise ResourceError(uri, f"unsupported scheme `{scheme}://` (package://, file:// or a "
                                 "path)")
    if not uri:
        raise ResourceError(uri, "empty filename")
    return existing(base_dir / uri)
