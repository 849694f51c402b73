"""Running rosidl's generators of a built interface package again, outside CMake: what
``./kr6 bench setup`` times and ``test/test/test_rosidl_parse_cache.py`` compares.

Each generator reads the arguments file ``./kr6 setup``'s build wrote
(``build/<package>/<generator>__arguments.json``), with its output directory moved.
Import it with this directory on ``sys.path`` (it imports :mod:`sitecustomize`
from there, which does nothing without its variable).
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
from pathlib import Path

from sitecustomize import CACHE_VARIABLE        # the parse cache (this directory's)

#: This directory: on ``PYTHONPATH``, the generators load the cache.
CACHE_MODULE_DIR = Path(__file__).resolve().parent
#: Every generator ``./kr6 setup`` runs, in build order (the type description generator
#: first: it fills the parse cache), with its extra arguments.
GENERATORS = {
    "rosidl_generator_type_description": [],
    "rosidl_generator_c": [],
    "rosidl_typesupport_c": ["--typesupports", "rosidl_typesupport_fastrtps_c",
                             "rosidl_typesupport_introspection_c"],
    "rosidl_typesupport_fastrtps_c": [],
    "rosidl_typesupport_introspection_c": [],
    "rosidl_generator_py": ["--typesupport-impls",
                            "rosidl_typesupport_fastrtps_c;rosidl_typesupport_introspection_c;"
                            "rosidl_typesupport_c"],
}


def environment(cache_dir: Path | None, first_on_path: Path | None = None) -> dict[str, str]:
    """This process's environment with one ``PYTHONHASHSEED`` (rosidl_generator_c orders
    some includes by a set), the parse cache in ``cache_dir`` (None: no cache) and
    ``first_on_path`` (e.g. another empy) ahead of everything on ``PYTHONPATH``."""
    env = dict(os.environ, PYTHONHASHSEED="0")
    env.pop(CACHE_VARIABLE, None)
    path = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    if cache_dir is not None:
        path.insert(0, str(CACHE_MODULE_DIR))
        env[CACHE_VARIABLE] = str(cache_dir)
    if first_on_path is not None:
        path.insert(0, str(first_on_path))
    env["PYTHONPATH"] = os.pathsep.join(path)
    return env


def run_generators(build: Path, out: Path, env: dict[str, str],
                   generators: dict[str, list[str]] = GENERATORS
                   ) -> tuple[dict[str, float], dict[str, bytes]]:
    """Run ``generators`` of the package built in ``build`` into ``out`` with ``env``:
    (generator -> CPU seconds, relative path -> bytes of every file they wrote).

    Raises RuntimeError with the generator's stderr if one fails.
    """
    cpu: dict[str, float] = {}
    for generator, extra in generators.items():
        arguments = json.loads((build / f"{generator}__arguments.json").read_text())
        arguments["output_dir"] = str(out / generator)
        arguments_file = out / f"{generator}.json"
        arguments_file.parent.mkdir(parents=True, exist_ok=True)
        arguments_file.write_text(json.dumps(arguments))
        script = Path(sys.prefix) / "lib" / generator / generator
        before = _children_cpu_s()
        result = subprocess.run([sys.executable, str(script), "--generator-arguments-file",
                                 str(arguments_file), *extra], env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                text=True, timeout=600)
        cpu[generator] = _children_cpu_s() - before
        if result.returncode != 0:
            raise RuntimeError(f"{generator} failed: {result.stderr}")
    files = {str(p.relative_to(out)): p.read_bytes()
             for p in sorted(out.rglob("*")) if p.is_file() and p.parent != out}
    return cpu, files


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime

