"""A serial chain from a URDF (MODEL.md section 8): joints root to tip and the rigid bodies they carry.

The URDF is parsed by ``urdf_parser_py`` (urdfdom-py), a ``.xacro`` file
expanded by ``xacro`` first. :func:`chain_from_urdf` walks from the root
link to the tip link: every revolute or continuous joint on the way is a
chain joint; fixed joints are kept as constant transforms. Every link on
the chain carries its own inertia and, rigidly, that of the links hanging
off it (through fixed joints, or through movable joints off the chain,
which are held at position 0). Prismatic, planar and floating joints on
the chain are refused, as are impossible inertias, each with the URDF
element named.
"""

from __future__ import annotations

import io
import math
from contextlib import redirect_stderr
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ModelSpecError


@dataclass(frozen=True)
class Body:
    """A rigid body in the frame of the chain joint that carries it (or the root frame).

    Attributes
    ----------
    link : URDF link name.
    frame : index of the carrying chain joint, -1 for the root.
    transform : (4, 4) the body's inertial frame in the carrying frame.
    mass : kg.
    inertia : (3, 3) about its centroid, in its inertial frame, kg m^2.
    """

    link: str
    frame: int
    transform: np.ndarray
    mass: float
    inertia: np.ndarray


@dataclass(frozen=True)
class Chain:
    """Joints from the root link to the tip link and the bodies they move.

    Attributes
    ----------
    root, tip : link names.
    joint_names : the chain joints (revolute or continuous), root to tip.
    origins : (n, 4, 4) each joint's frame in the previous joint's frame (the root's for the first),
        fixed joints between them folded in.
    axes : (n, 3) unit rotation axes, in each joint's frame.
    tip_transform : (4, 4) the tip link's frame in the last joint's frame (the root's without joints).
    bodies : every rigid body that moves with the chain.
    body_arrays : the same, stacked (:func:`stack_bodies`).
    other_joints : the URDF's movable joints off the chain, which the model holds at position 0 (a robot's driver
        publishes them beside the chain's).
    """

    root: str
    tip: str
    joint_names: tuple[str, ...]
    origins: np.ndarray
    axes: np.ndarray
    tip_transform: np.ndarray
    bodies: tuple[Body, ...]
    body_arrays: "BodyArrays"  # the bodies stacked, for the compiled kinematics
    other_joints: tuple[str, ...] = ()

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

@dataclass(frozen=True)
class BodyArrays:
    """A chain's bodies, stacked: b bodies, n joints."""

    carrier: np.ndarray  # (b,) index of the carrying joint, -1 for the root
    carried: np.ndarray  # (b, n) which joints move each body
    transforms: np.ndarray  # (b, 4, 4) inertial frames in the carrying frames
    masses: np.ndarray  # (b,) kg
    inertias: np.ndarray  # (b, 3, 3) about the centroids, inertial axes


def stack_bodies(bodies, n_joints: int) -> BodyArrays:
    """The bodies as stacked arrays."""
    carrier = np.array([b.frame for b in bodies], dtype=int)
    return BodyArrays(carrier, np.arange(n_joints)[None, :] <= carrier[:, None],
                      np.array([b.transform for b in bodies]).reshape(-1, 4, 4),
                      np.array([b.mass for b in bodies], dtype=float),
                      np.array([b.inertia for b in bodies]).reshape(-1, 3, 3))


def rotation_rpy(rpy) -> np.ndarray:
    """URDF fixed-axis roll, pitch, yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def transform(xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(4, 4) homogeneous transform."""
    T = np.eye(4)
    T[:3, :3] = rotation_rpy(rpy)
    T[:3, 3] = np.asarray(xyz, dtype=float)
    return T


def _pose(origin) -> np.ndarray:
    if origin is None:
        return np.eye(4)
    return transform(origin.xyz if origin.xyz is not None else (0, 0, 0),
                     origin.rpy if origin.rpy is not None else (0, 0, 0))


