"""A content-keyed cache of rosidl's IDL parses, shared by the generators of a build.

Every rosidl generator of an interface package (type description, C, C typesupport,
Fast DDS C typesupport, introspection C, Python) is its own Python process and parses
every ``.idl`` of the package again with rosidl_parser's Earley parser (lark). For
moveit_msgs that is 4.5 CPU-seconds per generator, six times. ``./kr6 setup`` puts this
directory on ``PYTHONPATH`` for ``colcon build`` and names a cache directory in
:data:`CACHE_VARIABLE`; the first process that parses a text stores the result
(:class:`rosidl_parser.definition.IdlContent`, pickled) under the SHA-256 of the text
and of rosidl_parser's version, the others load it. The generated files are the same
byte for byte (``compat/test/test_rosidl_parse_cache.py``); what it saves is measured by
``./kr6 bench setup``.

Without :data:`CACHE_VARIABLE` in the environment this module does nothing.
"""

from __future__ import annotations

import hashlib
import importlib.abc
import importlib.metadata
import importlib.util
import os
import pickle
import sys
from pathlib import Path
from typing import Any, Callable

#: The environment variable naming the cache directory (unset: no cache).
CACHE_VARIABLE = "KR6_ROSIDL_PARSE_CACHE"
_PARSER_MODULE = "rosidl_parser.parser"


def _parser_version() -> str:
    try:
        return importlib.metadata.version("ros-rosidl-parser")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def cached(parse: Callable[..., Any], cache_dir: Path) -> Callable[..., Any]:
    """``parse_idl_string`` of rosidl_parser with results kept in ``cache_dir``
    (a call that asks for a PNG of the tree is passed through)."""
    salt = f"{_parser_version()}\0{sys.version_info[:2]}\0".encode()

    def parse_idl_string(idl_string: str, png_file: str | None = None) -> Any:
        if png_file:
            return parse(idl_string, png_file=png_file)
        key = hashlib.sha256(salt + idl_string.encode("utf-8")).hexdigest()
        path = cache_dir / f"{key}.pickle"
        try:
            return pickle.loads(path.read_bytes())
        except (OSError, pickle.UnpicklingError, EOFError):
            pass
        content = parse(idl_string)
        cache_dir.mkdir(parents=True, exist_ok=True)
        scratch = path.with_name(f".{key}.{os.getpid()}")
        scratch.write_bytes(pickle.dumps(content, protocol=pickle.HIGHEST_PROTOCOL))
        os.replace(scratch, path)      # atomic: parallel generators never read half a file
        return content

    parse_idl_string.__wrapped__ = parse      # type: ignore[attr-defined]
    return parse_idl_string


class _PatchingLoader(importlib.abc.Loader):
    """Runs rosidl_parser.parser's own loader, then wraps its ``parse_idl_string``
    (``parse_idl_file`` looks it up at call time)."""

    def __init__(self, loader: importlib.abc.Loader, cache_dir: Path) -> None:
        self._loader = loader
        self._cache_dir = cache_dir

    def create_module(self, spec: Any) -> Any:
        return self._loader.create_module(spec)

    def exec_module(self, module: Any) -> None:
        self._loader.exec_module(module)
        module.parse_idl_string = cached(module.parse_idl_string, self._cache_dir)


class _Finder(importlib.abc.MetaPathFinder):
    def __init__(self, cache_dir: Path) -> None:
        self._cache_dir = cache_dir

    def find_spec(self, name: str, path: Any, target: Any = None) -> Any:
        if name != _PARSER_MODULE:
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.loader is not None:
            spec.loader = _PatchingLoader(spec.loader, self._cache_dir)
        return spec


def install(cache_dir: Path) -> None:
    """Wrap rosidl_parser's parse when it is imported (the generators import it)."""
    if not any(isinstance(finder, _Finder) for finder in sys.meta_path):
        sys.meta_path.insert(0, _Finder(cache_dir))


if os.environ.get(CACHE_VARIABLE):
    install(Path(os.environ[CACHE_VARIABLE]))
