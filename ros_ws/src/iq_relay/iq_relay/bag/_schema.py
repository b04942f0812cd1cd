"""Message schemas as rosbag2 stores them: the `ros2msg` text with every dependency, and the type hash.

The text follows rosbag2_cpp's LocalMessageDefinitionSource (and rosbag2's
docs/message_definition_encoding.md): the top-level .msg file verbatim, then
each dependency not yet included, depth first in sorted name order, preceded
by a line of 80 `=` and a line `MSG: <type as written in the field>`. The
files are found as share/<pkg>/<msg>/<Type>.msg under the AMENT_PREFIX_PATH
prefixes; the RIHS01 type hash comes from the Type.json that
rosidl_generator_type_description installs next to it. No ROS import.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from ._errors import UnknownMessageTypeError

__all__ = ["MessageSchema", "load_schema", "split_type_name"]

DELIMITER = "=" * 80

# The builtin field types of the .msg format; every other field type names a message.
_PRIMITIVES = frozenset({"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
                         "int32", "uint32", "int64", "uint64", "string", "wstring"})
_HEADER_TYPES = frozenset({"std_msgs/Header", "std_msgs/msg/Header"})
_NAME = r"[A-Za-z][A-Za-z0-9_]*"
_TYPE_NAME = re.compile(rf"^({_NAME})/(?:({_NAME})/)?({_NAME})$")


@dataclass(frozen=True)
class MessageSchema:
    type_name: str  # "pkg/msg/Type", the MCAP schema name
    text: str  # ros2msg: the .msg text with all dependencies
    type_hash: str  # "RIHS01_..." or "" when the type description is not installed
    header_first: bool  # the first field is a std_msgs/Header, so the CDR data starts with its stamp


def split_type_name(type_name: str) -> tuple[str, str, str]:
    """("pkg", "msg", "Type") for "pkg/msg/Type" or "pkg/Type"."""
    match = _TYPE_NAME.match(type_name)
    if match is None:
        raise UnknownMessageTypeError(f"{type_name!r} is not a message type name like 'pkg/msg/Type'")
    package, namespace, name = match.groups()
    return package, namespace or "msg", name


def _prefixes() -> tuple[Path, ...]:
    return tuple(Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p)


def _find(type_name: str, suffix: str, prefixes: Sequence[Path]) -> Path | None:
    package, namespace, name = split_type_name(type_name)
    for prefix in prefixes:
        candidate = prefix / "share" / package / namespace / f"{name}{suffix}"
        if candidate.is_file():
            return candidate
    return None


def _field_types(text: str) -> list[str]:
    """The field and constant types of a .msg text, in order, without array or bound suffixes."""
    types = []
    for line in text.splitlines():
        words = line.split("#", 1)[0].split()
        if words:
            types.append(re.sub(r"(<=\d+)?(\[[^\]]*\])?$", "", words[0]))
    return types


def _dependencies(text: str, package: str) -> list[str]:
    """Message types used by a .msg text, as written (same-package types qualified), sorted like rosbag2."""
    deps = {t if "/" in t else f"{package}/{t}" for t in _field_types(text) if t not in _PRIMITIVES}
    return sorted(deps)


def _read_msg(type_name: str, prefixes: Sequence[Path]) -> str:
    path = _find(type_name, ".msg", prefixes)
    if path is None:
        searched = ", ".join(str(p) for p in prefixes) or "(AMENT_PREFIX_PATH is empty)"
        raise UnknownMessageTypeError(f"no .msg definition of {type_name} under the prefixes {searched}")
    return path.read_text(encoding="utf-8")


def _full_text(type_name: str, prefixes: Sequence[Path]) -> str:
    seen: set[str] = set()

    def append(name: str, depth: int) -> str:
        if depth == 0:  # only a cyclic definition gets this deep
            raise UnknownMessageTypeError(f"definition of {type_name} nests too deep at {name}")
        text = _read_msg(name, prefixes)
        for dep in _dependencies(text, split_type_name(name)[0]):
            if dep not in seen:
                seen.add(dep)
                text += f"\n{DELIMITER}\nMSG: {dep}\n" + append(dep, depth - 1)
        return text

    return append(type_name, 50)


def _type_hash(type_name: str, prefixes: Sequence[Path]) -> str:
    path = _find(type_name, ".json", prefixes)
    if path is None:
        return ""
    package, namespace, name = split_type_name(type_name)
    full_name = f"{package}/{namespace}/{name}"
    for entry in json.loads(path.read_text(encoding="utf-8")).get("type_hashes", []):
        if entry.get("type_name") == full_name:
            return str(entry["hash_string"])
    return ""


def _header_first(text: str) -> bool:
    for line in text.splitlines():
        code = line.split("#", 1)[0]
        if code.strip() and "=" not in code:  # constants ("uint8 A=1") take no room in the CDR data
            return _field_types(code)[0] in _HEADER_TYPES
    return False


@lru_cache(maxsize=None)
def _load(type_name: str, prefixes: tuple[Path, ...]) -> MessageSchema:
    package, namespace, name = split_type_name(type_name)
    full_name = f"{package}/{namespace}/{name}"
    root_text = _read_msg(full_name, prefixes)
    return MessageSchema(type_name=full_name, text=_full_text(full_name, prefixes),
                         type_hash=_type_hash(full_name, prefixes), header_first=_header_first(root_text))


def load_schema(type_name: str, prefixes: Sequence[Path] | None = None) -> MessageSchema:
    """The schema of `type_name` from the installed interface files (AMENT_PREFIX_PATH unless `prefixes`)."""
    return _load(type_name, tuple(prefixes) if prefixes is not None else _prefixes())
