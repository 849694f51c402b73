"""Recursive Newton-Euler inverse dynamics written out in DH frames (thesis §2.11, §3.9).

The reference the Pinocchio fast path is tested against. It is the Luh-Walker-Paul
recursion the ARTE ``inversedynamic`` function implements (thesis §4.13), with every
vector of link i expressed in its standard DH frame i (thesis eq. 3.3):

forward, i = 1..6, with ``z = [0, 0, 1]``, ``R_i = R_{i-1,i}`` and
``p_i = R_i^T p_{i-1,i} = [a_i, d_i sin(alpha_i), d_i cos(alpha_i)]``::

    w_i   = R_i^T (w_{i-1} + z v_i)
    dw_i  = R_i^T (dw_{i-1} + z a_i + w_{i-1} x z v_i)
    dv_i  = dw_i x p_i + w_i x (w_i x p_i) + R_i^T dv_{i-1},     dv_0 = -gravity
    dvc_i = dw_i x s_i + w_i x (w_i x s_i) + dv_i                (s_i: centre of mass)

backward, i = 6..1, with ``F_i = m_i dvc_i`` and ``N_i = I_i dw_i + w_i x (I_i w_i)``
(``I_i`` about the centre of mass)::

    f_i = R_{i+1} f_{i+1} + F_i
    n_i = R_{i+1} n_{i+1} + p_i x (R_{i+1} f_{i+1}) + (p_i + s_i) x F_i + N_i
    tau_i = n_i . (R_i^T z) + armature_i a_i + tau_f,i(v_i)

``f_i, n_i`` are the force and moment link i-1 exerts on link i (moment about origin
i-1). The tool wrench w_T = [f; n] the environment exerts at tool0 (base_link axes)
enters as ``f_7 = -R_B6^T f``, ``n_7 = -(R_B6^T n + p_6T x R_B6^T f)`` with ``R_7 = 1``.
"""

from __future__ import annotations

import numpy as np

from kr6_description.dh import dh_transforms
from kr6_description.model import N_JOINTS, RobotModel, Tool
from kr6_dynamics.common import FrictionModel, as_vector

_Z = np.array([0.0, 0.0, 1.0])


def _cross(u: np.ndarray, w: np.ndarray) -> np.ndarray:
    """u x w of two 3-vectors (np.cross is slow on single vectors)."""
    u0, u1, u2 = u.tolist()
    w0, w1, w2 = w.tolist()
    return np.array([u1 * w2 - u2 * w1, u2 * w0 - u0 * w2, u0 * w1 - u1 * w0])


def rne_inverse_dynamics(model: RobotModel, q: np.ndarray, v: np.ndarray, a: np.ndarray,
                         gravity: np.ndarray | None = None, rotor_inertia: bool = True,
                         friction: bool = True, tool_wrench: np.ndarray | None = None,
                         tool: str | Tool | None = None) -> np.ndarray:
    """Joint torques (6,) N*m by the recursive Newton-Euler equations (module docstring).

    ``gravity`` (base_link, m/s^2) defaults to the model's physical gravity;
    ``tool_wrench`` [f; n] (N, N*m) acts at the tool0 origin of ``tool`` (default tool).
    """
    q = as_vector(q, "q")
    v = as_vector(v, "v")
    a = as_vector(a, "a")
    g = as_vector(model.gravity if gravity is None else gravity, "gravity", 3)
    X = dh_transforms(q + model.theta_offset, model.d, model.a, model.alpha)
    R = X[:, :3, :3]
    p = np.einsum("kji,kj->ki", R, X[:, :3, 3])
    s = model.com
    w = np.zeros(3)
    dw = np.zeros(3)
    dv = -g
    F = np.empty((N_JOINTS, 3))
    N = np.empty((N_JOINTS, 3))
    for i in range(N_JOINTS):
        Rt = R[i].T
        w_next = Rt @ (w + _Z * v[i])
        dw = Rt @ (dw + _Z * a[i] + _cross(w, _Z * v[i]))
        w = w_next
        dv = _cross(dw, p[i]) + _cross(w, _cross(w, p[i])) + Rt @ dv
        dvc = _cross(dw, s[i]) + _cross(w, _cross(w, s[i])) + dv
        F[i] = model.masses[i] * dvc
        I = model.inertia[i]
        N[i] = I @ dw + _cross(w, I @ w)
    f = np.zeros(3)
    n = np.zeros(3)
    if tool_wrench is not None:
        wrench = as_vector(tool_wrench, "tool_wrench")
        tool_obj = tool if isinstance(tool, Tool) else model.tool(tool)
        p_6T = tool_obj.X_FT[:3, 3]
        R_B6 = np.linalg.multi_dot(list(R))
        f_6 = R_B6.T @ wrench[:3]
        f = -f_6
        n = -(R_B6.T @ wrench[3:] + _cross(p_6T, f_6))
    R_next = np.eye(3)
    tau = np.empty(N_JOINTS)
    for i in reversed(range(N_JOINTS)):
        f_child = R_next @ f
        n = R_next @ n + _cross(p[i], f_child) + _cross(p[i] + s[i], F[i]) + N[i]
        f = f_child + F[i]
        tau[i] = n @ R[i][2, :]
        R_next = R[i]
    if rotor_inertia:
        tau += model.armature * a
    if friction:
        tau += FrictionModel.from_model(model).torques(v)
    return tau
