"""The dynamic parameters identification fits, read from and written into the one chain model.

A parameter is named ``<joint>.<kind>``:

* ``stiffness`` (N m/rad) and ``damping`` (N m s/rad) of every flexible joint, for every model;
* ``mass`` (kg), ``first_moment`` (mass times the centroid's distance along the link, kg m) and
  ``joint_inertia`` (about the joint, kg m^2) of the link a planar model's joint carries (the thesis's
  parameters, MODEL.md section 6). A URDF's inertias are known: its joints' stiffness is absolute.
* ``payload.mass`` (kg) and ``payload.com_x``, ``_y``, ``_z`` (m, the tip link's frame) of a point mass at
  the tip, a tool the URDF lacks (``payload.com`` names the three).

K, C, the mass matrix and the base inputs are linear in the joint and link parameters, so central
differences of the linearisation are exact up to rounding; a payload's centroid enters quadratically.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..errors import CoreError
from ..model.chain import Body, stack_bodies, transform, with_payload
from ..model.robot import PayloadSpec, SpatialModelSpec

JOINT_KINDS = ("stiffness", "damping")
LINK_KINDS = ("mass", "first_moment", "joint_inertia")
KINDS = JOINT_KINDS + LINK_KINDS
PAYLOAD = ("payload.mass", "payload.com_x", "payload.com_y", "payload.com_z")
#: the scale of a payload parameter whose nominal value is 0 (a relative deviation has no meaning there)
PAYLOAD_SCALE = {"payload.mass": 1.0, "payload.com_x": 0.1, "payload.com_y": 0.1, "payload.com_z": 0.1}


class IdentificationError(CoreError):
    """Identification cannot proceed or did not converge (says why)."""


def kinds_of(spec: SpatialModelSpec) -> tuple[str, ...]:
    """The kinds a model's joints have: a planar model's links' inertial parameters too."""
    return KINDS if spec.plane else JOINT_KINDS


def parameter_names(spec: SpatialModelSpec, kinds: tuple[str, ...] | None = None) -> list[str]:
    """``<joint>.<kind>`` for every flexible joint, base to tip, and every kind of ``kinds`` the model has."""
    have = kinds_of(spec)
    kinds = have if kinds is None else tuple(k for k in kinds if k in have)
    return [f"{name}.{kind}" for name in spec.flexible_names for kind in kinds]


def expand_names(names: list[str]) -> list[str]:
    """``payload.com`` as its three components; every other name as it is."""
    return [part for name in names for part in (PAYLOAD[1:] if name == "payload.com" else (name,))]


def split_name(spec: SpatialModelSpec, name: str) -> tuple[int, str]:
    """(chain index of the joint, kind) of a parameter name; (-1, the name) for a payload parameter.

    Raises
    ------
    IdentificationError
        Naming the joints and kinds the model has.
    """
    if name in PAYLOAD:
        return -1, name
    joint, _, kind = name.rpartition(".")
    kinds = kinds_of(spec)
    if kind not in kinds or joint not in spec.flexible_names:
        raise IdentificationError(f"unknown parameter {name!r}: expected <joint>.<kind>, joints "
                                  f"{', '.join(spec.flexible_names)}, kinds {', '.join(kinds)}; or "
                                  f"{', '.join(PAYLOAD)} (payload.com: the three)")
    return spec.joint_names.index(joint), kind


def _link_body(spec: SpatialModelSpec, index: int) -> tuple[int, Body]:
    """The body a planar model's joint ``index`` carries, and its place among the chain's bodies."""
    for k, body in enumerate(spec.chain.bodies):
        if body.frame == index:
            return k, body
    raise IdentificationError(f"joint {spec.joint_names[index]!r} carries no body")


def _link_values(body: Body) -> dict[str, float]:
    com = body.transform[:3, 3]
    return {"mass": body.mass, "first_moment": body.mass * float(com[0]),
            "joint_inertia": float(body.inertia[1, 1]) + body.mass * float(com @ com)}


