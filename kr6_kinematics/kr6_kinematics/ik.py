"""Closed-form inverse kinematics of the KR 6-2 (thesis §3.6), single pose and vectorised.

Geometric solution for a spherical wrist (as ARTE ``inversekinematic_kuka_kr6_2`` and
opw_kinematics do), in DH angles ``t_i = q_i + theta_offset_i``:

1. strip the tool, ``X_BF = X_BT X_FT^-1``; wrist centre ``p_BW = p_BF + d6 z_F``
   (``d6 = -0.115`` m: the centre lies 0.115 m behind the flange along its z axis);
2. shoulder: ``t1 = atan2(y_W, x_W)`` (front) or ``t1 + pi`` (back); in the arm plane
   the wrist centre is ``(u, v) = (+-hypot(x_W, y_W) - a1, d1 - z_W)`` from joint 2;
3. elbow: ``(u, v) = a2 e(t2) + L e(t2 + psi)`` with ``L = hypot(a3, d4)``,
   ``psi = t3 - atan2(d4, a3)``, so ``cos(psi) = (u^2 + v^2 - a2^2 - L^2) / (2 a2 L)``
   and ``t2 = atan2(v, u) - atan2(L sin(psi), a2 + L cos(psi))``;
4. wrist: ``R_36 = R_03^T R_BF = [[. , ., -c4 s5], [., ., -s4 s5], [-s5 c6, -s5 s6, -c5]]``
   gives ``t5 = atan2(+-sqrt(r02^2 + r12^2), -r22)``, ``t4 = atan2(-r12, -r02)``, and t6
   from ``t4 + t6 = atan2(r10 + r01, r00 - r11)`` (or ``t4 - t6`` when c5 < 0), which
   stays accurate next to the wrist singularity. The flipped wrist is
   ``(t4 + pi, -t5, t6 + pi)``.

That gives 8 branches, ``BRANCHES[4 * back + 2 * down + flip]``. "elbow=up" means the
elbow lies above the line from joint 2 to the wrist centre (``sin(psi) > 0`` in front,
``< 0`` at the back); "wrist=noflip" means ``sin(t5) >= 0``.

Singularities: at the wrist singularity (``|sin q5| <= WRIST_SINGULAR_TOLERANCE``) only
``q4 + q6`` is determined: q4 is kept from the seed and the flipped branch (the same
family of configurations) is dropped. At the shoulder singularity (wrist centre within
``SHOULDER_SINGULAR_TOLERANCE`` of the A1 axis) q1 is kept from the seed (front) and
``q1 + pi`` is the back branch. At the elbow singularity both elbow branches coincide
and both are returned.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from math import asin, atan2, cos, sin, sqrt
from itertools import chain
from typing import Sequence

import numpy as np

from kr6_kinematics._ik_kernel import Kernel
from kr6_kinematics.fk import BLOCK, Geometry, compose, flange_from_sincos

#: Branch names, indexed ``4 * back + 2 * down + flip``.
BRANCHES = tuple(f"shoulder={s} elbow={e} wrist={w}" for s in ("front", "back")
                 for e in ("up", "down") for w in ("noflip", "flip"))
#: |sin q5| at or below which the wrist is treated as singular (q4 kept from the seed).
WRIST_SINGULAR_TOLERANCE = 1e-10
#: Distance (m) of the wrist centre from the A1 axis at or below which q1 is kept.
SHOULDER_SINGULAR_TOLERANCE = 1e-10
#: |sin(psi)| below which the result reports the elbow singularity (reporting only).
ELBOW_SINGULAR_TOLERANCE = 1e-6
#: A wrist centre this far (m) beyond the reach is still accepted (projected onto it).
REACH_TOLERANCE = 1e-9
#: Joint values this close (rad) outside a limit count as within and are clamped onto it.
LIMIT_TOLERANCE = 1e-9

_PI = math.pi
_TWO_PI = 2.0 * math.pi


class NoIKSolutionError(ValueError):
    """No joint solution within limits reaches the pose; ``reason`` says why."""

    def __init__(self, reason: str, out_of_reach_by: float = 0.0) -> None:
        super().__init__(reason)
        self.reason = reason
        self.out_of_reach_by = out_of_reach_by


@dataclass(frozen=True, slots=True)
class IKSolution:
    """One joint solution of the inverse kinematics.

    ``q`` (6,) rad, read-only, as is (2pi-equivalents of A1/A4/A6 are separate
    solutions); ``within_limits`` whether every joint is within its position limits;
    ``branch`` one of :data:`BRANCHES`; ``distance_to_seed`` the weighted distance
    ``sqrt(sum((w_i (q_i - seed_i))^2))`` (rad); ``residual_translation`` (m) and
    ``residual_rotation`` (rad) the FK error of the branch against the target: FK of its
    arm with the no-flip wrist, shared by the flipped wrist ``(q4 + pi, -q5, q6 + pi)``
    and the 2pi-equivalents, which give the same pose (exactly, up to rounding).
    """

    q: np.ndarray
    within_limits: bool
    branch: str
    distance_to_seed: float
    residual_translation: float
    residual_rotation: float


_new = object.__new__
_SLOTS = tuple(getattr(IKSolution, name).__set__ for name in IKSolution.__slots__)


def _rows(buffer: bytes) -> np.ndarray:
    """The read-only (n, 6) array of n joint vectors packed as doubles in ``buffer``."""
    return np.frombuffer(buffer).reshape(-1, 6)


def _solution(q: np.ndarray, within_limits: bool, branch: str, distance_to_seed: float,
              residual_translation: float, residual_rotation: float) -> IKSolution:
    """IKSolution with its slots filled directly: the same object as ``IKSolution(...)``
    at half the cost of the frozen ``__init__`` (the largest cost of a single IK call)."""
    solution = _new(IKSolution)
    set_q, set_within, set_branch, set_distance, set_rt, set_rr = _SLOTS
    set_q(solution, q)
    set_within(solution, within_limits)
    set_branch(solution, branch)
    set_distance(solution, distance_to_seed)
    set_rt(solution, residual_translation)
    set_rr(solution, residual_rotation)
    return solution


@dataclass(frozen=True, slots=True)
class IKResult:
    """Every inverse-kinematics solution of one pose, best first, or why there is none.

    ``solutions`` are sorted within-limits first, then by ``distance_to_seed``; they
    hold out-of-limit branches only when asked for (one representative per branch).
    ``reason`` is empty when a solution within limits exists, otherwise it says how far
    the pose is out of reach or which joint limits exclude every branch.
    ``out_of_reach_by`` (m) is how far the wrist centre lies outside the reachable
    shell (0 when reachable). ``singularities`` names the singularities met
    ("shoulder", "elbow", "wrist"). When asked to avoid collisions, ``in_collision``
    counts the solutions dropped because they are in self-collision, and
    ``all_in_collision`` is True when the pose has solutions within limits but every one
    of them is in self-collision.
    """

    solutions: tuple[IKSolution, ...]
    reason: str = ""
    out_of_reach_by: float = 0.0
    singularities: tuple[str, ...] = ()
    in_collision: int = 0
    all_in_collision: bool = False

    @property
    def ok(self) -> bool:
        """True when at least one solution is within the joint limits."""
        return not self.reason

    def best(self) -> IKSolution:
        """The best solution within limits; raises :class:`NoIKSolutionError` with the reason."""
        if self.reason:
            raise NoIKSolutionError(self.reason, self.out_of_reach_by)
        return self.solutions[0]


@dataclass(frozen=True)
class IKBatchResult:
    """All 8 branches for N poses: ``q`` (N, 8, 6) rad, ``valid`` (N, 8), ``reachable`` (N, 8).

    Branch b is :data:`BRANCHES` [b]; joint values are principal, wrapped into (-pi, pi]
    (for the KR 6-2 limits of A1, A4 and A6 that is always within limits). ``valid`` is
    reachable and within limits; unreachable branches hold NaN. At a wrist or shoulder
    singularity q4 or q1 comes from the seed (wrapped) as in the single-pose IK, but the
    flipped wrist (seed q4 + pi) is kept, so a pose always has 8 rows.
    """

    q: np.ndarray
    valid: np.ndarray
    reachable: np.ndarray


def _wrap(angle: float) -> float:
    """Angle in (-3 pi, 3 pi) wrapped into (-pi, pi]."""
    if angle > _PI:
        return angle - _TWO_PI
    if angle <= -_PI:
        return angle + _TWO_PI
    return angle


def _turns(q: float, seed: float, limits: tuple[float, float, float, float, float]
           ) -> list[tuple[float, float]]:
    """(q + 2 pi k, weighted squared distance to seed) for k in -1, 0, 1 within limits.

    ``q`` is in (-pi, pi]; ``limits`` = (lo - tol, hi + tol, weight^2, lo, hi); values
    within the tolerance outside a limit are clamped onto it.
    """
    lo_t, hi_t, w, lo, hi = limits
    out = []
    x = q - _TWO_PI
    if lo_t <= x <= hi_t:
        out.append((x, w * (x - seed) * (x - seed)))
    if lo_t <= q <= hi_t:
        out.append((q, w * (q - seed) * (q - seed)))
    x = q + _TWO_PI
    if lo_t <= x <= hi_t:
        out.append((x, w * (x - seed) * (x - seed)))
    if out and (out[0][0] < lo or out[-1][0] > hi):
        out = [(x, w * (x - seed) * (x - seed)) for x in (min(max(y, lo), hi) for y, _ in out)]
    return out


class ScalarSolver:
    """Single-pose IK on floats: the closed form, then every 2pi-equivalent within
    limits, the residuals and the sorting (a few tens of microseconds per pose).

    The branch enumeration and the building of the solutions run in C
    (:mod:`kr6_kinematics._ik_kernel`, bit-identical to :meth:`entries_reference` and
    :meth:`solutions_reference`, the Python formulation it was written from: about 3x faster
    in all, ``bench/bench_kinematics_core.py``).
    """

    def __init__(self, g: Geometry, joint_names: Sequence[str], weights: Sequence[float]) -> None:
        self.g = g
        self.names = tuple(joint_names)
        self.weights_sq = tuple(float(w) ** 2 for w in weights)
        self.lo, self.hi = g.q_min, g.q_max
        self.lo_t = tuple(x - LIMIT_TOLERANCE for x in g.q_min)
        self.hi_t = tuple(x + LIMIT_TOLERANCE for x in g.q_max)
        self.turn_limits = tuple(zip(self.lo_t, self.hi_t, self.weights_sq, self.lo, self.hi))
        L, a2 = g.elbow_length, g.a2
        self.reach_max = a2 + L
        self.reach_min = abs(a2 - L)
        self.k_scale = 1.0 / (2.0 * a2 * L)
        self.k_offset = a2 * a2 + L * L
        self.cos_phi = math.cos(g.elbow_angle)
        self.sin_phi = math.sin(g.elbow_angle)
        kernel = Kernel(self.kernel_constants(), IKSolution, BRANCHES, _rows)
        self._entries = kernel.entries
        self._solutions = kernel.solutions

    def kernel_constants(self) -> tuple[float, ...]:
        """The 69 constants of :class:`kr6_kinematics._ik_kernel.Kernel`, in its order."""
        g = self.g
        return (*g.theta_offset, *self.weights_sq, *self.lo_t, *self.hi_t, *self.lo,
                *self.hi, g.d1, g.a1, g.a2, g.a3, g.d4, g.d6, g.elbow_length,
                self.reach_max, self.reach_min, self.k_scale, self.k_offset, self.cos_phi,
                self.sin_phi, SHOULDER_SINGULAR_TOLERANCE, ELBOW_SINGULAR_TOLERANCE,
                WRIST_SINGULAR_TOLERANCE, REACH_TOLERANCE, _INV_TWO_SQRT2, _PI, _TWO_PI,
                float(g.tool_kind), *g.X_FT)

    def clamp(self, j: int, q: float) -> float:
        """q clamped into joint j's limits."""
        return min(max(q, self.lo[j]), self.hi[j])

    def violation(self, j: int, q: float) -> float:
        """Smallest amount (rad) by which every 2pi-equivalent of q misses joint j's range."""
        if self.lo_t[j] <= q <= self.hi_t[j]:
            return 0.0
        return min((self.lo[j] - q) % _TWO_PI, (q - self.hi[j]) % _TWO_PI)

    def solve(self, X_BF: tuple, target: tuple, tool: bool, seed: Sequence[float],
              include_out_of_limits: bool) -> IKResult:
        """Every solution for the flange pose X_BF (12 floats, row-major 3x4).

        Residuals are taken against ``target`` (12 floats), the pose of tool0 when
        ``tool`` else of the flange; ``seed`` (q, rad) ranks the solutions and fills the
        joints a singularity leaves free.
        """
        entries, excess, singular, n_branches = self._entries(
            X_BF, target, tool, seed, include_out_of_limits)
        if not n_branches:
            return IKResult((), f"pose out of reach by {excess:.6g} m (the wrist centre must "
                                f"lie {self.reach_min:.4f} to {self.reach_max:.4f} m from "
                                f"joint A2)", excess, singular)
        entries.sort()
        solutions = self._solutions(entries)
        if solutions and solutions[0].within_limits:
            return IKResult(solutions, "", 0.0, singular)
        if not include_out_of_limits:
            entries = self._entries(X_BF, target, tool, seed, True)[0]
        return IKResult(solutions, self._limit_reason(entries, n_branches), 0.0, singular)

    @staticmethod
    def solutions_reference(entries: list[tuple]) -> tuple[IKSolution, ...]:
        """The IKSolution of every sorted entry of :meth:`entries_reference`, their q the
        rows of one read-only array: the Python formulation of the kernel's
        ``solutions``, which :meth:`solve` runs (the same objects at about a quarter of the cost:
        ``bench/bench_kinematics_core.py``)."""
        if not entries:
            return ()
        Q = np.fromiter(chain.from_iterable([e[3] for e in entries]), float,
                        6 * len(entries)).reshape(-1, 6)
        Q.flags.writeable = False
        return tuple([_solution(q, not e[0], BRANCHES[e[2]], e[1], e[4], e[5])
                      for q, e in zip(Q, entries)])

    def _residual(self, t1: float, t2: float, t3: float, t4: float, t5: float, t6: float,
                  target: tuple, tool: bool) -> tuple[float, float]:
        """(translation m, rotation rad) between the FK of DH angles t and ``target``.

        The rotation angle is ``2 asin(|R - R_target|_F / (2 sqrt 2))``, exact for
        rotation matrices and accurate for small angles.
        """
        X = flange_from_sincos(self.g, cos(t1), sin(t1), cos(t2), sin(t2), cos(t2 + t3),
                               sin(t2 + t3), cos(t4), sin(t4), cos(t5), sin(t5), cos(t6),
                               sin(t6))
        if tool and self.g.tool_kind:
            X = compose(X, self.g.X_FT, self.g.tool_kind)
        f00, f01, f02, fx, f10, f11, f12, fy, f20, f21, f22, fz = X
        t00, t01, t02, tx, t10, t11, t12, ty, t20, t21, t22, tz = target
        dx, dy, dz = fx - tx, fy - ty, fz - tz
        e0, e1, e2 = f00 - t00, f01 - t01, f02 - t02
        e4, e5, e6 = f10 - t10, f11 - t11, f12 - t12
        e8, e9, e10 = f20 - t20, f21 - t21, f22 - t22
        frob = sqrt(e0 * e0 + e1 * e1 + e2 * e2 + e4 * e4 + e5 * e5 + e6 * e6
                         + e8 * e8 + e9 * e9 + e10 * e10)
        return sqrt(dx * dx + dy * dy + dz * dz), 2.0 * asin(min(1.0, _INV_TWO_SQRT2 * frob))

    def entries_reference(self, X_BF: tuple, target: tuple, tool: bool,
                          seed: Sequence[float], include_out_of_limits: bool
                          ) -> tuple[list[tuple], float, tuple[str, ...], int]:
        """([(out_of_limits, distance, branch, q, residual m, residual rad), ...],
        out_of_reach_by, singularities, number of reachable branches).

        The Python formulation of the branch enumeration; :meth:`solve` runs its C
        translation (``self._entries``), which returns the same values bit for bit.

        Written out flat (the C follows it line by line): A2, A3 and A5 have at most one
        value within limits (checked inline), A1, A4 and A6 up to three (:func:`_turns`).
        """
        g = self.g
        o1, o2, o3, o4, o5, o6 = g.theta_offset
        s1, s2, s3, s4, s5, s6 = seed
        w1, w2, w3, w4, w5, w6 = self.weights_sq
        _, lo2, lo3, _, lo5, _ = self.lo_t
        _, hi2, hi3, _, hi5, _ = self.hi_t
        _, m2, m3, _, m5, _ = self.lo
        _, n2, n3, _, n5, _ = self.hi
        turns = _turns
        lim1, _, _, lim4, _, lim6 = self.turn_limits
        clamp = self.clamp
        pi, two_pi = _PI, _TWO_PI
        r00, r01, r02, px, r10, r11, r12, py, r20, r21, r22, pz = X_BF
        d6 = g.d6
        xw, yw, zw = px + d6 * r02, py + d6 * r12, pz + d6 * r22
        singular = []
        shoulder_singular = sqrt(xw * xw + yw * yw) <= SHOULDER_SINGULAR_TOLERANCE
        if shoulder_singular:
            t1 = clamp(0, s1) + o1
            singular.append("shoulder")
        else:
            t1 = atan2(yw, xw)
        c1, sn1 = cos(t1), sin(t1)
        rho = c1 * xw + sn1 * yw
        v = g.d1 - zw
        a00, a01, a02 = c1 * r00 + sn1 * r10, c1 * r01 + sn1 * r11, c1 * r02 + sn1 * r12
        a10, a11, a12 = c1 * r10 - sn1 * r00, c1 * r11 - sn1 * r01, c1 * r12 - sn1 * r02
        L, a2 = g.elbow_length, g.a2
        cphi, sphi = self.cos_phi, self.sin_phi
        q4_seed = clamp(3, s4)
        entries: list[tuple] = []
        append = entries.append
        excess = math.inf
        n_branches = 0
        elbow_singular = wrist_singular = False
        for back in (0, 1):
            sgn = -1.0 if back else 1.0
            u = sgn * rho - g.a1
            D2 = u * u + v * v
            D = sqrt(D2)
            if D > self.reach_max + REACH_TOLERANCE:
                excess = min(excess, D - self.reach_max)
                continue
            if D < self.reach_min - REACH_TOLERANCE:
                excess = min(excess, self.reach_min - D)
                continue
            K = min(1.0, max(-1.0, (D2 - self.k_offset) * self.k_scale))
            sq = sqrt(1.0 - K * K)
            elbow_singular = elbow_singular or sq < ELBOW_SINGULAR_TOLERANCE
            t1k = t1 + pi if back else t1
            if shoulder_singular and not back:
                q1 = clamp(0, s1)
                C1 = [(q1, w1 * (q1 - s1) * (q1 - s1))]
            else:
                q1 = _wrap(t1k - o1)
                C1 = turns(q1, s1, lim1)
            gk = a2 + L * K
            for down in (0, 1):
                n_branches += 2
                spsi = -sgn * sq if down else sgn * sq
                h = L * spsi
                y2, x2 = v * gk - u * h, u * gk + v * h
                t2 = atan2(y2, x2)
                c3, sn3 = cphi * K - sphi * spsi, sphi * K + cphi * spsi
                t3 = atan2(sn3, c3)
                q2, q3 = t2 - o2, t3 - o3
                q2 = q2 - two_pi if q2 > pi else (q2 + two_pi if q2 <= -pi else q2)
                q3 = q3 - two_pi if q3 > pi else (q3 + two_pi if q3 <= -pi else q3)
                arm_ok = bool(C1) and lo2 <= q2 <= hi2 and lo3 <= q3 <= hi3
                if not (arm_ok or include_out_of_limits):
                    continue
                if arm_ok:
                    q2 = m2 if q2 < m2 else (n2 if q2 > n2 else q2)
                    q3 = m3 if q3 < m3 else (n3 if q3 > n3 else q3)
                f23 = w2 * (q2 - s2) * (q2 - s2) + w3 * (q3 - s3) * (q3 - s3)
                n = sqrt(x2 * x2 + y2 * y2)
                c2, sn2 = x2 / n, y2 / n
                c23, s23 = c2 * c3 - sn2 * sn3, sn2 * c3 + c2 * sn3
                C, S = sgn * c23, sgn * s23
                w00, w01, w02 = C * a00 - s23 * r20, C * a01 - s23 * r21, C * a02 - s23 * r22
                w10, w11, w12 = sgn * a10, sgn * a11, sgn * a12
                c5 = -(S * a02 + c23 * r22)
                sn5 = sqrt(w02 * w02 + w12 * w12)
                t5 = atan2(sn5, c5)
                wrist_here = sn5 <= WRIST_SINGULAR_TOLERANCE
                t4 = q4_seed + o4 if wrist_here else atan2(-w12, -w02)
                if c5 >= 0.0:
                    t6 = atan2(w10 + w01, w00 - w11) - t4
                else:
                    t6 = t4 - atan2(w01 - w10, -(w00 + w11))
                if wrist_here:
                    wrist_singular = True
                    n_branches -= 1
                b = 4 * back + 2 * down
                residual = None
                for t4f, t5f, t6f in (((t4, t5, t6),) if wrist_here else
                                      ((t4, t5, t6), (t4 + pi, -t5, t6 + pi))):
                    q5 = t5f - o5
                    q5 = q5 - two_pi if q5 > pi else (q5 + two_pi if q5 <= -pi else q5)
                    within = arm_ok and lo5 <= q5 <= hi5
                    if within or include_out_of_limits:
                        if within:
                            q5 = m5 if q5 < m5 else (n5 if q5 > n5 else q5)
                        q6 = t6f - o6
                        while q6 > pi:
                            q6 -= two_pi
                        while q6 <= -pi:
                            q6 += two_pi
                        if wrist_here:
                            q4 = q4_seed
                            C4 = [(q4, w4 * (q4 - s4) * (q4 - s4))]
                        else:
                            q4 = t4f - o4
                            q4 = q4 - two_pi if q4 > pi else (q4 + two_pi if q4 <= -pi else q4)
                            C4 = turns(q4, s4, lim4)
                        C6 = turns(q6, s6, lim6)
                        within = within and bool(C4) and bool(C6)
                        if residual is None:
                            residual = self._residual(t1k, t2, t3, t4, t5, t6, target, tool)
                        rt, rr = residual
                        f235 = f23 + w5 * (q5 - s5) * (q5 - s5)
                        if within:
                            for v1, f1 in C1:
                                for v4, f4 in C4:
                                    for v6, f6 in C6:
                                        append((False, sqrt(f235 + f1 + f4 + f6), b,
                                                (v1, q2, q3, v4, q5, v6), rt, rr))
                        else:
                            d16 = (w1 * (q1 - s1) * (q1 - s1) + w4 * (q4 - s4) * (q4 - s4)
                                   + w6 * (q6 - s6) * (q6 - s6))
                            append((True, sqrt(f235 + d16), b, (q1, q2, q3, q4, q5, q6),
                                    rt, rr))
                    b += 1
        if elbow_singular:
            singular.append("elbow")
        if wrist_singular:
            singular.append("wrist")
        return entries, (excess if not n_branches else 0.0), tuple(singular), n_branches

    def _limit_reason(self, entries: list[tuple], n_branches: int) -> str:
        """Which joint limits exclude the (out-of-limit) branches in ``entries``."""
        counts: dict[int, int] = {}
        worst: list[tuple[float, int, int, float]] = []
        for _, _, b, q, _, _ in entries:
            for j in range(6):
                amount = self.violation(j, q[j])
                if amount > 0.0:
                    counts[j] = counts.get(j, 0) + 1
                    worst.append((amount, j, b, q[j]))
        if not worst:
            return f"pose reachable but none of the {n_branches} branches is within limits"
        by_joint = ", ".join(f"{self.names[j]} in {n}" for j, n in sorted(counts.items()))
        amount, j, b, q = min(worst)
        return (f"pose reachable but all {n_branches} branches violate joint limits "
                f"({by_joint}); closest: {BRANCHES[b]} needs {self.names[j]} = "
                f"{math.degrees(q):.2f} deg, {math.degrees(amount):.3g} deg outside "
                f"[{math.degrees(self.lo[j]):.1f}, {math.degrees(self.hi[j]):.1f}] deg")


