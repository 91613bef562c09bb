"""Reading input documents (.yaml / .yml / .json) safely: bounded, plain data only.

``load_document(path, what)`` returns the parsed document (dicts, lists, str, int, float, bool,
None) or raises ``ValueError`` with one line ``<file>: <what is wrong>``. Compared with
``yaml.safe_load`` it also rejects:

* files over ``MAX_BYTES`` (1 MB; the largest scenario or spec in this repository is 2 kB);
* anything but a regular file (a FIFO would block the reader, a device never end; ``read_text``,
  which also reads the waypoint CSV files of ``scenario.py``);
* bytes that are not UTF-8 text (binary files, NUL bytes);
* YAML anchors and aliases (``&a`` / ``*a``): a 681-byte "billion laughs" document expands
  to gigabytes, and no scenario needs to repeat a node;
* duplicate mapping keys (YAML and JSON; otherwise the last one silently wins);
* nesting deeper than ``MAX_DEPTH`` (a scenario is at most 4 levels deep);
* every tag but the core schema's str / int / float / bool / null / seq / map (``!!python/...``,
  ``!!binary``, timestamps, sets, custom ``!tags``);
* JSON ``NaN`` / ``Infinity`` and integers over Python's 4300-digit conversion limit.
"""
from __future__ import annotations

import json
from pathlib import Path

import yaml
from yaml.events import AliasEvent, CollectionStartEvent, ScalarEvent
from yaml.nodes import MappingNode

MAX_BYTES = 1_000_000  #: bytes of an input file
MAX_DEPTH = 32  #: nesting levels of mappings / lists
_CORE_TAGS = {f"tag:yaml.org,2002:{t}" for t in ("str", "int", "float", "bool", "null", "seq", "map")}


class _Reject(Exception):
    pass


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader without anchors, aliases, duplicate keys, deep nesting or non-core tags."""

    def __init__(self, stream):
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent, index):
        event = self.peek_event()
        if isinstance(event, AliasEvent):
            raise _Reject(f"YAML aliases (*{event.anchor}) are not allowed (line {event.start_mark.line + 1})")
        if isinstance(event, (ScalarEvent, CollectionStartEvent)) and event.anchor is not None:
            raise _Reject(f"YAML anchors (&{event.anchor}) are not allowed (line {event.start_mark.line + 1})")
        if isinstance(event, CollectionStartEvent):
            self._depth += 1
            if self._depth > MAX_DEPTH:
                raise _Reject(f"nested deeper than {MAX_DEPTH} levels (line {event.start_mark.line + 1})")
            try:
                return super().compose_node(parent, index)
            finally:
                self._depth -= 1
        return super().compose_node(parent, index)

    def construct_object(self, node, deep=False):
        if node.tag not in _CORE_TAGS:
            raise _Reject(f"YAML tag {node.tag[:60]!r} is not allowed (line {node.start_mark.line + 1})")
        return super().construct_object(node, deep=deep)

    def construct_mapping(self, node, deep=False):
        if isinstance(node, MappingNode):
            seen = set()
            for key_node, _ in node.value:
                if key_node.tag in _CORE_TAGS and key_node.tag != "tag:yaml.org,2002:map":
                    key = self.construct_object(key_node, deep=True)
                    try:
                        dup = key in seen
                    except TypeError:
                        raise _Reject(f"a mapping key must be a scalar (line {key_node.start_mark.line + 1})")
                    if dup:
                        raise _Reject(f"duplicate key {str(key)[:60]!r} (line {key_node.start_mark.line + 1})")
                    seen.add(key)
        return super().construct_mapping(node, deep=deep)


def _no_duplicates(pairs):
    out = {}
    for k, v in pairs:
        if k in out:
            raise _Reject(f"duplicate key {k[:60]!r}")
        out[k] = v
    return out


def _no_constant(name):
    raise _Reject(f"{name} is not a number (non-finite values are not allowed)")


def _depth(value, level=0) -> int:
    if level > MAX_DEPTH:
        raise _Reject(f"nested deeper than {MAX_DEPTH} levels")
    if isinstance(value, dict):
        return max((_depth(v, level + 1) for v in value.values()), default=level + 1)
    if isinstance(value, list):
        return max((_depth(v, level + 1) for v in value), default=level + 1)
    return level


def display_name(path: Path) -> str:
    """The file as named in error lines: its name, at most 100 characters."""
    return Path(path).name[:100]


def read_text(path, what: str = "file", encoding: str = "utf-8") -> str:
    """The text of the regular file ``path``: at most ``MAX_BYTES`` bytes of ``encoding`` (UTF-8;
    ``"utf-8-sig"`` also drops a byte-order mark). ValueError ``cannot read <what> '<file>': ...``
    or ``<file>: <what> is ...``. The file is opened without blocking and must be a regular file:
    a FIFO, a device or a directory is refused rather than waited on or read for ever."""
    import os
    import stat

    path = Path(path)
    name = display_name(path)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except (OSError, ValueError) as exc:  # ValueError: a NUL byte in the path
        reason = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
        raise ValueError(f"cannot read {what} {name!r}: {reason}") from None
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise ValueError(f"cannot read {what} {name!r}: not a regular file")
    with os.fdopen(fd, "rb") as f:
        try:
            raw = f.read(MAX_BYTES + 1)
        except OSError as exc:
            raise ValueError(f"cannot read {what} {name!r}: {exc.strerror or type(exc).__name__}") from None
    if len(raw) > MAX_BYTES:
        raise ValueError(f"{name}: {what} is larger than {MAX_BYTES // 1000} kB")
    try:
        return raw.decode(encoding)
    except UnicodeDecodeError as exc:
        raise ValueError(f"{name}: not a UTF-8 text {what} (byte 0x{raw[exc.start]:02x} at offset {exc.start})") from None


def load_document(path, what: str = "file"):
    """Parse ``path`` (.json as JSON, anything else as YAML); ValueError ``<file>: <reason>``."""
    path = Path(path)
    name = display_name(path)
    text = read_text(path, what)
    if "\x00" in text:
        raise ValueError(f"{name}: not a text {what} (NUL byte at offset {text.index(chr(0))})")
    try:
        if path.suffix.lower() == ".json":
            data = json.loads(text, object_pairs_hook=_no_duplicates, parse_constant=_no_constant)
            _depth(data)
        else:
            data = yaml.load(text, Loader=_StrictLoader)  # noqa: S506 - _StrictLoader is a SafeLoader
    except _Reject as exc:
        raise ValueError(f"{name}: cannot parse {what}: {exc}") from None
    except RecursionError:
        raise ValueError(f"{name}: cannot parse {what}: nested deeper than {MAX_DEPTH} levels") from None
    except Exception as exc:  # noqa: BLE001 - YAML / JSON syntax errors, int-conversion limit
        first = " ".join(str(exc).split())[:160] or type(exc).__name__
        raise ValueError(f"{name}: cannot parse {what}: {first}") from None
    return data