def parameter_values(spec: SpatialModelSpec, names: list[str]) -> np.ndarray:
    """Current values of the named parameters (SI)."""
    out = []
    for name in names:
        index, kind = split_name(spec, name)
        if kind in PAYLOAD:
            out.append((spec.payload.mass, *spec.payload.com)[PAYLOAD.index(kind)])
        elif kind in JOINT_KINDS:
            out.append(getattr(spec.joints[index], kind))
        else:
            out.append(_link_values(_link_body(spec, index)[1])[kind])
    return np.array(out, dtype=float)


def with_parameters(spec: SpatialModelSpec, names: list[str], values) -> SpatialModelSpec:
    """The model with the named parameters set; a planar link keeps its geometry: com = first_moment / mass, centroidal
    inertia = joint_inertia - mass com^2."""
    joints = list(spec.joints)
    links: dict[int, dict[str, float]] = {}
    payload = [spec.payload.mass, *spec.payload.com]
    for name, value in zip(names, values):
        index, kind = split_name(spec, name)
        if kind in PAYLOAD:
            payload[PAYLOAD.index(kind)] = float(value)
        elif kind in JOINT_KINDS:
            joints[index] = replace(joints[index], **{kind: float(value)})
        else:
            links.setdefault(index, _link_values(_link_body(spec, index)[1]))[kind] = float(value)
    changed = replace(spec, joints=tuple(joints))
    if payload != [spec.payload.mass, *spec.payload.com]:
        chain = with_payload(spec.chain, payload[0], payload[1:])
        changed = replace(changed, chain=chain, payload=PayloadSpec(payload[0], tuple(payload[1:])))
    if not links:
        return changed
    spec = changed
    bodies = list(spec.chain.bodies)
    for index, p in links.items():
        k, body = _link_body(spec, index)
        mass = p["mass"]
        com = p["first_moment"] / mass if mass != 0.0 else 0.0
        inertia = p["joint_inertia"] - mass * com ** 2
        bodies[k] = Body(body.link, body.frame, transform((com, 0.0, 0.0)), mass, np.diag([0.0, inertia, inertia]))
    chain = replace(spec.chain, bodies=tuple(bodies), body_arrays=stack_bodies(bodies, spec.chain.n_joints))
    return replace(spec, joints=tuple(joints), chain=chain)


def parameter_scales(spec: SpatialModelSpec, names: list[str]) -> np.ndarray:
    """The scale of each parameter: its value, or for a payload parameter at 0 its ``PAYLOAD_SCALE``."""
    values = parameter_values(spec, names)
    return np.array([PAYLOAD_SCALE[n] if n in PAYLOAD and v == 0.0 else abs(v) if v != 0.0 else 1.0
                     for n, v in zip(names, values)])


def link_length(spec: SpatialModelSpec, index: int) -> float:
    """A planar link's length: from its joint to the next (or to the tip)."""
    chain = spec.chain
    following = chain.origins[index + 1] if index + 1 < chain.n_joints else chain.tip_transform
    return float(following[0, 3])


def unphysical(spec: SpatialModelSpec) -> str:
    """Why the model is not physical (a stiffness <= 0, a negative damping, a planar link's mass <= 0, its centroid off
    the link or a negative inertia), or "" when it is."""
    if not spec.payload.mass >= 0.0:
        return f"payload.mass must be >= 0, got {spec.payload.mass:g}"
    for joint in spec.flexible_joints:
        if not joint.stiffness > 0.0:
            return f"{joint.name}.stiffness must be positive, got {joint.stiffness:g}"
        if not joint.damping >= 0.0:
            return f"{joint.name}.damping must be >= 0, got {joint.damping:g}"
    if spec.plane:
        for index, name in enumerate(spec.joint_names):
            _, body = _link_body(spec, index)
            com = float(body.transform[0, 3])
            if not (body.mass > 0.0 and 0.0 <= com <= link_length(spec, index) and body.inertia[1, 1] >= 0.0):
                return f"{name}: the link's mass must be positive, its centroid on the link, its inertia >= 0"
    return ""
