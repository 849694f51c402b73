"""The KR 6-2 kinematics front end: FK, Jacobian, singularities and IK of one robot + tool.

:class:`Kinematics` validates inputs and dispatches to the closed-form cores in
:mod:`kr6_kinematics.fk`, :mod:`kr6_kinematics.ik` and :mod:`kr6_kinematics.jacobian`.
Frames are the URDF ones (``base_link``, ``link_1`` .. ``link_6``, ``flange``, ``tool0``,
and one frame per tool of the parameter file, named like the tool, fixed to the flange);
poses are ``X_B<frame>`` 4x4 in base_link (m), joint vectors q are (6,) in rad. IK
places any frame rigidly attached to the flange (``link_6``, ``flange``, ``tool0``, the
tool frames), as MoveIt does for links fixed to its solver's tip.

IK design: :meth:`Kinematics.inverse_kinematics` never raises for an unreachable pose;
it returns an :class:`~kr6_kinematics.ik.IKResult` whose ``solutions`` may be empty and
whose ``reason`` then says why (out of reach by how many metres, or which joint limits
exclude every branch). ``IKResult.best()`` raises
:class:`~kr6_kinematics.ik.NoIKSolutionError` with that reason for callers that want
an exception; a ROS service maps an empty result to an error code with the reason as
its message.

Self-collision: ``inverse_kinematics(..., avoid_collisions=True)`` drops every solution
in self-collision (:class:`~kr6_kinematics.collision.SelfCollisionChecker`, one query per
distinct occupied space: 2pi-equivalents of A1/A4/A6 and, when the geometry makes them
identical, the flipped wrist share one); :meth:`Kinematics.select_solution` picks the
best solution passing a filter (e.g. joint constraints) and, if asked, collision-free,
checking candidates in ranking order only until one passes.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from kr6_description.model import RobotModel, Tool, default_model
from kr6_kinematics.collision import SelfCollisionChecker
from kr6_kinematics.fk import (Geometry, InvalidJointStateError, UnknownLinkError,
                               chain_from_sincos, compose, flange_batch, links_batch,
                               rigid_values, tool_scalar)
from kr6_kinematics.ik import (BRANCHES, BatchSolver, IKBatchResult, IKResult, IKSolution,
                               ScalarSolver)
from kr6_description.poses import rotation_x
from kr6_kinematics.jacobian import (ELBOW_THRESHOLD, SHOULDER_THRESHOLD, WRIST_THRESHOLD,
                                     SingularityReport, geometric_jacobian_batch,
                                     singularity_distances, singularity_report)
from kr6_description.poses import POSE_TOLERANCE, InvalidPoseError

_LINK6, _FLANGE, _TOOL = 6, 7, 8
_LAST_ROW = (0.0, 0.0, 0.0, 1.0)
#: Branch -> the part that decides the occupied space when the wrist flip does not.
_ARM_OF_BRANCH = {b: b.rsplit(" ", 1)[0] for b in BRANCHES}
_SAME_BRANCH = {b: b for b in BRANCHES}


@dataclass(frozen=True)
class IKSelection:
    """The best acceptable IK solution (``solution``, None if there is none) and, when
    there is none, ``reason``; ``checked`` counts the collision queries made."""

    solution: IKSolution | None
    reason: str = ""
    checked: int = 0


def default_joint_weights(model: RobotModel) -> np.ndarray:
    """IK distance weights ``min(v_max) / v_max``: 1 on A1-A3, less on the faster wrist.

    A radian of a slow, heavy main axis costs more than one of a fast wrist axis, so
    the distance approximates travel time (KR 6-2: 1, 1, 1, 0.45, 0.43, 0.24).
    """
    v_max = np.asarray(model.v_max, dtype=float)
    return v_max.min() / v_max


class Kinematics:
    """Forward and inverse kinematics of a KR 6-2 (``model``, default the shipped one)
    carrying ``tool`` (a tool name, a :class:`Tool`, or None for the model's default).

    ``joint_weights`` (6,) weigh the IK distance to the seed (default
    :func:`default_joint_weights`).
    """

    def __init__(self, model: RobotModel | None = None, tool: str | Tool | None = None,
                 joint_weights: Sequence[float] | None = None) -> None:
        self.model = default_model() if model is None else model
        self.tool = tool if isinstance(tool, Tool) else self.model.tool(tool)
        self.geometry = Geometry.from_model(self.model, self.tool)
        weights = (default_joint_weights(self.model) if joint_weights is None
                   else np.array(joint_weights, dtype=float))
        if weights.shape != (6,) or not np.all(np.isfinite(weights)) or np.any(weights < 0):
            raise ValueError(f"joint_weights: expected 6 finite non-negative values, "
                             f"got {joint_weights!r}")
        weights.setflags(write=False)
        self.joint_weights = weights
        tools = sorted(self.model.tools)
        clash = sorted(set(tools) & set(self.model.frame_names))
        if clash:
            raise ValueError(f"tool name(s) {', '.join(clash)} clash with the robot's frames")
        self.frame_names = (*self.model.frame_names, *tools)
        self._frame_index = {name: i for i, name in enumerate(self.frame_names)}
        # X_F<frame> and X_<frame>F (12 floats, kind) of the frames fixed to the flange
        # that the closed forms do not handle themselves: link_6 and the tool frames.
        X_6F = np.eye(4)
        X_6F[:3, :3] = rotation_x(float(self.model.alpha[5]))
        X_6F[0, 3] = float(self.model.a[5])
        X_F6, _, kind_6 = rigid_values(np.linalg.inv(X_6F))
        self._fixed = {_LINK6: (X_F6, rigid_values(X_6F)[0], kind_6)}
        for k, name in enumerate(tools):
            X_Ft, X_tF, kind = rigid_values(self.model.tools[name].X_FT)
            self._fixed[_TOOL + 1 + k] = (X_Ft, X_tF, kind)
        self.ik_frame_names = self.frame_names[_LINK6:]
        self._collision_checker: SelfCollisionChecker | None = None
        self._ik = ScalarSolver(self.geometry, self.model.joint_names, weights)
        self._ik_batch = BatchSolver(self.geometry)
        self._offset = self.geometry.theta_offset
        self._zero_seed = (0.0,) * 6

    # -- validation --------------------------------------------------------------------

    def _frame(self, link: str) -> int:
        index = self._frame_index.get(link)
        if index is None:
            raise UnknownLinkError(link, self.frame_names)
        return index

    def _joints(self, q: np.ndarray, what: str = "q") -> list[float]:
        """q as 6 Python floats; raises InvalidJointStateError on shape or NaN/inf."""
        if type(q) is np.ndarray and q.shape == (6,) and q.dtype.kind in "fiu":
            values = q.tolist()
        else:
            try:
                array = np.asarray(q, dtype=float)
            except (TypeError, ValueError) as exc:
                raise InvalidJointStateError(f"{what}: not a numeric vector ({exc})") from None
            if array.shape != (6,):
                raise InvalidJointStateError(f"{what}: expected shape (6,), got {array.shape}")
            values = array.tolist()
        total = sum(values)
        if total - total != 0.0:
            raise InvalidJointStateError(f"{what}: contains NaN or infinity: {values}")
        return values

    def _joint_batch(self, Q: np.ndarray) -> np.ndarray:
        try:
            Q = np.asarray(Q, dtype=float)
        except (TypeError, ValueError) as exc:
            raise InvalidJointStateError(f"Q: not numeric ({exc})") from None
        if Q.ndim != 2 or Q.shape[1] != 6:
            raise InvalidJointStateError(f"Q: expected shape (N, 6), got {Q.shape}")
        if not np.all(np.isfinite(Q)):
            raise InvalidJointStateError("Q: contains NaN or infinity")
        return Q

    def _theta(self, q: np.ndarray) -> list[float]:
        values = self._joints(q)
        off = self._offset
        return [values[0] + off[0], values[1] + off[1], values[2] + off[2],
                values[3] + off[3], values[4] + off[4], values[5] + off[5]]

    @staticmethod
    def _pose_values(X: np.ndarray) -> tuple:
        """Top 3x4 of a rigid 4x4 pose as 12 floats; raises InvalidPoseError.

        The checks of :func:`~kr6_description.poses.check_pose`, written out on floats
        (a tenth of the cost of the numpy version for one pose).
        """
        if type(X) is np.ndarray and X.dtype == np.float64:
            array = X
        else:
            try:
                array = np.asarray(X, dtype=float)
            except (TypeError, ValueError) as exc:
                raise InvalidPoseError(f"pose: not numeric ({exc})") from None
        if array.shape != (4, 4):
            raise InvalidPoseError(f"pose: expected shape (4, 4), got {array.shape}")
        x0, y0, z0, p0, x1, y1, z1, p1, x2, y2, z2, p2, b0, b1, b2, b3 = array.ravel().tolist()
        total = x0 + y0 + z0 + p0 + x1 + y1 + z1 + p1 + x2 + y2 + z2 + p2 + b0 + b1 + b2 + b3
        if total - total != 0.0:
            raise InvalidPoseError("pose: contains NaN or infinity")
        if max(abs(b0), abs(b1), abs(b2), abs(b3 - 1.0)) > POSE_TOLERANCE:
            raise InvalidPoseError(f"pose: last row is {[b0, b1, b2, b3]}, expected [0, 0, 0, 1]")
        if max(abs(x0 * x0 + x1 * x1 + x2 * x2 - 1.0), abs(y0 * y0 + y1 * y1 + y2 * y2 - 1.0),
               abs(z0 * z0 + z1 * z1 + z2 * z2 - 1.0), abs(x0 * y0 + x1 * y1 + x2 * y2),
               abs(x0 * z0 + x1 * z1 + x2 * z2), abs(y0 * z0 + y1 * z1 + y2 * z2),
               abs(x1 * y2 - x2 * y1 - z0), abs(x2 * y0 - x0 * y2 - z1),
               abs(x0 * y1 - x1 * y0 - z2)) > POSE_TOLERANCE:
            raise InvalidPoseError(
                f"pose: rotation is not a proper orthonormal matrix within {POSE_TOLERANCE:g}")
        return (x0, y0, z0, p0, x1, y1, z1, p1, x2, y2, z2, p2)

    # -- forward kinematics ------------------------------------------------------------

    def forward_kinematics(self, q: np.ndarray, link: str = "tool0") -> np.ndarray:
        """Pose X_B<link> (4, 4) of frame ``link`` in base_link at joint vector q (6,) rad.

        Closed form (thesis eq. 4.1); raises :class:`UnknownLinkError` for a frame that is
        not in :attr:`frame_names` and :class:`InvalidJointStateError` for a bad q.
        """
        index = self._frame(link)
        t = self._theta(q)
        if index > _TOOL:
            X_Ft, _, kind = self._fixed[index]
            X = compose(tool_scalar(self.geometry, t[0], t[1], t[2], t[3], t[4], t[5], False),
                        X_Ft, kind)
        elif index >= _FLANGE:
            X = tool_scalar(self.geometry, t[0], t[1], t[2], t[3], t[4], t[5],
                            index == _TOOL)
        elif index == 0:
            return np.eye(4)
        else:
            cs = [(math.cos(x), math.sin(x)) for x in t[:index]]
            X = chain_from_sincos(self.geometry, cs, index)[-1]
        return np.array((*X, *_LAST_ROW)).reshape(4, 4)

    def forward_kinematics_batch(self, Q: np.ndarray, link: str = "tool0") -> np.ndarray:
        """Poses X_B<link> (N, 4, 4) for joint vectors Q (N, 6), vectorised over N."""
        index = self._frame(link)
        Q = self._joint_batch(Q)
        if index > _TOOL:
            return flange_batch(self.geometry, Q, False) @ _matrix(self._fixed[index][0])
        if index >= _FLANGE:
            return flange_batch(self.geometry, Q, index == _TOOL)
        if index == 0:
            return np.broadcast_to(np.eye(4), (Q.shape[0], 4, 4)).copy()
        return links_batch(self.geometry, Q, index)

    # -- Jacobian and singularities ----------------------------------------------------

    def jacobian(self, q: np.ndarray, link: str = "tool0") -> np.ndarray:
        """Geometric Jacobian (6, 6) of ``link``'s origin, base_link axes, rows [v; w].

        Joint i's column is ``[z_i x (p - p_i); z_i]``; joints after ``link`` give zero
        columns.
        """
        return self.jacobian_batch(np.array(self._joints(q)).reshape(1, 6), link)[0]

    def jacobian_batch(self, Q: np.ndarray, link: str = "tool0") -> np.ndarray:
        """Geometric Jacobians (N, 6, 6) of :meth:`jacobian` for Q (N, 6), vectorised over N."""
        index = self._frame(link)
        Q = self._joint_batch(Q)
        if index <= _TOOL:
            return geometric_jacobian_batch(self.geometry, Q, index)
        J = geometric_jacobian_batch(self.geometry, Q, _FLANGE)
        p_FL_B = (self.forward_kinematics_batch(Q, link)[:, :3, 3]
                  - self.forward_kinematics_batch(Q, self.model.flange_frame)[:, :3, 3])
        J[:, :3] += np.cross(J[:, 3:], p_FL_B[:, :, None], axis=1)
        return J

    def manipulability(self, q: np.ndarray) -> float:
        """Yoshikawa's measure ``sqrt(det(J J^T))`` (= ``|det J|``, J 6x6 at tool0).

        Independent of the reference point; zero exactly at the singularities.
        """
        return float(abs(np.linalg.det(self.jacobian(q))))

    def singularities(self, q: np.ndarray, wrist_threshold: float = WRIST_THRESHOLD,
                      shoulder_threshold: float = SHOULDER_THRESHOLD,
                      elbow_threshold: float = ELBOW_THRESHOLD) -> SingularityReport:
        """Distances to the wrist (rad), shoulder (m) and elbow (rad) singularities at q."""
        return singularity_report(self.geometry, self._joints(q), wrist_threshold,
                                  shoulder_threshold, elbow_threshold)

    def singularity_distances(self, Q: np.ndarray) -> np.ndarray:
        """(wrist rad, shoulder m, elbow rad) distances (N, 3) of :meth:`singularities` for
        Q (N, 6), vectorised over N."""
        return singularity_distances(self.geometry, self._joint_batch(Q))

    @property
    def elbow_singular_q3(self) -> tuple[float, float]:
        """q3 (rad) of the stretched and the folded arm, wrapped into (-pi, pi]."""
        stretched = math.remainder(self.geometry.elbow_angle - self._offset[2], 2 * math.pi)
        folded = math.remainder(stretched + math.pi, 2 * math.pi)
        return stretched, folded

    def within_limits(self, q: np.ndarray) -> bool | np.ndarray:
        """True where q (..., 6) is within the position limits."""
        result = self.model.within_limits(q)
        return bool(result) if np.ndim(result) == 0 else result

    # -- inverse kinematics ------------------------------------------------------------

    def inverse_kinematics(self, X: np.ndarray, seed: np.ndarray | None = None,
                           link: str = "tool0", include_out_of_limits: bool = False,
                           avoid_collisions: bool = False) -> IKResult:
        """Every joint solution placing ``link`` at pose X (4, 4): ``tool0``, ``flange``,
        ``link_6`` or a tool frame (:attr:`ik_frame_names`).

        Closed form (thesis §3.6): up to 8 branches, each with every 2pi-equivalent of
        A1/A4/A6 that lies within limits, sorted within-limits first, then by the weighted
        distance to ``seed`` (default q = 0). Out-of-limit branches are listed (once each)
        only with ``include_out_of_limits``. With ``avoid_collisions`` every solution in
        self-collision is dropped (``in_collision`` counts them; when none within limits
        is left, ``reason`` says so). Never raises for an unreachable pose: see
        :class:`~kr6_kinematics.ik.IKResult`. Raises :class:`InvalidPoseError` for a
        non-rigid X, :class:`InvalidJointStateError` for a bad seed and
        :class:`UnknownLinkError` for another link.
        """
        index = self._frame_index.get(link)
        if index is None or index < _LINK6:
            raise UnknownLinkError(link, self.ik_frame_names)
        target = self._pose_values(X)
        seed_values = self._zero_seed if seed is None else self._joints(seed, "seed")
        g = self.geometry
        tool = index == _TOOL
        if tool:
            X_BF = compose(target, g.X_TF, g.tool_kind)
        elif index == _FLANGE:
            X_BF = target
        else:
            _, X_lF, kind = self._fixed[index]
            X_BF = target = compose(target, X_lF, kind)
        result = self._ik.solve(X_BF, target, tool, seed_values, include_out_of_limits)
        return self._drop_collisions(result) if avoid_collisions else result

    @property
    def collision_checker(self) -> SelfCollisionChecker:
        """The self-collision checker of this robot and tool (built on first use)."""
        if self._collision_checker is None:
            self._collision_checker = SelfCollisionChecker(self.model, self.tool)
        return self._collision_checker

    def _space_of(self) -> dict[str, str]:
        """Branch -> key of the space its solutions occupy (2pi-equivalents share it)."""
        return _ARM_OF_BRANCH if self.collision_checker.flip_invariant else _SAME_BRANCH

    def _drop_collisions(self, result: IKResult) -> IKResult:
        """``result`` without its solutions in self-collision."""
        if not result.solutions:
            return result
        checker = self.collision_checker
        collides = checker.collides
        space_of = self._space_of()
        verdict: dict[str, bool] = {}
        kept = []
        for s in result.solutions:
            key = space_of[s.branch]
            free = verdict.get(key)
            if free is None:
                free = verdict[key] = not collides(s.q)
            if free:
                kept.append(s)
        dropped = len(result.solutions) - len(kept)
        if not dropped:
            return result
        if kept and kept[0].within_limits:
            return IKResult(tuple(kept), "", 0.0, result.singularities, dropped)
        if not result.ok:
            return IKResult(tuple(kept), result.reason, result.out_of_reach_by,
                            result.singularities, dropped)
        within = sum(s.within_limits for s in result.solutions)
        reason = (f"all {within} solutions within the joint limits are in self-collision "
                  f"(the best: {self._collision_text(result.solutions[0])})")
        return IKResult(tuple(kept), reason, 0.0, result.singularities, dropped, True)

    def _collision_text(self, solution: IKSolution) -> str:
        pairs = self.collision_checker.colliding_links(solution.q)
        return f"{solution.branch}: " + ", ".join(f"{a} with {b}" for a, b in pairs)

    def select_solution(self, result: IKResult,
                        accept: Callable[[np.ndarray], bool] | None = None,
                        avoid_collisions: bool = False,
                        deadline: float | None = None) -> IKSelection:
        """The best solution of ``result`` within limits that ``accept`` (q -> bool, e.g.
        joint constraints) takes and, with ``avoid_collisions``, that is collision-free.

        Candidates are taken in ranking order; collision queries stop at the first
        collision-free one, and none is started after ``deadline`` (``time.monotonic()``
        seconds) except the first (one attempt is always made, as MoveIt's
        ``setFromIK`` does).
        """
        within = [s for s in result.solutions if s.within_limits]
        if not within:
            return IKSelection(None, result.reason or "no solution within the joint limits")
        space_of = self._space_of() if avoid_collisions else _SAME_BRANCH
        verdict: dict[str, bool] = {}
        refused = colliding = 0
        for s in within:
            if accept is not None and not accept(s.q):
                refused += 1
                continue
            if avoid_collisions:
                key = space_of[s.branch]
                free = verdict.get(key)
                if free is None:
                    if verdict and deadline is not None and time.monotonic() > deadline:
                        return IKSelection(
                            None, f"timeout: checked {len(verdict)} distinct solutions for "
                                  f"self-collision, none was free", len(verdict))
                    free = verdict[key] = not self.collision_checker.collides(s.q)
                if not free:
                    colliding += 1
                    continue
            return IKSelection(s, "", len(verdict))
        parts = []
        if refused:
            parts.append(f"{refused} violate the constraints")
        if colliding:
            best = next(s for s in within if accept is None or accept(s.q))
            parts.append(f"{colliding} are in self-collision (the best: "
                         f"{self._collision_text(best)})")
        return IKSelection(None, f"of {len(within)} solutions within the joint limits, "
                                 + " and ".join(parts), len(verdict))

    def inverse_kinematics_batch(self, X: np.ndarray, seed: np.ndarray | None = None,
                                 link: str = "tool0") -> IKBatchResult:
        """All 8 IK branches for poses X (N, 4, 4) of ``link``, vectorised over N.

        ``seed`` ((6,) or (N, 6), default 0) only fills the joints left free at a
        singularity. The rotations are assumed orthonormal (not checked, for speed).
        """
        index = self._frame_index.get(link)
        if index is None or index < _LINK6:
            raise UnknownLinkError(link, self.ik_frame_names)
        X = np.asarray(X, dtype=float)
        if X.ndim != 3 or X.shape[1:] != (4, 4):
            raise InvalidPoseError(f"X: expected shape (N, 4, 4), got {X.shape}")
        n = X.shape[0]
        if not np.isfinite(X).all():
            raise InvalidPoseError("X: contains NaN or infinity")
        if seed is None:
            seed_array = np.zeros(6)
        else:
            seed_array = np.asarray(seed, dtype=float)
            if seed_array.shape not in ((6,), (n, 6)) or not np.all(np.isfinite(seed_array)):
                raise InvalidJointStateError(
                    f"seed: expected finite shape (6,) or ({n}, 6), got {seed_array.shape}")
        if index != _TOOL and index != _FLANGE:
            X = X @ _matrix(self._fixed[index][1])
        return self._ik_batch.solve(X, seed_array, index == _TOOL)


def _matrix(values: tuple[float, ...]) -> np.ndarray:
    """4x4 pose from 12 floats (row-major top 3x4)."""
    return np.array((*values, *_LAST_ROW)).reshape(4, 4)
