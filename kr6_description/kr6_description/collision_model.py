"""Self-collision model of the KR 6-2: the URDF's collision cylinders in Pinocchio (coal),
and which pairs of links need no check.

A pair of links is never checked when it is

* ``Adjacent``: parent and child in the URDF tree, links without geometry contracted
  (``link_6`` and ``tool0`` are adjacent through the geometry-less ``flange``), as
  MoveIt Setup Assistant computes it; or
* ``Never``: proven never to collide anywhere within the joint limits. The relative pose
  of two links depends only on the joints between them; a branch and bound over those
  joints' ranges evaluates the distance at the centre of a box of joint values and
  discards the box when the distance exceeds the most any point of the outer link can
  move within it (``sum_k rho_k w_k``: ``w_k`` the box half-width of joint k, ``rho_k``
  a bound of the distance of the outer link's points from joint k's axis). A pair whose
  proof needs more than :data:`PROOF_BUDGET` distance evaluations stays checked.

Both lists come from the parameter file through the generated URDF, so the SRDF
(:mod:`kr6_description.srdf`) and the checker (:mod:`kr6_kinematics.collision`) disable
exactly the same pairs.
"""

from __future__ import annotations

import heapq
import itertools
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from kr6_description.model import PerModelCache, RobotModel, Tool, default_model
from kr6_description.pinocchio_model import build_pinocchio_model
from kr6_description.urdf import robot_urdf

#: A pair is "Never" only if proven at least this far apart (m) everywhere.
NEVER_CLEARANCE = 1e-4
#: Distance evaluations allowed for the proof of one link pair.
PROOF_BUDGET = 20000

ADJACENT = "Adjacent"
NEVER = "Never"


@dataclass(frozen=True)
class DisabledPair:
    """Two links never checked against each other; ``reason`` as in an SRDF
    (``Adjacent`` or ``Never``)."""

    link1: str
    link2: str
    reason: str


@dataclass(frozen=True)
class CollisionModel:
    """The robot (``pin_model``) and its collision geometry (``geometry``, no pairs yet).

    ``links`` are the links with collision geometry in URDF order; ``disabled`` the
    link pairs that need no check.
    """

    urdf: str
    pin_model: pin.Model
    geometry: pin.GeometryModel
    links: tuple[str, ...]
    disabled: tuple[DisabledPair, ...]

    def link_of(self, geometry_index: int) -> str:
        """Link (URDF name) carrying geometry object ``geometry_index``."""
        frame = self.geometry.geometryObjects[geometry_index].parentFrame
        return self.pin_model.frames[frame].name


def adjacent_links(urdf: str, with_geometry: set[str]) -> set[frozenset[str]]:
    """Pairs of links with geometry that are parent and child once links without
    geometry are contracted (their neighbours become neighbours of each other)."""
    root = ET.fromstring(urdf)
    graph: dict[str, set[str]] = {link.get("name"): set() for link in root.findall("link")}
    for joint in root.findall("joint"):
        parent, child = joint.find("parent").get("link"), joint.find("child").get("link")
        graph[parent].add(child)
        graph[child].add(parent)
    for link in graph:
        if link in with_geometry:
            continue
        for a, b in itertools.combinations(set(graph[link]), 2):
            graph[a].add(b)
            graph[b].add(a)
    return {frozenset((a, b)) for a in with_geometry for b in graph[a] if b in with_geometry}


