"""Load and validate the KR 6-2 parameter file into an immutable robot model.

The parameter file (``params/kr6_2.yaml``) is the single source of truth: the DH
chain, the URDF and the Pinocchio model are all derived from the :class:`RobotModel`
returned here. Everything is converted to SI units (m, rad, kg, kg*m^2, s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Callable, Generic, Mapping, TypeVar

import numpy as np
import yaml

from kr6_description.poses import UNIT_QUATERNION_TOLERANCE, rotation_from_quaternion

FORMAT = "kr6_robot_parameters/1"
N_JOINTS = 6

_ANGLE_UNITS = {"deg": math.pi / 180.0, "rad": 1.0}
_ANGULAR_RATE_UNITS = {"deg/s": math.pi / 180.0, "rad/s": 1.0}


class ParameterFileError(ValueError):
    """The parameter file is malformed or inconsistent; the message names the field."""


def default_parameter_file() -> Path:
    """Path of the shipped KR 6-2 parameter file."""
    return Path(str(resources.files("kr6_description") / "params" / "kr6_2.yaml"))


def _frozen(values: Any, shape: tuple[int, ...]) -> np.ndarray:
    array = np.array(values, dtype=float).reshape(shape)
    array.setflags(write=False)
    return array


@dataclass(frozen=True)
class Tool:
    """A tool mounted on the flange: ``X_FT`` is the pose of the TCP in the flange frame."""

    name: str
    X_FT: np.ndarray


@dataclass(frozen=True)
class RobotModel:
    """Immutable, validated KR 6-2 model in SI units.

    DH is standard (Denavit-Hartenberg, thesis eq. 3.3):
    ``X_{i-1,i} = Rz(q_i + theta_offset_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``; frame 6 is the
    flange. Centres of mass ``com[i]`` are in DH frame i+1 (m); ``inertia[i]`` is the
    3x3 tensor about that centre of mass, axes parallel to the same DH frame (kg*m^2).
    Limits are joint-side: ``q_min/q_max`` (rad), ``v_max`` (rad/s), ``a_max`` (rad/s^2),
    ``j_max`` (rad/s^3), ``tau_max`` (N*m).
    """

    name: str
    joint_names: tuple[str, ...]
    link_names: tuple[str, ...]
    base_frame: str
    flange_frame: str
    tool_frame: str
    theta_offset: np.ndarray
    d: np.ndarray
    a: np.ndarray
    alpha: np.ndarray
    q_min: np.ndarray
    q_max: np.ndarray
    v_max: np.ndarray
    a_max: np.ndarray
    j_max: np.ndarray
    tau_max: np.ndarray
    cartesian_v_max: float
    gravity: np.ndarray
    masses: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    gear_ratio: np.ndarray
    rotor_inertia: np.ndarray
    viscous_friction: np.ndarray
    coulomb_friction: np.ndarray
    tools: Mapping[str, Tool] = field(repr=False)
    default_tool: str = "none"
    source: str = ""

    @property
    def armature(self) -> np.ndarray:
        """Rotor inertia reflected to the joint side, G^2 * J_rotor (kg*m^2)."""
        return self.gear_ratio**2 * self.rotor_inertia

    @property
    def frame_names(self) -> tuple[str, ...]:
        """Every frame FK can be asked for: links, flange and tool."""
        return (self.base_frame, *self.link_names, self.flange_frame, self.tool_frame)

    def tool(self, name: str | None = None) -> Tool:
        """The named tool (default tool if None); raises KeyError naming the choices."""
        key = self.default_tool if name is None else name
        if key not in self.tools:
            raise KeyError(f"unknown tool '{key}' (known: {', '.join(sorted(self.tools))})")
        return self.tools[key]

    def within_limits(self, q: np.ndarray, tol: float = 0.0) -> np.ndarray:
        """True where every joint of ``q`` (..., 6) lies within its position limits."""
        q = np.asarray(q, dtype=float)
        return np.all((q >= self.q_min - tol) & (q <= self.q_max + tol), axis=-1)


def _get(tree: Mapping[str, Any], path: str) -> Any:
    node: Any = tree
    walked = []
    for key in path.split("."):
        walked.append(key)
        if not isinstance(node, Mapping) or key not in node:
            raise ParameterFileError(f"{'.'.join(walked)}: missing")
        node = node[key]
    return node


def _quantity(tree: Mapping[str, Any], path: str, units: Mapping[str, float],
              shape: tuple[int, ...]) -> np.ndarray:
    entry = _get(tree, path)
    if not isinstance(entry, Mapping) or "value" not in entry:
        raise ParameterFileError(f"{path}: expected a mapping with 'value', 'unit' and 'source'")
    for key in ("unit", "source"):
        if key not in entry:
            raise ParameterFileError(f"{path}.{key}: missing")
    unit = str(entry["unit"])
    if unit not in units:
        raise ParameterFileError(f"{path}.unit: '{unit}' is not one of {sorted(units)}")
    try:
        value = np.array(entry["value"], dtype=float)
    except (TypeError, ValueError) as exc:
        raise ParameterFileError(f"{path}.value: not numeric ({exc})") from None
    if value.shape != shape:
        raise ParameterFileError(f"{path}.value: expected shape {shape}, got {value.shape}")
    if not np.all(np.isfinite(value)):
        raise ParameterFileError(f"{path}.value: contains NaN or infinity")
    return _frozen(value * units[unit], shape)


def _names(tree: Mapping[str, Any], path: str, count: int) -> tuple[str, ...]:
    names = _get(tree, path)
    if not isinstance(names, list) or len(names) != count or not all(
            isinstance(n, str) and n for n in names):
        raise ParameterFileError(f"{path}: expected {count} non-empty names, got {names!r}")
    if len(set(names)) != count:
        raise ParameterFileError(f"{path}: names are not unique")
    return tuple(names)


def _inertia_tensor(row: np.ndarray) -> np.ndarray:
    ixx, iyy, izz, ixy, iyz, ixz = row
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def _tools(tree: Mapping[str, Any]) -> tuple[dict[str, Tool], str]:
    section = _get(tree, "tools")
    if not isinstance(section, Mapping):
        raise ParameterFileError("tools: expected a mapping")
    default = section.get("default")
    tools: dict[str, Tool] = {}
    for name in section:
        if name == "default":
            continue
        p = _quantity(tree, f"tools.{name}.translation", {"m": 1.0}, (3,))
        quat = _quantity(tree, f"tools.{name}.quaternion_xyzw", {"1": 1.0}, (4,))
        norm = float(np.linalg.norm(quat))
        if abs(norm - 1.0) > UNIT_QUATERNION_TOLERANCE:
            raise ParameterFileError(
                f"tools.{name}.quaternion_xyzw: norm is {norm:.12g}, expected 1")
        X_FT = np.eye(4)
        X_FT[:3, :3] = rotation_from_quaternion(quat)
        X_FT[:3, 3] = p
        X_FT.setflags(write=False)
        tools[name] = Tool(name=name, X_FT=X_FT)
    if not tools:
        raise ParameterFileError("tools: no tool defined")
    if default not in tools:
        raise ParameterFileError(
            f"tools.default: '{default}' is not a defined tool ({', '.join(sorted(tools))})")
    return tools, str(default)


def model_from_dict(tree: Mapping[str, Any], source: str = "<dict>") -> RobotModel:
    """Validate a parsed parameter tree and build the :class:`RobotModel`."""
    if not isinstance(tree, Mapping):
        raise ParameterFileError("file: expected a mapping at the top level")
    fmt = tree.get("format")
    if fmt != FORMAT:
        raise ParameterFileError(f"format: expected '{FORMAT}', got {fmt!r}")
    n = (N_JOINTS,)
    convention = _get(tree, "dh.convention")
    if convention != "standard":
        raise ParameterFileError(f"dh.convention: only 'standard' is supported, got {convention!r}")
    q_min = _quantity(tree, "limits.position_min", _ANGLE_UNITS, n)
    q_max = _quantity(tree, "limits.position_max", _ANGLE_UNITS, n)
    bad = np.flatnonzero(q_min >= q_max)
    if bad.size:
        raise ParameterFileError(
            f"limits.position_min: joint {bad[0] + 1} minimum is not below its maximum")
    v_max = _quantity(tree, "limits.velocity", _ANGULAR_RATE_UNITS, n)
    t_acc = float(_quantity(tree, "limits.acceleration_time", {"s": 1.0}, ()))
    t_jerk = float(_quantity(tree, "limits.jerk_time", {"s": 1.0}, ()))
    tau_max = _quantity(tree, "limits.effort", {"N*m": 1.0}, n)
    cart_v = float(_quantity(tree, "limits.cartesian_velocity", {"m/s": 1.0}, ()))
    positive = {"limits.velocity": v_max, "limits.effort": tau_max,
                "limits.acceleration_time": np.array([t_acc]),
                "limits.jerk_time": np.array([t_jerk]),
                "limits.cartesian_velocity": np.array([cart_v])}
    masses = _quantity(tree, "dynamics.masses", {"kg": 1.0}, n)
    positive["dynamics.masses"] = masses
    gear = _quantity(tree, "drives.gear_ratio", {"1": 1.0}, n)
    positive["drives.gear_ratio"] = gear
    for path, values in positive.items():
        if np.any(values <= 0):
            raise ParameterFileError(f"{path}.value: every value must be positive")
    inertia_rows = _quantity(tree, "dynamics.inertia", {"kg*m^2": 1.0}, (N_JOINTS, 6))
    inertia = np.array([_inertia_tensor(row) for row in inertia_rows])
    for i, tensor in enumerate(inertia):
        if np.min(np.linalg.eigvalsh(tensor)) < 0:
            raise ParameterFileError(
                f"dynamics.inertia.value: link {i + 1} tensor is not positive semi-definite")
    inertia.setflags(write=False)
    rotor = _quantity(tree, "drives.rotor_inertia", {"kg*m^2": 1.0}, n)
    viscous = _quantity(tree, "drives.viscous_friction", {"N*m*s/rad": 1.0}, n)
    coulomb = _quantity(tree, "drives.coulomb_friction", {"N*m": 1.0}, n)
    for path, values in {"drives.rotor_inertia": rotor, "drives.viscous_friction": viscous,
                         "drives.coulomb_friction": coulomb}.items():
        if np.any(values < 0):
            raise ParameterFileError(f"{path}.value: values must not be negative")
    tools, default_tool = _tools(tree)
    a_max = _frozen(v_max / t_acc, n)
    return RobotModel(
        name=str(tree.get("name", "")),
        joint_names=_names(tree, "joints.names", N_JOINTS),
        link_names=_names(tree, "links.names", N_JOINTS),
        base_frame=str(_get(tree, "links.base")),
        flange_frame=str(_get(tree, "links.flange")),
        tool_frame=str(_get(tree, "links.tool")),
        theta_offset=_quantity(tree, "dh.theta_offset", _ANGLE_UNITS, n),
        d=_quantity(tree, "dh.d", {"m": 1.0}, n),
        a=_quantity(tree, "dh.a", {"m": 1.0}, n),
        alpha=_quantity(tree, "dh.alpha", _ANGLE_UNITS, n),
        q_min=q_min,
        q_max=q_max,
        v_max=v_max,
        a_max=a_max,
        j_max=_frozen(a_max / t_jerk, n),
        tau_max=tau_max,
        cartesian_v_max=cart_v,
        gravity=_quantity(tree, "dynamics.gravity", {"m/s^2": 1.0}, (3,)),
        masses=masses,
        com=_quantity(tree, "dynamics.com", {"m": 1.0}, (N_JOINTS, 3)),
        inertia=inertia,
        gear_ratio=gear,
        rotor_inertia=rotor,
        viscous_friction=viscous,
        coulomb_friction=coulomb,
        tools=tools,
        default_tool=default_tool,
        source=source,
    )


def load_model(path: str | Path | None = None) -> RobotModel:
    """Load the robot model from a parameter file (default: the shipped KR 6-2 file).

    Raises :class:`ParameterFileError` naming the offending field.
    """
    file = Path(path) if path is not None else default_parameter_file()
    try:
        text = file.read_text(encoding="utf-8")
    except OSError as exc:
        raise ParameterFileError(f"file: cannot read {file}: {exc.strerror}") from None
    try:
        tree = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ParameterFileError(f"file: {file} is not valid YAML: {exc}") from None
    return model_from_dict(tree, source=str(file))


_DEFAULT_MODEL: RobotModel | None = None


def default_model() -> RobotModel:
    """The shipped KR 6-2 model, loaded once and shared (it is immutable)."""
    global _DEFAULT_MODEL
    if _DEFAULT_MODEL is None:
        _DEFAULT_MODEL = load_model()
    return _DEFAULT_MODEL


_Value = TypeVar("_Value")


class PerModelCache(Generic[_Value]):
    """Values derived from a (:class:`RobotModel`, :class:`Tool`) pair, computed once per
    process (models and tools are immutable, so a value never goes stale).

    ``build(model, tool)`` makes the value; :meth:`get` takes the tool as a name, a Tool
    or None (the model's default) and keys by the model object and the tool's name and
    pose (a model holds at most a few tools, and a process a few models).
    """

    def __init__(self, build: Callable[[RobotModel, Tool], _Value]) -> None:
        self._build = build
        self._values: dict[tuple, tuple[RobotModel, _Value]] = {}

    def get(self, model: RobotModel, tool: str | Tool | None = None) -> _Value:
        """The value of ``model`` with ``tool``, built on first use."""
        tool_obj = tool if isinstance(tool, Tool) else model.tool(tool)
        key = (id(model), tool_obj.name, tool_obj.X_FT.tobytes())
        cached = self._values.get(key)
        if cached is None or cached[0] is not model:
            cached = self._values[key] = (model, self._build(model, tool_obj))
        return cached[1]
