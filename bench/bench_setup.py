"""``./kr6 bench setup [--install] [--fresh-clone]``: what ``./kr6 setup`` costs, with the
baseline measured in the same run.

* Always: the rosidl generators of moveit_msgs (the largest vendored package; setup's
  critical path runs through it), CPU seconds of each generator process, upstream's way
  (the empy 4.2.1 the wheels pull in unpinned, every generator parsing every IDL) against
  kr6's (empy 3.3.4 pinned in requirements.txt, the parse cache of
  ``compat/rosidl_parse_cache`` starting cold as in a fresh build), and the generated
  files of both compared byte for byte (one ``PYTHONHASHSEED``: rosidl_generator_c
  orders some includes by a set).
* ``--install``: a fresh venv with requirements.txt installed by pip against uv
  (``./kr6 setup``'s way), wall seconds; needs the package registry.
* ``--fresh-clone``: ``./kr6 setup`` of a clone of HEAD, wall seconds: the target of
  the MoveIt issue (under 3 minutes on a fresh machine).
"""

from __future__ import annotations

import argparse
import importlib
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import ModuleType

from bench_kinematics_core import Measurement

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "moveit_msgs"
UPSTREAM_EMPY = "empy==4.2.1"
INSTALLER = "uv==0.13.8"
SETUP_TARGET_S = 180.0


def _generator_runs() -> ModuleType:
    """compat/rosidl_parse_cache/generator_runs.py (imported from its directory)."""
    directory = str(ROOT / "compat" / "rosidl_parse_cache")
    if directory not in sys.path:
        sys.path.insert(0, directory)
    return importlib.import_module("generator_runs")


def generators(scratch: Path) -> list[Measurement]:
    upstream_empy = scratch / "empy4"
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-cache-dir",
                    "--disable-pip-version-check", "--target", str(upstream_empy),
                    UPSTREAM_EMPY], check=True)
    runs = _generator_runs()
    build = ROOT / "build" / PACKAGE
    upstream_cpu, upstream_files = runs.run_generators(
        build, scratch / "upstream", runs.environment(None, first_on_path=upstream_empy))
    kr6_cpu, kr6_files = runs.run_generators(
        build, scratch / "kr6", runs.environment(scratch / "parse-cache"))
    rows = []
    for generator in runs.GENERATORS:
        rows.append(Measurement(f"{generator} (upstream)", upstream_cpu[generator], "s CPU"))
        rows.append(Measurement("  kr6 (empy 3, parse cache)", kr6_cpu[generator], "s CPU"))
    upstream_total, kr6_total = sum(upstream_cpu.values()), sum(kr6_cpu.values())
    identical = upstream_files == kr6_files
    rows += [
        Measurement(f"all generators of {PACKAGE} (upstream)", upstream_total, "s CPU"),
        Measurement("  kr6", kr6_total, "s CPU"),
        Measurement("  ratio kr6 / upstream", kr6_total / upstream_total, "x"),
        Measurement("generated files, identical", len(kr6_files), "files",
                    f"== {len(upstream_files)}", identical),
    ]
    return rows


def _timed(command: list[str], **kwargs) -> float:
    start = time.monotonic()
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL, **kwargs)
    return time.monotonic() - start


def install(scratch: Path) -> list[Measurement]:
    requirements = str(ROOT / "requirements.txt")
    python = sys.executable
    pip_venv, uv_venv = scratch / "pip-venv", scratch / "uv-venv"
    pip_s = _timed([python, "-m", "venv", str(pip_venv)]) + _timed(
        [str(pip_venv / "bin" / "python"), "-m", "pip", "install", "-q", "--no-cache-dir",
         "--disable-pip-version-check", "-r", requirements])
    uv_python = str(uv_venv / "bin" / "python")
    uv_s = _timed([python, "-m", "venv", str(uv_venv)]) + _timed(
        [uv_python, "-m", "pip", "install", "-q", "--disable-pip-version-check",
         INSTALLER]) + _timed(
        [uv_python, "-m", "uv", "pip", "install", "-q", "--no-cache", "--compile-bytecode",
         "--python", uv_python, "-r", requirements])
    return [Measurement("venv + requirements by pip (baseline)", pip_s, "s"),
            Measurement("venv + requirements by uv (./kr6 setup)", uv_s, "s"),
            Measurement("  ratio uv / pip", uv_s / pip_s, "x")]


def fresh_clone(scratch: Path) -> list[Measurement]:
    clone = scratch / "clone"
    subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
    # The environment of a new shell: none of this workspace's (a fresh machine has none).
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("AMENT_", "COLCON_", "CMAKE_PREFIX", "_ROS_WHEELS"))
           and k not in ("VIRTUAL_ENV", "PYTHONPATH", "LD_LIBRARY_PATH")}
    env["PATH"] = os.pathsep.join(p for p in env.get("PATH", "").split(os.pathsep)
                                  if not p.startswith(str(ROOT)))
    seconds = _timed([str(clone / "kr6"), "setup"], env=env, stderr=subprocess.DEVNULL)
    return [Measurement("./kr6 setup of a fresh clone", seconds, "s",
                        f"< {SETUP_TARGET_S:g} s", seconds < SETUP_TARGET_S)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--install", action="store_true", help="pip against uv (registry)")
    parser.add_argument("--fresh-clone", action="store_true", help="time ./kr6 setup of a clone")
    args = parser.parse_args()
    failed = []
    scratch = Path(tempfile.mkdtemp(prefix="kr6-bench-setup-"))
    try:
        sections = [("rosidl generators of moveit_msgs", generators)]
        if args.install:
            sections.append(("dependency install (fresh venv)", install))
        if args.fresh_clone:
            sections.append(("setup from a fresh clone", fresh_clone))
        for title, run in sections:
            print(f"== {title} ==", flush=True)
            for measurement in run(scratch):
                print(measurement.line(), flush=True)
                if measurement.passed is False:
                    failed.append(measurement.name)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    print("all targets met" if not failed else f"targets missed: {', '.join(failed)}")


if __name__ == "__main__":
    main()
