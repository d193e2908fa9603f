"""Bounded reading of user files and the strict YAML loader of pnmpc's file formats.

Every file a user names (platform, scenario, run log) is read through
:func:`read_text_file`: only a regular file (never a device such as
``/dev/zero``, a FIFO or a socket, which could block or never end), at most a
fixed number of bytes, decoded as strict UTF-8.  YAML goes through
:func:`load_yaml`: ``yaml.SafeLoader`` plus limits on the nesting depth, on
the size of the document once aliases are expanded ("billion laughs"), on
recursive aliases, on integer literals, and on keys that are lists or mappings; and it
reads ``8e-6`` as a number, as YAML 1.2 does (PyYAML's YAML 1.1 reads it as a string).
Every failure is the caller's typed error (a :class:`pnmpc.PnmpcError`
subclass) with a one-line message that names the file.
"""

from __future__ import annotations

import os
import re
import stat
from pathlib import Path
from typing import Any

import yaml

from .errors import PnmpcError, short_repr

__all__ = [
    "MAX_YAML_BYTES",
    "MAX_YAML_DEPTH",
    "MAX_YAML_NODES",
    "YAMLLimitError",
    "is_file",
    "load_yaml",
    "parse_yaml",
    "read_text_file",
]

#: Largest platform or scenario file read, in bytes (1 MiB; the presets are ~2 kB).
MAX_YAML_BYTES = 1 << 20
#: Deepest nesting of YAML collections (the formats need 4 levels).
MAX_YAML_DEPTH = 32
#: Most YAML nodes in one document, counting each use of an alias as a full copy.
MAX_YAML_NODES = 100_000
#: Longest integer literal, in characters (a float conversion is refused later with the key's range).
MAX_INT_LITERAL = 1000


# --------------------------------------------------------------------------- files


def is_file(path: str | Path) -> bool:
    """``Path(path).is_file()`` that answers False (never raises) for unusable names.

    A name with a NUL character, or too long for the file system, is not a file.
    """
    try:
        return Path(path).is_file()
    except (OSError, ValueError):
        return False


