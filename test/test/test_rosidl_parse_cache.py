"""The rosidl parse cache of ``./kr6 setup`` (compat/rosidl_parse_cache): the generators
write the same files with it as without it, byte for byte, and it is inert unless asked.

The generators run here on object_recognition_msgs as ``./kr6 setup`` built it (its
arguments files in ``build/``: messages, a service and an action). rosidl_generator_c
orders the includes of its ``__description.c`` files by a set, so its output depends on
the hash seed: every run here uses the same ``PYTHONHASHSEED``.
"""

from __future__ import annotations

import importlib
import json
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[2]
CACHE_MODULE_DIR = ROOT / "compat" / "rosidl_parse_cache"
PACKAGE = "object_recognition_msgs"
BUILD = ROOT / "build" / PACKAGE
#: The generators compared here: every one that writes C or Python.
COMPARED = ("rosidl_generator_c", "rosidl_typesupport_fastrtps_c", "rosidl_generator_py")


def _import(name: str) -> ModuleType:
    """A module of compat/rosidl_parse_cache (the directory on ``sys.path`` meanwhile)."""
    sys.path.insert(0, str(CACHE_MODULE_DIR))
    try:
        return importlib.import_module(name)
    finally:
        sys.path.remove(str(CACHE_MODULE_DIR))


@pytest.fixture(scope="module")
def runs() -> ModuleType:
    return _import("generator_runs")


def _generate(runs: ModuleType, out: Path, cache_dir: Path | None) -> dict[str, bytes]:
    """The files the :data:`COMPARED` generators write into ``out``: path -> bytes."""
    generators = {name: runs.GENERATORS[name] for name in COMPARED}
    return runs.run_generators(BUILD, out, runs.environment(cache_dir), generators)[1]


def test_generated_files_are_identical_with_the_cache(runs, tmp_path):
    plain = _generate(runs, tmp_path / "plain", None)
    cache_dir = tmp_path / "cache"
    filled = _generate(runs, tmp_path / "filling", cache_dir)
    entries = sorted(cache_dir.iterdir())
    hit = _generate(runs, tmp_path / "hit", cache_dir)

    assert len(plain) > 50, sorted(plain)
    assert filled == plain
    assert hit == plain
    idl_files = json.loads((BUILD / "rosidl_generator_c__arguments.json").read_text())
    assert len(entries) >= len(idl_files["idl_tuples"])
    assert sorted(cache_dir.iterdir()) == entries      # the second run only read


def _tree(obj: object) -> object:
    """``obj`` as nested plain values: type names and attributes (slots included), so
    that two parses compare equal whatever objects they share."""
    if isinstance(obj, (str, bytes, int, float, bool, type(None))):
        return obj
    if isinstance(obj, (list, tuple)):
        return [type(obj).__name__, [_tree(item) for item in obj]]
    if isinstance(obj, dict):
        return {key: _tree(value) for key, value in obj.items()}
    names = {name for cls in type(obj).__mro__ for name in getattr(cls, "__slots__", ())}
    names |= set(getattr(obj, "__dict__", {}))
    return [type(obj).__qualname__,
            {name: _tree(getattr(obj, name)) for name in sorted(names) if hasattr(obj, name)}]


def test_a_cached_parse_is_the_parse(tmp_path):
    parse_cache = _import("sitecustomize")
    from rosidl_parser import parser

    texts = [p.read_text(encoding="utf-8")
             for p in sorted((BUILD / "rosidl_adapter" / PACKAGE).rglob("*.idl"))]
    parse = parse_cache.cached(parser.parse_idl_string, tmp_path)
    for text in texts:
        fresh = _tree(parser.parse_idl_string(text))
        assert _tree(parse(text)) == fresh              # a miss: parsed and stored
        assert _tree(parse(text)) == fresh              # a hit: loaded
    assert len(list(tmp_path.glob("*.pickle"))) == len(set(texts))
    assert not list(tmp_path.glob(".*"))                # no scratch file left behind


def test_inert_without_its_variable(runs, tmp_path):
    probe = ("import rosidl_parser.parser as p; "
             "print(hasattr(p.parse_idl_string, '__wrapped__'))")
    env = runs.environment(tmp_path)
    on = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True,
                        text=True, timeout=60)
    del env[runs.CACHE_VARIABLE]
    off = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True,
                         text=True, timeout=60)
    assert (on.stdout.strip(), off.stdout.strip()) == ("True", "False"), (on, off)
