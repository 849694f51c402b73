"""Generate the KR 6-2 URDF from the parameter file.

URDF links ``link_i`` sit on joint axis i (their z axis is the axis of ``joint_a{i}``);
the standard DH frame i is ``link_i`` composed with ``Tx(a_i) Rx(alpha_i)``. The chain
regroups the thesis's product (eq. 4.1) as
``X_B6 = [Tz(d1) Rz(q1+o1)] [Tx(a1) Rx(al1) Tz(d2) Rz(q2+o2)] ... [Tx(a6) Rx(al6)]``,
so the URDF reproduces the DH chain exactly; ``flange`` is DH frame 6 and
``tool0 = flange * X_FT`` of the chosen tool. Every tool of the parameter file is also a
frame of its own name fixed to the flange (``flange * X_FT`` of that tool), so each TCP
is on ``/tf_static`` whichever tool ``tool0`` stands for.
"""

from __future__ import annotations

from dataclasses import dataclass
from xml.sax.saxutils import escape

import numpy as np

from kr6_description.model import PerModelCache, RobotModel, Tool
from kr6_description.poses import rotation_x, rotation_z, rpy_from_rotation

#: Radii (m) of the link envelopes: an approximation of the KR 6-2's outline sized to its
#: DH lengths (no CAD data), one cylinder per rigid part, few parts (each pair of parts
#: costs a collision query).
_RADIUS = {"base": 0.18, "carousel": 0.16, "shoulder": 0.12, "upper_arm": 0.08,
           "forearm": 0.08, "forearm_tube": 0.06, "wrist": 0.06, "flange": 0.04,
           "tool": 0.04}
#: Height (m) of the fixed foot above the floor; the carousel (link_1) starts there.
_BASE_HEIGHT = 0.25
#: Half width (m) of the A2 shoulder housing along A2, either side of the arm plane.
_SHOULDER_HALF_WIDTH = 0.12
#: link_3's forearm housing runs along A4 from this far (m) behind the elbow (the A3
#: gearbox and the wrist drives) to the A4 bearing, this far (m) ahead of it; link_4's
#: tube runs on to the wrist fork, which leaves this gap (m) before the wrist centre.
_FOREARM_BACK = 0.12
_FOREARM_BEARING = 0.30
_WRIST_FORK = 0.11
#: The wrist (link_5) reaches this far (m) behind the wrist centre, along the flange axis.
_WRIST_BACK = 0.04
#: Thickness (m) of the flange disc (link_6); the wrist housing ends where it starts.
_FLANGE_THICKNESS = 0.02


def _num(x: float) -> str:
    return repr(float(x)) if x != 0 else "0"


def _origin(p: np.ndarray, R: np.ndarray) -> str:
    xyz = " ".join(_num(v) for v in p)
    rpy = " ".join(_num(v) for v in rpy_from_rotation(R))
    return f'<origin xyz="{xyz}" rpy="{rpy}"/>'


def joint_origins(model: RobotModel) -> list[tuple[np.ndarray, np.ndarray]]:
    """(p, R) of each revolute joint's origin in its parent URDF link (before rotation)."""
    origins = []
    for i in range(6):
        if i == 0:
            p, R_prev = np.zeros(3), np.eye(3)
        else:
            p, R_prev = np.array([model.a[i - 1], 0.0, 0.0]), rotation_x(model.alpha[i - 1])
        p = p + R_prev @ np.array([0.0, 0.0, model.d[i]])
        origins.append((p, R_prev @ rotation_z(model.theta_offset[i])))
    return origins


@dataclass(frozen=True)
class Cylinder:
    """A collision/visual cylinder of a link: axis from ``p0`` to ``p1`` (3,) m in the
    link's frame, ``radius`` m."""

    p0: np.ndarray
    p1: np.ndarray
    radius: float

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.p1 - self.p0))

    def urdf(self) -> str:
        """``<origin/><geometry>`` of the cylinder (URDF cylinders lie along their z)."""
        z = (self.p1 - self.p0) / self.length
        x = np.cross([0.0, 1.0, 0.0], z) if abs(z[1]) < 0.9 else np.cross(z, [1.0, 0.0, 0.0])
        x /= np.linalg.norm(x)
        R = np.column_stack([x, np.cross(z, x), z])
        return (f'{_origin((self.p0 + self.p1) / 2, R)}<geometry><cylinder radius='
                f'"{_num(self.radius)}" length="{_num(self.length)}"/></geometry>')