def read_text_file(path: str | Path, error: type[PnmpcError], what: str, limit: int = MAX_YAML_BYTES) -> str:
    """Read a user's text file, bounded: a regular file, at most ``limit`` bytes, strict UTF-8.

    Parameters
    ----------
    path : str or Path
    error : type of PnmpcError
        What to raise (e.g. :class:`pnmpc.PlatformError`).
    what : str
        What the file is, for the message (e.g. ``"platform file"``).
    limit : int
        Largest size read, in bytes.

    Returns
    -------
    str

    Raises
    ------
    error
        With ``"<path>: ..."``: it cannot be opened, is not a regular file, is
        larger than ``limit``, or is not UTF-8.
    """
    path = Path(path)
    try:
        # O_NONBLOCK: opening a FIFO must not wait for a writer; it is refused below.
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except (OSError, ValueError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else "unusable file name"
        raise error(f"{_shown(path)}: cannot read {what} ({reason})") from None
    try:
        info = os.fstat(fd)
        if stat.S_ISDIR(info.st_mode):
            raise error(f"{_shown(path)}: cannot read {what} (Is a directory)")
        if not stat.S_ISREG(info.st_mode):
            raise error(f"{_shown(path)}: cannot read {what}: not a regular file (a device, FIFO or socket)")
        if info.st_size > limit:
            raise error(f"{_shown(path)}: {what} too large ({info.st_size} bytes; at most {limit} bytes)")
        with os.fdopen(fd, "rb", closefd=False) as fh:
            data = fh.read(limit + 1)
    except OSError as exc:
        raise error(f"{_shown(path)}: cannot read {what} ({exc.strerror or type(exc).__name__})") from None
    finally:
        os.close(fd)
    if len(data) > limit:  # grew while being read, or a special file that reports size 0
        raise error(f"{_shown(path)}: {what} too large (more than {limit} bytes)")
    return decode_utf8(data, error, f"{_shown(path)}: {what}")


def decode_utf8(data: bytes, error: type[PnmpcError], where: str) -> str:
    """Strict UTF-8 decoding whose failure is ``error`` naming the byte offset."""
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(
            f"{where} is not UTF-8 text: byte 0x{data[exc.start]:02x} at offset {exc.start} ({exc.reason})"
        ) from None


def _shown(path: Path) -> str:
    text = str(path)
    return text if len(text) <= 200 else text[:100] + "..." + text[-60:]


# --------------------------------------------------------------------------- YAML


class YAMLLimitError(yaml.MarkedYAMLError):
    """Valid YAML that pnmpc refuses: too deep, too large once expanded, recursive, or a non-name key."""

    def __init__(self, problem: str, mark=None):
        super().__init__(None, None, problem, mark)


class _BoundedSafeLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` with the limits of this module; refuses a key given twice."""

    def __init__(self, stream):
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent, index):
        self._depth += 1
        try:
            if self._depth > MAX_YAML_DEPTH:
                raise YAMLLimitError(f"nested more than {MAX_YAML_DEPTH} levels deep", self.peek_event().start_mark)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def compose_document(self):
        # The anchors are forgotten at the end of the document: check the node graph first.
        self.get_event()  # DocumentStartEvent
        node = self.compose_node(None, None)
        self.get_event()  # DocumentEndEvent
        _check_expanded_size(node)
        self.anchors = {}
        return node


def _check_expanded_size(root: yaml.Node | None) -> None:
    """Refuse a node graph that is recursive or expands beyond :data:`MAX_YAML_NODES`."""
    if root is None:
        return
    sizes: dict[int, int] = {}
    # Iterative post-order walk; a node met again while on the path is a recursive alias.
    on_path: set[int] = set()
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    while stack:
        node, done = stack.pop()
        key = id(node)
        if done:
            on_path.discard(key)
            total = 1 + sum(sizes[id(c)] for c in _children(node))
            if total > MAX_YAML_NODES:
                raise YAMLLimitError(
                    f"the document expands to more than {MAX_YAML_NODES} nodes (aliases counted as copies)",
                    node.start_mark,
                )
            sizes[key] = total
            continue
        if key in sizes:
            continue
        if key in on_path:
            raise YAMLLimitError("recursive alias (an anchor used inside itself)", node.start_mark)
        on_path.add(key)
        stack.append((node, True))
        for child in _children(node):
            if id(child) in on_path:
                raise YAMLLimitError("recursive alias (an anchor used inside itself)", child.start_mark)
            if id(child) not in sizes:
                stack.append((child, False))


def _children(node: yaml.Node) -> list[yaml.Node]:
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    if isinstance(node, yaml.MappingNode):
        return [n for pair in node.value for n in pair]
    return []


def _construct_mapping(loader: _BoundedSafeLoader, node: yaml.MappingNode, deep: bool = False):
    seen = set()
    for key_node, _ in node.value:
        if isinstance(key_node, (yaml.SequenceNode, yaml.MappingNode)):
            kind = "list" if isinstance(key_node, yaml.SequenceNode) else "mapping"
            raise YAMLLimitError(f"a {kind} cannot be a key (keys are names)", key_node.start_mark)
        key = loader.construct_object(key_node, deep=deep)
        try:
            duplicate = key in seen
        except TypeError:  # e.g. a !!set or !!binary used as a key
            raise YAMLLimitError(
                f"a {type(key).__name__} cannot be a key (keys are names)", key_node.start_mark
            ) from None
        if duplicate:
            raise yaml.constructor.ConstructorError(None, None, f"duplicate key {short_repr(key)}", key_node.start_mark)
        seen.add(key)
    return loader.construct_mapping(node, deep)


def _construct_int(loader: _BoundedSafeLoader, node: yaml.ScalarNode):
    if len(node.value) > MAX_INT_LITERAL:
        raise YAMLLimitError(
            f"integer literal of {len(node.value)} characters (at most {MAX_INT_LITERAL})", node.start_mark
        )
    return loader.construct_yaml_int(node)


_BoundedSafeLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
_BoundedSafeLoader.add_constructor("tag:yaml.org,2002:int", _construct_int)
# PyYAML follows YAML 1.1, whose floats need a dot and a signed exponent: it reads ``8e-6``, ``1e5``
# and ``1.0e5`` as strings.  YAML 1.2 (and every physicist's file) reads them as numbers; so does
# pnmpc.  Added after 1.1's own resolvers, so everything they read stays as it was.
_BoundedSafeLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9][0-9_]*)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)


def load_yaml(text: str) -> Any:
    """Parse YAML with the safe loader and the limits of this module.

    Raises
    ------
    yaml.YAMLError
        Malformed YAML, or a limit exceeded (the message says which; the
        problem mark says where).
    """
    if len(text) > MAX_YAML_BYTES:
        raise YAMLLimitError(f"the text is too long ({len(text)} characters; at most {MAX_YAML_BYTES})")
    try:
        return yaml.load(text, Loader=_BoundedSafeLoader)  # noqa: S506 - a SafeLoader subclass
    except RecursionError:  # not expected with the depth limit; never a traceback
        raise YAMLLimitError(f"nested too deeply (at most {MAX_YAML_DEPTH} levels)") from None
    except (ValueError, OverflowError, TypeError) as exc:  # a constructor's conversion (e.g. a bad timestamp)
        raise yaml.YAMLError(f"cannot convert a value ({type(exc).__name__}: {str(exc)[:80]})") from None


def parse_yaml(text: Any, source: str, error: type[PnmpcError]) -> Any:
    """:func:`load_yaml` of a user's document, every failure as ``error`` naming ``source``.

    ``text`` may be ``str`` or UTF-8 ``bytes``.
    """
    if isinstance(text, (bytes, bytearray, memoryview)):
        data = bytes(text)
        if len(data) > MAX_YAML_BYTES:
            raise error(f"{source}: too large ({len(data)} bytes; at most {MAX_YAML_BYTES} bytes)")
        text = decode_utf8(data, error, source)
    if not isinstance(text, str):
        raise error(f"{source}: YAML text must be str or bytes, got {type(text).__name__}")
    try:
        return load_yaml(text)
    except yaml.YAMLError as exc:
        kind = "YAML refused" if isinstance(exc, YAMLLimitError) else "malformed YAML"
        raise error(f"{source}: {kind}{yaml_error_text(exc)}") from None


def yaml_error_text(exc: yaml.YAMLError) -> str:
    """``" at line L, column C: problem"`` (or ``": problem"``) of a YAML error, one line, bounded."""
    mark = getattr(exc, "problem_mark", None)
    where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
    problem = getattr(exc, "problem", None) or (str(exc).splitlines() or [type(exc).__name__])[0]
    problem = " ".join(str(problem).split())
    if len(problem) > 160:
        problem = problem[:157] + "..."
    return f"{where}: {problem}"