def load_urdf_text(path: str | Path, xacro_args: dict[str, str] | None = None) -> str:
    """The URDF XML of a ``.urdf`` file, or of a ``.xacro`` file expanded by xacro with ``xacro_args`` (its
    ``xacro:arg`` values, as ``xacro FILE name:=value`` takes them)."""
    path = Path(path)
    if path.suffix == ".xacro":
        import xacro

        try:
            return xacro.process_file(str(path), mappings=dict(xacro_args or {})).toxml()
        except Exception as err:  # noqa: BLE001 - xacro raises its own and XML errors
            raise ModelSpecError("urdf", f"{path}: xacro failed: {err}") from err
    try:
        return path.read_text(encoding="utf-8")
    except OSError as err:
        raise ModelSpecError("urdf", f"cannot read {path}: {err.strerror or err}") from err


def _parse(xml: str, where: str):
    from urdf_parser_py.urdf import URDF

    noise = io.StringIO()
    try:
        with redirect_stderr(noise):  # urdf_parser_py prints what it skips; the errors below say what matters
            return URDF.from_xml_string(xml)
    except Exception as err:  # noqa: BLE001 - lxml and urdf_parser_py raise several kinds
        raise ModelSpecError("urdf", f"{where} does not parse as URDF: {err}") from err


def _inertia_of(link) -> tuple[float, np.ndarray, np.ndarray] | None:
    """(mass, inertial frame, centroidal inertia) of a link, None for a link without <inertial> (a frame)."""
    inertial = link.inertial
    if inertial is None:
        return None
    mass = float(inertial.mass) if inertial.mass is not None else 0.0
    if not (math.isfinite(mass) and mass > 0.0):
        raise ModelSpecError("urdf", f"link {link.name!r}: <mass> must be positive, got {mass}")
    i = inertial.inertia
    if i is None:
        raise ModelSpecError("urdf", f"link {link.name!r}: <inertial> without <inertia>")
    tensor = np.array([[i.ixx, i.ixy, i.ixz], [i.ixy, i.iyy, i.iyz], [i.ixz, i.iyz, i.izz]], dtype=float)
    if not np.isfinite(tensor).all():
        raise ModelSpecError("urdf", f"link {link.name!r}: <inertia> must be finite")
    principal = np.linalg.eigvalsh(tensor)
    scale = max(float(np.abs(principal).max()), 1e-300)
    if principal.min() < -1e-9 * scale:
        raise ModelSpecError("urdf", f"link {link.name!r}: <inertia> is not positive semi-definite "
                                  f"(principal moments {principal.tolist()})")
    a, b, c = principal
    if a + b < c - 1e-9 * scale:  # a rigid body's principal moments obey the triangle inequality
        raise ModelSpecError("urdf", f"link {link.name!r}: <inertia> breaks the triangle inequality "
                                  f"(principal moments {principal.tolist()}: {a:.6g} + {b:.6g} < {c:.6g})")
    return mass, _pose(inertial.origin), tensor