def link_envelopes(model: RobotModel, tool: str | Tool | None = None
                   ) -> dict[str, list[Cylinder]]:
    """Cylinders of each link with geometry, in that link's frame (URDF link names).

    Derived from the DH chain: the foot and the carousel about A1, the shoulder housing
    on A2, the upper arm from A2 to A3, the forearm along A4 (link_3's housing from
    behind A3 to the A4 bearing, link_4's tube from there to the wrist fork), the wrist
    (A5 and the A6 housing) along the flange axis up to the flange disc (link_6), and
    the mounted tool (on ``tool0``) from its TCP back to the flange; a tool whose TCP
    lies within the flange disc's thickness has none. Every part of link_4 and link_5
    is a solid of revolution about A4 or the flange axis: the flipped wrist
    ``(q4 + pi, -q5, q6 + pi)`` occupies exactly the same space.
    """
    tool_obj = tool if isinstance(tool, Tool) else model.tool(tool)
    r = _RADIUS
    origins = joint_origins(model)
    p2, R2 = origins[1]
    p3 = origins[2][0]
    p4, R4 = origins[3]
    p6, R6 = origins[5]
    foot = np.array([model.a[2], 0.0, 0.0])
    forearm = float(np.linalg.norm(p4 - foot))
    u = (p4 - foot) / forearm
    toward_elbow = R4.T @ (foot - p4) / forearm
    wrist_to_flange = float(np.linalg.norm(p6))
    toward_flange = p6 / wrist_to_flange
    zero, z = np.zeros(3), np.array([0.0, 0.0, 1.0])
    shapes = {
        model.base_frame: [Cylinder(zero, _BASE_HEIGHT * z, r["base"])],
        model.link_names[0]: [
            Cylinder((_BASE_HEIGHT - model.d[0]) * z, zero, r["carousel"]),
            Cylinder(p2 - _SHOULDER_HALF_WIDTH * R2[:, 2], p2 + _SHOULDER_HALF_WIDTH * R2[:, 2],
                     r["shoulder"])],
        model.link_names[1]: [Cylinder(zero, p3, r["upper_arm"])],
        model.link_names[2]: [Cylinder(foot - _FOREARM_BACK * u, foot + _FOREARM_BEARING * u,
                                       r["forearm"])],
        model.link_names[3]: [Cylinder(_WRIST_FORK * toward_elbow,
                                       (forearm - _FOREARM_BEARING) * toward_elbow,
                                       r["forearm_tube"])],
        model.link_names[4]: [Cylinder(-_WRIST_BACK * toward_flange,
                                       (wrist_to_flange - _FLANGE_THICKNESS) * toward_flange,
                                       r["wrist"])],
        model.link_names[5]: [Cylinder(zero, _FLANGE_THICKNESS * (-(R6.T @ toward_flange)),
                                       r["flange"])],
    }
    X_FT = tool_obj.X_FT
    p_TF = -X_FT[:3, :3].T @ X_FT[:3, 3]
    if np.linalg.norm(p_TF) > _FLANGE_THICKNESS:
        shapes[model.tool_frame] = [Cylinder(zero, p_TF, r["tool"])]
    return shapes


def _shapes(name: str, cylinders: list[Cylinder], material: str) -> str:
    """Each cylinder as a visual and an identical collision element."""
    out = []
    for k, cylinder in enumerate(cylinders):
        part = cylinder.urdf()
        out.append(f'    <visual name="{name}_{k}">{part}<material name="{material}"/></visual>')
        out.append(f'    <collision name="{name}_{k}">{part}</collision>')
    return "\n".join(out)


def _fixed_to_flange(model: RobotModel, child: str, X_FT: np.ndarray) -> str:
    """A fixed joint ``flange-<child>`` placing ``child`` at ``X_FT`` in the flange frame."""
    return (f'  <joint name="{model.flange_frame}-{escape(child)}" type="fixed">\n'
            f'    <parent link="{model.flange_frame}"/><child link="{escape(child)}"/>'
            f'{_origin(X_FT[:3, 3], X_FT[:3, :3])}\n  </joint>')


