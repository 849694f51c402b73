"""RAPID-like robot programs (YAML) → motion segments of the motion core.

A program file (see ``programs/milling_b7.yaml``) names its tool, its start joints and
routines of steps ``[MoveL, target, speed, zone]``, ``[MoveJ, target, speed, zone]``
and ``[MoveC, via, target, speed, zone]``; ``main`` lists the routines in order.
Speed words: ``vmax`` (the model's limits) or ``vN`` (N mm/s of TCP speed, RAPID
speeddata; for MoveJ it scales the joint speeds as ARTE does, N / 6000 — 6000 mm/s
being v6000, RAPID's fastest ordinary speeddata — capped at 1). Zone words: ``fine``
(exact stop) or ``zN`` (corner blending radius N mm). Targets are tool0 positions in
base_link (m) with the orientation of the flange at ``orientation_from_joints_deg``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from kr6_kinematics.kinematics import Kinematics
from kr6_kinematics.motion import MotionSegment

#: ARTE's obtain_joint_speed: joint speed fraction = N / 6000 for speeddata vN.
ARTE_JOINT_SPEED_DIVISOR = 6000.0


class ProgramError(ValueError):
    """A program file is malformed; the message names the routine and step."""


@dataclass(frozen=True)
class ProgramStep:
    """One step as written: instruction, routine, index and its motion segment."""

    routine: str
    index: int
    instruction: str
    zone: str
    segment: MotionSegment


@dataclass(frozen=True)
class Program:
    """A loaded program: ``start_joints`` (6,) rad, ``steps`` in execution order."""

    name: str
    tool: str
    start_joints: np.ndarray
    steps: tuple[ProgramStep, ...]

    @property
    def segments(self) -> list[MotionSegment]:
        return [step.segment for step in self.steps]


def program_path(name: str = "milling_b7") -> Path:
    """Path of a program shipped with kr6_kinematics."""
    return Path(str(resources.files("kr6_kinematics") / "programs" / f"{name}.yaml"))


def _speed(word: str, where: str) -> tuple[float, float]:
    """(cartesian_velocity m/s (0 = limit), joint velocity_scaling (0 = 1))."""
    if word == "vmax":
        return 0.0, 0.0
    match = re.fullmatch(r"v(\d+(?:\.\d+)?)", word)
    if not match:
        raise ProgramError(f"{where}: speed '{word}' is not vmax or vN (mm/s)")
    mm_s = float(match.group(1))
    if mm_s <= 0:
        raise ProgramError(f"{where}: speed '{word}' must be positive")
    return mm_s / 1000.0, min(1.0, mm_s / ARTE_JOINT_SPEED_DIVISOR)


def _zone(word: str, where: str) -> float:
    if word == "fine":
        return 0.0
    match = re.fullmatch(r"z(\d+(?:\.\d+)?)", word)
    if not match:
        raise ProgramError(f"{where}: zone '{word}' is not fine or zN (mm)")
    return float(match.group(1)) / 1000.0


def _point(points: dict[str, Any], name: Any, where: str) -> np.ndarray:
    if name not in points:
        raise ProgramError(f"{where}: unknown target '{name}' (known: {', '.join(points)})")
    p = np.array(points[name], dtype=float)
    if p.shape != (3,) or not np.isfinite(p).all():
        raise ProgramError(f"{where}: target '{name}' is not 3 finite numbers (m)")
    return p


def load_program(path: str | Path | None = None) -> Program:
    """Load and validate a program file (default: the thesis's B7 milling program)."""
    file = Path(path) if path is not None else program_path()
    try:
        tree = yaml.safe_load(file.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ProgramError(f"{file}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise ProgramError(f"{file}: not valid YAML ({exc})") from None
    if not isinstance(tree, dict):
        raise ProgramError(f"{file}: expected a mapping")
    for key in ("tool", "start_joints_deg", "orientation_from_joints_deg", "routines", "main"):
        if key not in tree:
            raise ProgramError(f"{file}: '{key}' missing")
    kin = Kinematics()
    start = np.deg2rad(np.array(tree["start_joints_deg"], dtype=float))
    orientation_q = np.deg2rad(np.array(tree["orientation_from_joints_deg"], dtype=float))
    if start.shape != (6,) or orientation_q.shape != (6,):
        raise ProgramError(f"{file}: start_joints_deg and orientation_from_joints_deg need "
                           f"6 values")
    R_BT = kin.forward_kinematics(orientation_q, "flange")[:3, :3]
    steps: list[ProgramStep] = []
    for routine in tree["main"]:
        if routine not in tree["routines"]:
            raise ProgramError(f"main: unknown routine '{routine}'")
        body = tree["routines"][routine]
        points = body.get("points", {})
        for k, step in enumerate(body.get("steps", [])):
            where = f"{routine} step {k + 1}"
            if not isinstance(step, list) or not step:
                raise ProgramError(f"{where}: expected [instruction, ...]")
            instruction = step[0]
            arity = {"MoveL": 4, "MoveJ": 4, "MoveC": 5}.get(instruction)
            if arity is None:
                raise ProgramError(f"{where}: unknown instruction '{instruction}'")
            if len(step) != arity:
                raise ProgramError(f"{where}: {instruction} takes {arity - 1} arguments")
            speed_word, zone_word = step[-2], step[-1]
            cartesian_v, joint_scaling = _speed(str(speed_word), where)
            blend = _zone(str(zone_word), where)
            X = np.eye(4)
            X[:3, :3] = R_BT
            X[:3, 3] = _point(points, step[-3], where)
            if instruction == "MoveJ":
                segment = MotionSegment.ptp(X_BT=X, velocity_scaling=joint_scaling,
                                            blend_radius=blend)
            elif instruction == "MoveL":
                segment = MotionSegment.lin(X, cartesian_velocity=cartesian_v,
                                            blend_radius=blend)
            else:
                segment = MotionSegment.circ(_point(points, step[1], where), X,
                                             cartesian_velocity=cartesian_v,
                                             blend_radius=blend)
            steps.append(ProgramStep(routine, k + 1, instruction, str(zone_word), segment))
    if not steps:
        raise ProgramError(f"{file}: the program has no steps")
    return Program(str(tree.get("name", file.stem)), str(tree["tool"]), start, tuple(steps))
