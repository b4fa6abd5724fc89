"""Resource URIs (``wpg_sim.resources``): the Rust side's rules, search order and messages
(``common/model/tests/resources.rs`` tests the same cases there)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from wpg_sim.resources import ResourceError, resolve, search_path

URI = "package://pkg_a/meshes/foot.stl"


def touch(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"solid x\nendsolid x\n")
    return path


def joined(*dirs: Path) -> str:
    return os.pathsep.join(str(d) for d in dirs)


def test_package_in_each_variable_of_the_search_path(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    for var in ("WPG_PACKAGE_PATH", "ROS_PACKAGE_PATH"):
        d = tmp_path / var
        target = touch(d / "pkg_a" / "meshes" / "foot.stl")
        search = search_path([], {var: joined(empty, d)})
        assert search == [empty, d]
        assert resolve(URI, tmp_path, search) == target
    prefix = tmp_path / "install"
    target = touch(prefix / "share" / "pkg_a" / "meshes" / "foot.stl")
    search = search_path([], {"AMENT_PREFIX_PATH": joined(empty, prefix)})
    assert search == [empty / "share", prefix / "share"]
    assert resolve(URI, tmp_path, search) == target


def test_search_order_config_then_wpg_ros_ament(tmp_path):
    dirs = {k: tmp_path / k for k in ("config", "WPG_PACKAGE_PATH", "ROS_PACKAGE_PATH")}
    prefix = tmp_path / "prefix"
    for d in (*dirs.values(), prefix / "share"):
        touch(d / "pkg_a" / "meshes" / "foot.stl")
    env = {"WPG_PACKAGE_PATH": str(dirs["WPG_PACKAGE_PATH"]),
           "ROS_PACKAGE_PATH": str(dirs["ROS_PACKAGE_PATH"]), "AMENT_PREFIX_PATH": str(prefix),
           "UNRELATED": str(tmp_path)}
    search = search_path([dirs["config"]], env)
    assert search == [dirs["config"], dirs["WPG_PACKAGE_PATH"], dirs["ROS_PACKAGE_PATH"],
                      prefix / "share"]
    # The first directory holding the file wins; a directory holding the package but not the
    # file is passed over.
    for winner in search:
        assert resolve(URI, tmp_path, search) == winner / "pkg_a" / "meshes" / "foot.stl"
        (winner / "pkg_a" / "meshes" / "foot.stl").unlink()


def test_empty_entries_are_skipped_and_the_environment_is_the_default(tmp_path, monkeypatch):
    monkeypatch.setenv("WPG_PACKAGE_PATH", joined(tmp_path / "a") + os.pathsep * 2)
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    monkeypatch.setenv("AMENT_PREFIX_PATH", "")
    assert search_path([tmp_path / "c"]) == [tmp_path / "c", tmp_path / "a"]


def test_package_not_found_names_the_uri_the_package_and_every_directory(tmp_path):
    a, b, p = tmp_path / "a", tmp_path / "b", tmp_path / "prefix"
    touch(a / "other_pkg" / "meshes" / "foot.stl")
    touch(b / "pkg_a" / "meshes" / "hand.stl")  # the package, without that file
    search = search_path([a], {"ROS_PACKAGE_PATH": str(b), "AMENT_PREFIX_PATH": str(p)})
    with pytest.raises(ResourceError) as e:
        resolve(URI, tmp_path, search)
    message = str(e.value)
    assert message.startswith(f"`{URI}`: package `pkg_a` has no such file in any directory of "
                              "the search path (robot config `package_path`, $WPG_PACKAGE_PATH, "
                              "$ROS_PACKAGE_PATH, $AMENT_PREFIX_PATH/share); searched: "), message
    assert message.endswith(f"{a / 'pkg_a'}, {b / 'pkg_a'}, {p / 'share' / 'pkg_a'}"), message
    assert e.value.uri == URI
    with pytest.raises(ResourceError, match=r"none \(the search path is empty\)"):
        resolve(URI, tmp_path, [])


def test_relative_absolute_and_file_uris(tmp_path):
    target = touch(tmp_path / "meshes" / "hand.stl")
    assert resolve("meshes/hand.stl", tmp_path, []) == target
    assert resolve(f"file://{target}", Path("/nonexistent"), []) == target
    assert resolve("file://meshes/hand.stl", tmp_path, []) == target  # relative like a path
    assert resolve(str(target), Path("/x"), []) == target
    with pytest.raises(ResourceError) as e:
        resolve("meshes/foot.stl", tmp_path, [])
    assert str(e.value) == f"`meshes/foot.stl`: {tmp_path / 'meshes' / 'foot.stl'} does not exist"


@pytest.mark.parametrize("uri, reason", [
    ("http://example.com/a.stl", "unsupported scheme `http://` (package://, file:// or a path)"),
    ("package:///meshes/a.stl", "no package name after `package://`"),
    ("package://../meshes/a.stl", "no package name after `package://`"),
    ("package://pkg_a", "no file after the package name"),
    ("package://pkg_a/", "no file after the package name"),
    ("file://", "no path after `file://`"),
    ("", "empty filename"),
])
def test_bad_uris(tmp_path, uri, reason):
    with pytest.raises(ResourceError) as e:
        resolve(uri, tmp_path, [tmp_path])
    assert str(e.value) == f"`{uri}`: {reason}"