class _PairProof:
    """Branch and bound: is the distance of two links positive over the joint limits?"""

    def __init__(self, cm_model: pin.Model, geometry: pin.GeometryModel,
                 inner: list[int], outer: list[int], q_min: np.ndarray, q_max: np.ndarray
                 ) -> None:
        self.model = cm_model
        self.data = cm_model.createData()
        self.geometry = geometry.copy()
        self.geometry.removeAllCollisionPairs()
        for i in inner:
            for j in outer:
                self.geometry.addCollisionPair(pin.CollisionPair(min(i, j), max(i, j)))
        self.geometry_data = pin.GeometryData(self.geometry)
        objects = geometry.geometryObjects
        first = objects[inner[0]].parentJoint
        last = objects[outer[0]].parentJoint
        self.joints = list(range(first + 1, last + 1))
        reach = max(float(np.linalg.norm(objects[j].placement.translation))
                    + math.hypot(objects[j].geometry.halfLength, objects[j].geometry.radius)
                    for j in outer)
        offsets = [float(np.linalg.norm(cm_model.jointPlacements[m].translation))
                   for m in range(cm_model.njoints)]
        self.rho = np.array([sum(offsets[k + 1:last + 1]) + reach for k in self.joints])
        index = [k - 1 for k in self.joints]
        self.index = index
        self.lo = q_min[index]
        self.hi = np.minimum(q_max[index], q_min[index] + 2 * math.pi)
        self.q = np.zeros(cm_model.nq)
        self.evaluations = 0

    def distance(self, centre: np.ndarray) -> float:
        """Least distance (m) of the two links at joint values ``centre``
        (``computeDistances`` returns the index of the closest geometry pair)."""
        self.evaluations += 1
        self.q[self.index] = centre
        closest = pin.computeDistances(self.model, self.data, self.geometry,
                                       self.geometry_data, self.q)
        return self.geometry_data.distanceResults[closest].min_distance

    def never_collides(self) -> bool:
        """True if proven apart by NEVER_CLEARANCE everywhere; False if a collision was
        found or the budget ran out."""
        if not self.joints:
            return self.distance(np.zeros(0)) > NEVER_CLEARANCE
        centre, half = (self.lo + self.hi) / 2, (self.hi - self.lo) / 2
        d = self.distance(centre)
        if d <= 0.0:
            return False
        order = itertools.count()
        heap = [(d - self.rho @ half, next(order), centre, half)]
        while heap:
            bound, _, centre, half = heapq.heappop(heap)
            if bound > NEVER_CLEARANCE:
                return True
            if self.evaluations >= PROOF_BUDGET:
                return False
            k = int(np.argmax(self.rho * half))
            half = half.copy()
            half[k] /= 2
            for sign in (-1.0, 1.0):
                child = centre.copy()
                child[k] += sign * half[k]
                d = self.distance(child)
                if d <= 0.0:
                    return False
                heapq.heappush(heap, (d - self.rho @ half, next(order), child, half))
        return True


def _build(model: RobotModel, tool: Tool) -> CollisionModel:
    urdf = robot_urdf(model, tool)
    pin_model = build_pinocchio_model(model, tool)
    geometry = pin.buildGeomFromUrdfString(pin_model, urdf, pin.COLLISION)
    link_of = [pin_model.frames[o.parentFrame].name for o in geometry.geometryObjects]
    links = tuple(dict.fromkeys(link_of))
    adjacent = adjacent_links(urdf, set(links))
    disabled = []
    for a, b in itertools.combinations(links, 2):
        if frozenset((a, b)) in adjacent:
            disabled.append(DisabledPair(a, b, ADJACENT))
            continue
        inner = [i for i, name in enumerate(link_of) if name == a]
        outer = [i for i, name in enumerate(link_of) if name == b]
        if geometry.geometryObjects[inner[0]].parentJoint > \
                geometry.geometryObjects[outer[0]].parentJoint:
            inner, outer = outer, inner
        proof = _PairProof(pin_model, geometry, inner, outer, np.asarray(model.q_min),
                           np.asarray(model.q_max))
        if proof.never_collides():
            disabled.append(DisabledPair(a, b, NEVER))
    return CollisionModel(urdf=urdf, pin_model=pin_model, geometry=geometry, links=links,
                          disabled=tuple(disabled))


_COLLISION_MODELS: PerModelCache[CollisionModel] = PerModelCache(_build)


def collision_model(model: RobotModel | None = None, tool: str | Tool | None = None
                    ) -> CollisionModel:
    """The collision model of ``model`` (default the shipped one) carrying ``tool``.

    The pair analysis takes a few tenths of a second (0.36 s with the milling spindle);
    its result is kept per model object and tool for the life of the process (models are
    immutable). The nodes that check collisions (kinematics_server, motion_server) build it
    in their constructor, not at their first request.
    """
    return _COLLISION_MODELS.get(default_model() if model is None else model, tool)
