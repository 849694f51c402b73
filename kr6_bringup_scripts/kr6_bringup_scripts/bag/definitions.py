"""ROS 2 message definitions as rosbag2 writes them into MCAP schemas (``ros2msg``).

The schema text of ``pkg/msg/Name`` is the message's ``.msg`` file followed, for each
nested type not seen before (depth first, dependencies in sorted order), by ``"\\n"``,
a line of 80 ``=``, ``MSG: dep_pkg/DepName`` and the dependency's own text, exactly as
rosbag2_storage_mcap's ``MessageDefinitionCache::get_full_text`` builds it. The files are
found under ``share/<pkg>/msg/`` with ``ament_index_python``; the RIHS01 type hash comes
from the ``.json`` type description generated next to them.

Types generated from services and actions have no ``.msg`` file of their own; their text
is the matching section of the ``.srv`` / ``.action`` file (sections split at ``---``),
with the fields rosidl adds (``rosidl_parser.definition.Action``): ``X_Request`` /
``X_Response`` of ``pkg/srv/X``, ``X_Goal`` / ``X_Result`` / ``X_Feedback`` and
``X_FeedbackMessage`` (``unique_identifier_msgs/UUID goal_id`` + ``pkg/action/X_Feedback
feedback``, the type of ``.../_action/feedback``) of ``pkg/action/X``. The nested part is
named with its ``action`` namespace, as in the type description, so a reader that hashes
the text (rosbags) gets the type's own RIHS01 hash.
"""

from __future__ import annotations

import importlib
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

SEPARATOR = "=" * 80
SCHEMA_ENCODING = "ros2msg"

#: Field types of .msg files that are not messages (``wstring`` too, unlike rosbag2,
#: which would otherwise look for a message called ``pkg/wstring``).
PRIMITIVE_TYPES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring"})

_TYPE_NAME = re.compile(
    r"^([a-zA-Z][a-zA-Z0-9_]*)/(?:(msg|srv|action)/)?([a-zA-Z][a-zA-Z0-9_]*)$")
#: Message types generated from a .srv / .action file: (base name, part).
_SERVICE_PART = re.compile(r"^(.+)_(Request|Response)$")
_ACTION_PART = re.compile(r"^(.+)_(Goal|Result|Feedback|FeedbackMessage)$")
_SECTION = re.compile(r"^---[ \t]*$", re.MULTILINE)
# The field type at the start of a line: "pkg/Name[] field", "Name field", "int32[3] x".
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")


class MessageDefinitionError(LookupError):
    """A message type name is malformed or its definition file cannot be found."""


@dataclass(frozen=True)
class MessageDefinition:
    """The schema of one message type: ``name`` like ``sensor_msgs/msg/JointState``."""

    name: str
    text: str
    type_hash: str = ""
    encoding: str = SCHEMA_ENCODING


def split_type_name(type_name: str) -> tuple[str, str, str]:
    """``"pkg/msg/Name"`` or ``"pkg/Name"`` -> ``("pkg", "msg", "Name")``."""
    match = _TYPE_NAME.match(type_name)
    if not match:
        raise MessageDefinitionError(f"not a ROS message type name: '{type_name}'")
    return match.group(1), match.group(2) or "msg", match.group(3)


def canonical_type_name(type_name: str) -> str:
    """``"pkg/Name"`` -> ``"pkg/msg/Name"`` (the form used on the wire and in bags)."""
    pkg, kind, name = split_type_name(type_name)
    return f"{pkg}/{kind}/{name}"


def message_class(type_name: str) -> type:
    """``pkg/msg/Name`` (or ``pkg/srv/X_Request``, ``pkg/action/X_FeedbackMessage``) ->
    the generated Python class (importlib, no rosidl_runtime_py)."""
    pkg, kind, name = split_type_name(type_name)
    try:
        module = importlib.import_module(f"{pkg}.{kind}")
        if kind == "msg" or hasattr(module, name):
            return getattr(module, name)
        part = (_SERVICE_PART if kind == "srv" else _ACTION_PART).match(name)
        if part is None:
            raise AttributeError(f"no {kind} part in '{name}'")
        base = getattr(module, part.group(1))
        return getattr(base.Impl if kind == "action" and part.group(2) == "FeedbackMessage"
                       else base, part.group(2))
    except (ImportError, AttributeError) as exc:
        raise MessageDefinitionError(f"no Python type support for {type_name}: {exc}") from None


def msg_dependencies(text: str, package: str) -> list[str]:
    """Nested message types of a .msg text, sorted (``pkg/Name``, as written or qualified)."""
    deps = set()
    for match in _FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type in PRIMITIVE_TYPES:
            continue
        deps.add(field_type if "/" in field_type else f"{package}/{field_type}")
    return sorted(deps)