def generate_urdf(model: RobotModel, tool: str | Tool | None = None) -> str:
    """URDF text of the robot, with inertials, limits and primitive visuals/collisions.

    ``tool`` picks the tool0 transform (a name from the parameter file, a Tool, or the
    default tool). Raises ValueError if a tool is named like a link of the robot.
    """
    tool_obj = tool if isinstance(tool, Tool) else model.tool(tool)
    clash = sorted(set(model.tools) & set(model.frame_names))
    if clash:
        raise ValueError(f"tool name(s) {', '.join(clash)} clash with the robot's frames")
    origins = joint_origins(model)
    envelopes = link_envelopes(model, tool_obj)
    links = [f'  <link name="{model.base_frame}">',
             _shapes("base", envelopes[model.base_frame], "kuka_black"), "  </link>"]
    joints = []
    for i in range(6):
        name = model.link_names[i]
        parent = model.base_frame if i == 0 else model.link_names[i - 1]
        R_dh = rotation_x(model.alpha[i])
        p_dh = np.array([model.a[i], 0.0, 0.0])
        p_com = p_dh + R_dh @ model.com[i]
        I = model.inertia[i]
        inertial = (f'    <inertial>{_origin(p_com, R_dh)}<mass value="{_num(model.masses[i])}"/>'
                    f'<inertia ixx="{_num(I[0, 0])}" ixy="{_num(I[0, 1])}" '
                    f'ixz="{_num(I[0, 2])}" iyy="{_num(I[1, 1])}" iyz="{_num(I[1, 2])}" '
                    f'izz="{_num(I[2, 2])}"/></inertial>')
        shapes = _shapes(name, envelopes[name], "kuka_orange")
        links += [f'  <link name="{name}">', inertial, shapes, "  </link>"]
        p, R = origins[i]
        joints.append(
            f'  <joint name="{model.joint_names[i]}" type="revolute">\n'
            f'    <parent link="{parent}"/><child link="{name}"/>\n'
            f'    {_origin(p, R)}<axis xyz="0 0 1"/>\n'
            f'    <limit lower="{_num(model.q_min[i])}" upper="{_num(model.q_max[i])}" '
            f'effort="{_num(model.tau_max[i])}" velocity="{_num(model.v_max[i])}"/>\n'
            f'  </joint>')
    flange_origin = _origin(np.array([model.a[5], 0.0, 0.0]), rotation_x(model.alpha[5]))
    X_FT = tool_obj.X_FT
    tool_shapes = envelopes.get(model.tool_frame)
    links += [f'  <link name="{model.flange_frame}"/>',
              (f'  <link name="{model.tool_frame}">\n'
               f'{_shapes("tool", tool_shapes, "tool_grey")}\n  </link>' if tool_shapes
               else f'  <link name="{model.tool_frame}"/>')]
    joints += [
        f'  <joint name="{model.link_names[5]}-{model.flange_frame}" type="fixed">\n'
        f'    <parent link="{model.link_names[5]}"/><child link="{model.flange_frame}"/>'
        f'{flange_origin}\n  </joint>',
        _fixed_to_flange(model, model.tool_frame, X_FT),
    ]
    for name in sorted(model.tools):
        links.append(f'  <link name="{escape(name)}"/>')
        joints.append(_fixed_to_flange(model, name, model.tools[name].X_FT))
    header = (f'<?xml version="1.0"?>\n<!-- Generated by kr6_description from '
              f'{escape(model.source)}; tool: {escape(tool_obj.name)}. Do not edit. -->\n'
              f'<robot name="kr6_2">\n'
              '  <material name="kuka_orange"><color rgba="1.0 0.4 0.0 1.0"/></material>\n'
              '  <material name="kuka_black"><color rgba="0.1 0.1 0.1 1.0"/></material>\n'
              '  <material name="tool_grey"><color rgba="0.6 0.6 0.6 1.0"/></material>')
    return "\n".join([header, *links, *joints, "</robot>", ""])


_URDF: PerModelCache[str] = PerModelCache(generate_urdf)


def robot_urdf(model: RobotModel, tool: str | Tool | None = None) -> str:
    """:func:`generate_urdf` of ``model`` and ``tool``, generated once per process."""
    return _URDF.get(model, tool)
