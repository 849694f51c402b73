"""Euler-Lagrange equations of motion written out as in the thesis (eq. 3.50-3.69).

``T = D(q) a + h(q, v) + c(q)`` (eq. 3.50) from the homogeneous transforms of the DH
chain, ``A_k = X_{k-1,k}`` (thesis eq. 3.3) and ``0A_k = A_1 ... A_k``; indices are
1-based here as in the thesis, ``Q`` is the derivative operator of a revolute joint::

    U_ij  = d(0A_i)/dq_j = 0A_{j-1} Q j-1A_i                        (j <= i, else 0)
    U_ijk = d(U_ij)/dq_k = 0A_{j-1} Q j-1A_{k-1} Q k-1A_i          (i >= k >= j)
                         = 0A_{k-1} Q k-1A_{j-1} Q j-1A_i          (i >= j >= k)
                         = 0                                       (i < j or i < k)
    D_ik  = sum_{j >= max(i,k)} Tr(U_jk J_j U_ji^T)                          (eq. 3.51)
    h_ikm = sum_{j >= max(i,k,m)} Tr(U_jkm J_j U_ji^T),  h_i = sum h_ikm v_k v_m  (3.54-55)
    c_i   = sum_{j >= i} -m_j g^T U_ji r_j,    g = [gravity; 0],  r_j = [s_j; 1]  (3.56)

(The thesis prints eq. 3.62-3.63 with garbled indices; the form above is the one of
Fu, Gonzalez & Lee that it follows.) ``J_j`` is the pseudo-inertia of eq. 3.52 about
the origin of DH frame j, built from the parameter file's tensor about the centre of
mass by the parallel-axis theorem (:func:`pseudo_inertia`). The zero blocks of U and
U_ijk make the sums over all j equal the thesis's sums from ``max(...)`` to n.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kr6_description.dh import dh_transforms
from kr6_description.model import N_JOINTS, RobotModel, Tool
from kr6_dynamics.common import FrictionModel, as_vector

#: Derivative operator of a revolute joint about z: d(Rz(q))/dq = Q Rz(q).
Q_REVOLUTE = np.array([[0.0, -1.0, 0.0, 0.0],
                       [1.0, 0.0, 0.0, 0.0],
                       [0.0, 0.0, 0.0, 0.0],
                       [0.0, 0.0, 0.0, 0.0]])


@dataclass(frozen=True)
class LagrangeTerms:
    """Thesis eq. 3.50 terms at (q, v): ``D`` (6, 6) kg*m^2 (links only, no armature),
    ``h`` (6,) N*m Coriolis and centrifugal, ``c`` (6,) N*m gravity."""

    D: np.ndarray
    h: np.ndarray
    c: np.ndarray


def pseudo_inertia(mass: float, com: np.ndarray, inertia_com: np.ndarray) -> np.ndarray:
    """Pseudo-inertia J (4, 4) of thesis eq. 3.52 about the origin of the link's frame.

    ``J = integral of [r; 1][r; 1]^T dm``. With the tensor about the origin
    ``I_o = I_c + m (|s|^2 1 - s s^T)`` (parallel axes) the upper-left block has
    ``(-Ixx + Iyy + Izz) / 2`` on the diagonal and the products of inertia
    ``integral of x y dm = -I_o[0, 1]`` off it (the thesis's Ixy is the product, the
    tensor element is its negative); the last row and column are ``[m s; m]``.
    """
    s = np.asarray(com, dtype=float)
    I_o = inertia_com + mass * (s @ s * np.eye(3) - np.outer(s, s))
    J = np.zeros((4, 4))
    J[:3, :3] = 0.5 * np.trace(I_o) * np.eye(3) - I_o
    J[:3, 3] = mass * s
    J[3, :3] = mass * s
    J[3, 3] = mass
    return J


def _chain(model: RobotModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Local transforms A[k] = A_{k+1} and the partial products P[j, i] = jA_i (j <= i)."""
    A = dh_transforms(q + model.theta_offset, model.d, model.a, model.alpha)
    n = N_JOINTS
    P = np.zeros((n + 1, n + 1, 4, 4))
    for j in range(n + 1):
        P[j, j] = np.eye(4)
        for i in range(j + 1, n + 1):
            P[j, i] = P[j, i - 1] @ A[i - 1]
    return A, P


