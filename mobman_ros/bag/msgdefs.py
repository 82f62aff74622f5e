"""Full ros2msg schema texts, resolved from the installed .msg files.

A schema is the type's own definition followed, for every type it uses
(depth first, each once), by a line of 80 '=', ``MSG: pkg/Type`` and that
type's definition: the form rosbag2 writes and Foxglove and rosbags read.
"""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

from .errors import BagError

SEPARATOR = "=" * 80
PRIMITIVES = {
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
    "uint32", "int64", "uint64", "string", "wstring",
}


def _share_dirs() -> list[Path]:
    """Where message packages live: this Python's prefix, ament prefixes, /opt/ros."""
    dirs = [Path(sys.prefix) / "share"]
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            dirs.append(Path(prefix) / "share")
    dirs.extend(sorted(Path("/opt/ros").glob("*/share")))
    # last: definitions the project ships for types its tools write but the
    # PyPI ROS wheels lack (tf2_msgs/TFMessage)
    dirs.append(Path(__file__).resolve().parent / "share")
    return dirs


def _msg_file(package: str, name: str) -> str:
    for share in _share_dirs():
        path = share / package / "msg" / f"{name}.msg"
        if path.is_file():
            return path.read_text(encoding="utf-8")
    raise BagError(f"message definition {package}/msg/{name} not found (searched {', '.join(map(str, _share_dirs()))})")


def _dependencies(package: str, text: str) -> list[tuple[str, str]]:
    deps = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        field_type = line.split()[0]
        if "=" in line[len(field_type):]:
            continue  # a constant: TYPE NAME=VALUE
        base = re.sub(r"\[.*\]$", "", field_type)
        base = re.sub(r"<=\d+$", "", base)
        if base in PRIMITIVES or base.startswith("string<=") or base.startswith("wstring<="):
            continue
        if "/" in base:
            pkg, _, typ = base.partition("/")
            typ = typ.split("/")[-1]
        else:
            pkg, typ = package, base
        deps.append((pkg, typ))
    return deps


def schema_text(msgtype: str) -> str:
    """ros2msg schema text of ``pkg/msg/Type`` with all dependencies appended."""
    try:
        package, kind, name = msgtype.split("/")
    except ValueError as err:
        raise BagError(f"message type {msgtype!r} is not pkg/msg/Type") from err
    if kind != "msg":
        raise BagError(f"message type {msgtype!r} is not a message (pkg/msg/Type)")
    root = _msg_file(package, name)
    parts = [root.rstrip("\n")]
    seen = {(package, name)}
    stack = list(reversed(_dependencies(package, root)))
    while stack:
        pkg, typ = stack.pop()
        if (pkg, typ) in seen:
            continue
        seen.add((pkg, typ))
        text = _msg_file(pkg, typ)
        parts.append(f"{SEPARATOR}\nMSG: {pkg}/{typ}\n{text.rstrip()}")
        stack.extend(reversed(_dependencies(pkg, text)))
    return "\n".join(parts) + "\n"