_INV_TWO_SQRT2 = 1.0 / (2.0 * math.sqrt(2.0))


class BatchSolver:
    """IK for N poses at once: all 8 branches, numpy, vectorised over the poses.

    The poses are processed in blocks of :data:`~kr6_kinematics.fk.BLOCK` so that every
    intermediate array stays in the CPU cache.
    """

    def __init__(self, g: Geometry) -> None:
        self.g = g
        L, a2 = g.elbow_length, g.a2
        self.reach_max = a2 + L
        self.reach_min = abs(a2 - L)
        self.q_min = np.asarray(g.q_min)
        self.q_max = np.asarray(g.q_max)
        self.checked = [j for j in range(6) if g.q_min[j] > -_PI or g.q_max[j] < _PI]
        # sign of the shoulder (front +1, back -1) and of sin(psi) per arm, shape (2, 2, 1)
        self.shoulder_sign = np.array([1.0, -1.0]).reshape(2, 1, 1)
        self.psi_sign = np.array([[1.0, -1.0], [-1.0, 1.0]]).reshape(2, 2, 1)

    def solve(self, X: np.ndarray, seed: np.ndarray, strip_tool: bool) -> IKBatchResult:
        """IK of poses X (N, 4, 4) of the flange (or of tool0 when ``strip_tool``).

        ``seed`` (6,) or (N, 6) fills the joints left free at a singularity.
        """
        n = X.shape[0]
        q = np.empty((n, 8, 6))
        valid = np.empty((n, 8), dtype=bool)
        reachable = np.empty((n, 8), dtype=bool)
        flat = X.reshape(n, 16)
        per_pose_seed = seed.ndim == 2
        seed_block = np.clip(seed, self.q_min, self.q_max)
        for i0 in range(0, n, BLOCK):
            i1 = min(i0 + BLOCK, n)
            F = tuple(flat[i0:i1, :12].T.copy())
            if strip_tool and self.g.tool_kind:
                F = compose(F, self.g.X_TF, self.g.tool_kind)
            self._block(F, seed_block[i0:i1] if per_pose_seed else seed_block,
                        q[i0:i1], valid[i0:i1], reachable[i0:i1])
        return IKBatchResult(q=q, valid=valid, reachable=reachable)

    def _block(self, F: tuple, seed: np.ndarray, q_out: np.ndarray, valid_out: np.ndarray,
               reachable_out: np.ndarray) -> None:
        """One block: F the 12 rows (m,) of X_BF; writes q (m, 8, 6), valid and reachable."""
        g = self.g
        off = g.theta_offset
        m = F[0].shape[0]
        r00, r01, r02, px, r10, r11, r12, py, r20, r21, r22, pz = F
        d6 = g.d6
        xw = px + d6 * r02
        yw = py + d6 * r12
        zw = pz + d6 * r22
        t1 = np.arctan2(yw, xw)
        rho = np.sqrt(xw * xw + yw * yw)
        shoulder = rho <= SHOULDER_SINGULAR_TOLERANCE
        if shoulder.any():
            t1 = _wrap_array(np.where(shoulder, seed[..., 0] + off[0], t1))
            c1, s1 = np.cos(t1), np.sin(t1)
            rho = c1 * xw + s1 * yw
        else:
            inv = 1.0 / rho
            c1, s1 = xw * inv, yw * inv
        v = g.d1 - zw
        a00, a01, a02 = c1 * r00 + s1 * r10, c1 * r01 + s1 * r11, c1 * r02 + s1 * r12
        a10, a11, a12 = c1 * r10 - s1 * r00, c1 * r11 - s1 * r01, c1 * r12 - s1 * r02
        # shoulder k (front, back) on axis 0, elbow (up, down) on axis 1: arrays (2, 2, m)
        sgn = self.shoulder_sign
        u = sgn[:, 0] * rho - g.a1
        D2 = u * u + v * v
        D = np.sqrt(D2)
        reach = (D <= self.reach_max + REACH_TOLERANCE) & (D >= self.reach_min - REACH_TOLERANCE)
        L, a2 = g.elbow_length, g.a2
        K = np.clip((D2 - (a2 * a2 + L * L)) * (1.0 / (2.0 * a2 * L)), -1.0, 1.0)
        sq = np.sqrt(1.0 - K * K)
        K = K[:, None]
        u = u[:, None]
        spsi = self.psi_sign * sq[:, None]
        gk = a2 + L * K
        h = L * spsi
        y2 = v * gk - u * h
        x2 = u * gk + v * h
        t2 = np.arctan2(y2, x2)
        inv_n = 1.0 / np.sqrt(x2 * x2 + y2 * y2)
        c2, s2 = x2 * inv_n, y2 * inv_n
        cphi, sphi = math.cos(g.elbow_angle), math.sin(g.elbow_angle)
        c3 = cphi * K - sphi * spsi
        s3 = sphi * K + cphi * spsi
        t3 = np.arctan2(s3, c3)
        c23 = c2 * c3 - s2 * s3
        s23 = s2 * c3 + c2 * s3
        C, S = sgn * c23, sgn * s23
        w00 = C * a00 - s23 * r20
        w01 = C * a01 - s23 * r21
        w02 = C * a02 - s23 * r22
        w10, w11, w12 = sgn * a10, sgn * a11, sgn * a12
        c5 = -(S * a02 + c23 * r22)
        s5 = np.sqrt(w02 * w02 + w12 * w12)
        t5 = np.arctan2(s5, c5)
        t4 = np.arctan2(-w12, -w02)
        wrist = s5 <= WRIST_SINGULAR_TOLERANCE
        if wrist.any():
            t4 = _wrap_array(np.where(wrist, seed[..., 3] + off[3], t4))
        positive = c5 >= 0.0
        angle = np.arctan2(np.where(positive, w10 + w01, w01 - w10),
                           np.where(positive, w00 - w11, -(w00 + w11)))
        t6 = _wrap_array(np.where(positive, angle - t4, t4 - angle))
        # buf[j, k, e, flip, :]: joint j of shoulder k, elbow e, wrist flip
        buf = np.empty((6, 2, 2, 2, m))
        buf[0, 0] = t1[None, None]
        buf[0, 1] = _flip(t1)[None, None]
        buf[1] = t2[:, :, None]
        buf[2] = t3[:, :, None]
        buf[3, :, :, 0] = t4
        buf[3, :, :, 1] = _flip(t4)
        buf[4, :, :, 0] = t5
        np.negative(t5, out=buf[4, :, :, 1])
        buf[5, :, :, 0] = t6
        buf[5, :, :, 1] = _flip(t6)
        for j in range(6):
            if off[j]:
                buf[j] = _wrap_array(buf[j] - off[j])
        ok = np.empty((2, 2, 2, m), dtype=bool)
        ok[:] = reach[:, None, None]
        reach_b = ok.copy()
        for j in self.checked:
            lo, hi = self.q_min[j], self.q_max[j]
            ok &= (buf[j] >= lo - LIMIT_TOLERANCE) & (buf[j] <= hi + LIMIT_TOLERANCE)
        for j in self.checked:
            buf[j] = np.where(ok, np.clip(buf[j], self.q_min[j], self.q_max[j]), buf[j])
        if not reach.all():
            buf[:, ~reach_b] = np.nan
        q_out[:] = buf.reshape(6, 8, m).transpose(2, 1, 0)
        valid_out[:] = ok.reshape(8, m).T
        reachable_out[:] = reach_b.reshape(8, m).T


def _flip(angle: np.ndarray) -> np.ndarray:
    """angle + pi wrapped into (-pi, pi] for angles in (-pi, pi]."""
    return np.where(angle > 0.0, angle - _PI, angle + _PI)


def _wrap_array(angle: np.ndarray) -> np.ndarray:
    """Angles in (-3 pi, 3 pi) wrapped into (-pi, pi]."""
    wrapped = np.where(angle > _PI, angle - _TWO_PI, angle)
    return np.where(wrapped <= -_PI, wrapped + _TWO_PI, wrapped)