def _u_matrices(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """U[i-1, j-1] = U_ij (6, 6, 4, 4) and U3[i-1, j-1, k-1] = U_ijk (6, 6, 6, 4, 4)."""
    n = N_JOINTS
    Q = Q_REVOLUTE
    U = np.zeros((n, n, 4, 4))
    U3 = np.zeros((n, n, n, 4, 4))
    for i in range(1, n + 1):
        for j in range(1, i + 1):
            U[i - 1, j - 1] = P[0, j - 1] @ Q @ P[j - 1, i]
            for k in range(1, i + 1):
                if k >= j:
                    U3[i - 1, j - 1, k - 1] = P[0, j - 1] @ Q @ P[j - 1, k - 1] @ Q @ P[k - 1, i]
                else:
                    U3[i - 1, j - 1, k - 1] = P[0, k - 1] @ Q @ P[k - 1, j - 1] @ Q @ P[j - 1, i]
    return U, U3


def lagrange_terms(model: RobotModel, q: np.ndarray, v: np.ndarray,
                   gravity: np.ndarray | None = None) -> LagrangeTerms:
    """D(q), h(q, v) and c(q) of thesis eq. 3.51-3.56 (module docstring)."""
    q = as_vector(q, "q")
    v = as_vector(v, "v")
    g = as_vector(model.gravity if gravity is None else gravity, "gravity", 3)
    _, P = _chain(model, q)
    U, U3 = _u_matrices(P)
    J = np.array([pseudo_inertia(model.masses[j], model.com[j], model.inertia[j])
                  for j in range(N_JOINTS)])
    # Tr(A J B^T) = sum_ac (A J)_ac B_ac, summed over links j (zero blocks bound j).
    D = np.einsum("jkab,jbc,jiac->ik", U, J, U)
    H = np.einsum("jkmab,jbc,jiac->ikm", U3, J, U)
    h = np.einsum("ikm,k,m->i", H, v, v)
    g_h = np.append(g, 0.0)
    r = np.column_stack([model.com, np.ones(N_JOINTS)])
    c = np.zeros(N_JOINTS)
    for i in range(N_JOINTS):
        for j in range(i, N_JOINTS):
            c[i] -= model.masses[j] * g_h @ U[j, i] @ r[j]
    return LagrangeTerms(D=D, h=h, c=c)


def tool_jacobian(model: RobotModel, q: np.ndarray, tool: str | Tool | None = None
                  ) -> np.ndarray:
    """Geometric Jacobian (6, 6) of tool0 from the DH chain: [z x (p_T - o); z] per joint.

    Joint j turns about z of DH frame j-1 through its origin o (base_link axes).
    """
    q = as_vector(q, "q")
    tool_obj = tool if isinstance(tool, Tool) else model.tool(tool)
    _, P = _chain(model, q)
    p_BT = (P[0, N_JOINTS] @ tool_obj.X_FT)[:3, 3]
    J = np.zeros((6, N_JOINTS))
    for j in range(N_JOINTS):
        z = P[0, j][:3, 2]
        J[:3, j] = np.cross(z, p_BT - P[0, j][:3, 3])
        J[3:, j] = z
    return J


def lagrange_mass_matrix(model: RobotModel, q: np.ndarray, rotor_inertia: bool = True
                         ) -> np.ndarray:
    """D(q) of eq. 3.51 (6, 6) kg*m^2, plus the armature on the diagonal if asked."""
    D = lagrange_terms(model, q, np.zeros(N_JOINTS)).D
    return D + np.diag(model.armature) if rotor_inertia else D


def lagrange_inverse_dynamics(model: RobotModel, q: np.ndarray, v: np.ndarray,
                              a: np.ndarray, gravity: np.ndarray | None = None,
                              rotor_inertia: bool = True, friction: bool = True,
                              tool_wrench: np.ndarray | None = None,
                              tool: str | Tool | None = None) -> np.ndarray:
    """``T = D a + h + c`` (eq. 3.50) + armature a + friction - J_T^T w_T, N*m (6,).

    ``tool_wrench`` [f; n] (N, N*m) is exerted by the environment at the tool0 origin
    of ``tool``, in base_link axes; ``gravity`` defaults to the model's (m/s^2).
    """
    a = as_vector(a, "a")
    terms = lagrange_terms(model, q, v, gravity)
    tau = terms.D @ a + terms.h + terms.c
    if rotor_inertia:
        tau += model.armature * a
    if friction:
        tau += FrictionModel.from_model(model).torques(as_vector(v, "v"))
    if tool_wrench is not None:
        tau -= tool_jacobian(model, q, tool).T @ as_vector(tool_wrench, "tool_wrench")
    return tau