def chain_from_urdf(xml: str, root: str, tip: str, where: str = "urdf") -> Chain:
    """The chain from link ``root`` to link ``tip`` of a URDF document.

    Raises
    ------
    ModelSpecError
        If the URDF does not parse, a link is missing, the tip is not below
        the root, a chain joint is prismatic, planar or floating, or an
        inertia is impossible.
    """
    robot = _parse(xml, where)
    links = robot.link_map
    for key, name in (("chain.root", root), ("chain.tip", tip)):
        if name not in links:
            raise ModelSpecError(key, f"{where} has no link {name!r} (links: {', '.join(sorted(links))})")
    parent_joint = {joint.child: joint for joint in robot.joints}
    path = []  # joints from the tip up to the root
    link = tip
    while link != root:
        joint = parent_joint.get(link)
        if joint is None:
            raise ModelSpecError("chain.tip", f"link {tip!r} is not reachable from the root {root!r} in {where}")
        path.append(joint)
        link = joint.parent
    path.reverse()
    on_chain = {root} | {joint.child for joint in path}

    names, origins, axes = [], [], []
    frame_of = {root: (-1, np.eye(4))}  # link -> (carrying chain joint, link frame in that joint's frame)
    pending = np.eye(4)  # fixed transforms since the last chain joint
    for joint in path:
        key = f"joint {joint.name!r}"
        T = pending @ _pose(joint.origin)
        if joint.type in ("revolute", "continuous"):
            axis = np.array(joint.axis if joint.axis is not None else (1.0, 0.0, 0.0), dtype=float)
            norm = float(np.linalg.norm(axis))
            if not (math.isfinite(norm) and norm > 0):
                raise ModelSpecError("urdf", f"{key}: <axis> must be a non-zero vector, got {axis.tolist()}")
            names.append(joint.name)
            origins.append(T)
            axes.append(axis / norm)
            pending = np.eye(4)
            frame_of[joint.child] = (len(names) - 1, np.eye(4))
        elif joint.type == "fixed":
            pending = T
            frame_of[joint.child] = (len(names) - 1, T)
        else:
            raise ModelSpecError("urdf", f"{key} on the chain is {joint.type}: only revolute, continuous and "
                                         "fixed joints are modelled")

    # off-chain links hang rigidly (at their zero position) from the chain link they descend from
    children: dict[str, list] = {}
    for joint in robot.joints:
        children.setdefault(joint.parent, []).append(joint)
    stack = list(on_chain)
    while stack:
        link = stack.pop()
        frame, T = frame_of[link]
        for joint in children.get(link, []):
            if joint.child in on_chain or joint.child in frame_of:
                continue
            frame_of[joint.child] = (frame, T @ _pose(joint.origin))
            stack.append(joint.child)

    bodies = []
    for link, (frame, T) in frame_of.items():
        inertia = _inertia_of(links[link])
        if inertia is not None:
            mass, local, tensor = inertia
            bodies.append(Body(link, frame, T @ local, mass, tensor))
    others = tuple(j.name for j in robot.joints if j.type not in ("fixed", "floating") and j.name not in names)
    return Chain(root, tip, tuple(names), np.array(origins).reshape(-1, 4, 4), np.array(axes).reshape(-1, 3),
                 frame_of[tip][1], tuple(bodies), stack_bodies(bodies, len(names)), others)


def chain_from_links(links) -> Chain:
    """The chain of a planar model file's ``links`` (MODEL.md section 2): each link a rod along its joint's x axis in
    the x-z plane, every joint a rotation about -y, so that positive angles lift a forward-pointing link.

    The root frame is the first joint's; joint i + 1 sits ``links[i].length`` along link i, the tip at the last
    link's end. A link's ``sign`` (+-1) turns its axis and its ``offset`` (rad) its joint's zero, so the chain's
    positions are the JointState's, as a URDF's are. Each centroidal inertia is the planar one about y (and z: a
    rod's moments; the one about its own axis is 0), which a motion in the plane is all that sees.
    """
    names, origins, axes, bodies = [], [], [], []
    along = 0.0
    for i, link in enumerate(links):
        names.append(link.name)
        origins.append(transform((along, 0.0, 0.0), (0.0, -link.offset, 0.0)))  # pitch is about +y
        axes.append((0.0, -link.sign, 0.0))
        bodies.append(Body(link.name, i, transform((link.com, 0.0, 0.0)), link.mass,
                           np.diag([0.0, link.inertia, link.inertia])))
        along = link.length
    return Chain("arm_mount", "tip", tuple(names), np.array(origins).reshape(-1, 4, 4), np.array(axes, dtype=float),
                 transform((along, 0.0, 0.0)), tuple(bodies), stack_bodies(bodies, len(names)))


#: the link name of a model file's payload among a chain's bodies
PAYLOAD_LINK = "mobman_payload"


def with_payload(chain: Chain, mass: float, com) -> Chain:
    """The chain with a point mass ``mass`` (kg) at ``com`` (m, in the tip link's frame) in place of any payload it
    carries: a tool the URDF lacks."""
    from dataclasses import replace

    bodies = [b for b in chain.bodies if b.link != PAYLOAD_LINK]
    if mass > 0.0:
        bodies.append(Body(PAYLOAD_LINK, chain.n_joints - 1, chain.tip_transform @ transform(tuple(com)), float(mass),
                           np.zeros((3, 3))))
    return replace(chain, bodies=tuple(bodies), body_arrays=stack_bodies(bodies, chain.n_joints))