def _ament_share(package: str) -> Path:
    from ament_index_python.packages import (PackageNotFoundError,
                                             get_package_share_directory)
    try:
        return Path(get_package_share_directory(package))
    except PackageNotFoundError:
        raise MessageDefinitionError(f"package '{package}' not found in the ament index "
                                     "(is the workspace sourced?)") from None


class MessageDefinitions:
    """Cache of full message definitions, read from ``share/<pkg>/msg``.

    ``share_dir`` maps a package name to its share directory (ament index by default;
    tests may pass their own).
    """

    def __init__(self, share_dir: Callable[[str], Path] | None = None) -> None:
        self._share_dir = share_dir or _ament_share
        self._texts: dict[str, str] = {}
        self._full: dict[str, MessageDefinition] = {}

    def _file(self, type_name: str, suffix: str) -> Path:
        pkg, kind, name = split_type_name(type_name)
        return self._share_dir(pkg) / kind / f"{name}{suffix}"

    def msg_text(self, type_name: str) -> str:
        """The ``.msg`` file of one type, verbatim (or its section of a .srv / .action)."""
        key = canonical_type_name(type_name)
        if key not in self._texts:
            path = self._file(key, ".msg")
            try:
                self._texts[key] = path.read_text(encoding="utf-8")
            except OSError as exc:
                part = self._part_text(key)
                if part is None:
                    raise MessageDefinitionError(
                        f"no definition for '{type_name}': {exc}") from None
                self._texts[key] = part
        return self._texts[key]

    def _part(self, key: str) -> tuple[str, str, str] | None:
        """(kind, base name, part) of a service/action-generated type, if its file exists;
        ``pkg/msg/X_Feedback`` (a nested reference) is looked for under ``action`` too."""
        pkg, kind, name = split_type_name(key)
        for part_kind, pattern in (("srv", _SERVICE_PART), ("action", _ACTION_PART)):
            match = pattern.match(name)
            if match and kind in ("msg", part_kind) and \
                    self._file(f"{pkg}/{part_kind}/{match.group(1)}", f".{part_kind}").is_file():
                return part_kind, match.group(1), match.group(2)
        return None

    def _part_text(self, key: str) -> str | None:
        found = self._part(key)
        if found is None:
            return None
        kind, base, part = found
        pkg = split_type_name(key)[0]
        path = self._file(f"{pkg}/{kind}/{base}", f".{kind}")
        sections = _SECTION.split(path.read_text(encoding="utf-8"))
        names = ["Request", "Response"] if kind == "srv" else ["Goal", "Result", "Feedback"]
        if len(sections) != len(names):
            raise MessageDefinitionError(f"{path}: {len(sections)} sections separated by "
                                         f"'---', expected {len(names)}")
        if part == "FeedbackMessage":
            return (f"unique_identifier_msgs/UUID goal_id\n"
                    f"{pkg}/action/{base}_Feedback feedback\n")
        return sections[names.index(part)].strip("\n") + "\n"

    def type_hash(self, type_name: str) -> str:
        """RIHS01 hash of the type from its generated ``.json`` description ('' if none)."""
        key = canonical_type_name(type_name)
        json_file = self._file(key, ".json")
        if not json_file.is_file() and (found := self._part(key)) is not None:
            pkg = split_type_name(key)[0]
            json_file = self._file(f"{pkg}/{found[0]}/{found[1]}", ".json")
            key = f"{pkg}/{found[0]}/{found[1]}_{found[2]}"
        try:
            description = json.loads(json_file.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return ""
        for entry in description.get("type_hashes", []):
            if entry.get("type_name") == key:
                return str(entry.get("hash_string", ""))
        return ""

    def get(self, type_name: str) -> MessageDefinition:
        """The full ``ros2msg`` definition of ``type_name`` (nested types appended)."""
        key = canonical_type_name(type_name)
        if key not in self._full:
            seen: set[str] = set()

            def append(name: str, depth: int) -> str:
                if depth <= 0:
                    raise MessageDefinitionError(f"definition of '{key}' nests too deep")
                text = self.msg_text(name)
                out = [text]
                for dep in msg_dependencies(text, split_type_name(name)[0]):
                    if dep not in seen:
                        seen.add(dep)
                        out.append(f"\n{SEPARATOR}\nMSG: {dep}\n")
                        out.append(append(dep, depth - 1))
                return "".join(out)

            self._full[key] = MessageDefinition(key, append(key, 50), self.type_hash(key))
        return self._full[key]

    def first_field_is_header(self, type_name: str) -> bool:
        """True if the message starts with a ``std_msgs/Header`` (stamp at CDR offset 4)."""
        package = split_type_name(type_name)[0]
        for line in self.msg_text(type_name).splitlines():
            line = line.split("#", 1)[0].strip()
            if line:
                first = line.split()[0]
                return first == "std_msgs/Header" or (package == "std_msgs" and first == "Header")
        return False
