"""Model files of spatial chains: a URDF, the chain in it, each joint's flexibility, the base.

```yaml
model: full_car                      # nonwheeled | quarter_car | half_car | full_car
urdf: arm.urdf                       # relative to this file; .xacro expanded (with xacro_args: {name: value})
chain: {root: base_link, tip: tool0}
joints:                              # every chain joint
  shoulder_pan_joint: {stiffness: 4.0e4, damping: 25.0}
  wrist_3_joint: {rigid: true}
body:                                # wheeled: the sprung body
  mass: 95.0
  inertia: {roll: 4.1, pitch: 9.7}   # kg m^2 about its CG
  mount: {xyz: [0.21, -0.05, 0.24], rpy: [0, 0, 0.25]}   # chain root in the body frame (origin at the CG)
suspensions:                         # each corner {x, y, stiffness, damping}, from the CG
  - {x: 0.52, y: 0.31, stiffness: 2.9e4, damping: 1.1e3}
road: {type: exponential, variance: 1.4e-4, alpha: 0.41, track_correlation: 0.55}
base_excitation:                     # non-wheeled: root-frame accelerations of the root origin, white
  intensity: {x: 0.2, y: 0.1, z: 1.0, roll: 0.01, pitch: 0.03, yaw: 0.0}
```

Joint positions are the URDF's, in chain order (MODEL.md section 8). A
quarter car has one corner, a half car two on the centre line (front
first), a full car three or more off it, left (y > 0) and right (y < 0)
wheels on their own road tracks.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, Mapping, NamedTuple

import numpy as np

from .chain import Chain, chain_from_links, chain_from_urdf, load_urdf_text, transform, with_payload
from ..errors import ModelSpecError
from .spec import (ImuMount, LimitsSpec, ModelSpec, ModulationSpec, RoadSpec, _check_keys, _mapping, _number,
                   _parse_road, parse_imu_mount, parse_limits, parse_model, parse_modulation, read_model_file,
                   vector3)

#: the base's six acceleration axes, in the order of the mass matrix's base columns
BASE_AXES = ("x", "y", "z", "roll", "pitch", "yaw")

#: free body coordinates of each wheeled base: name -> column of the base twist [v (3), w (3)]
BODY_COORDINATES = {"quarter_car": ("heave",), "half_car": ("heave", "pitch"),
                    "full_car": ("heave", "roll", "pitch")}
BODY_COLUMNS = {"heave": 2, "roll": 3, "pitch": 4}
WHEELED_KINDS = tuple(BODY_COORDINATES)


@dataclass(frozen=True)
class SpatialJointSpec:
    """One chain joint: torsional stiffness N m/rad and damping N m s/rad, or rigid."""

    name: str
    stiffness: float = 0.0
    damping: float = 0.0
    rigid: bool = False


@dataclass(frozen=True)
class CornerSpec:
    """One wheel's suspension: (x, y) from the CG in m, vertical stiffness N/m, damping N s/m."""

    x: float
    y: float
    stiffness: float
    damping: float

    @property
    def track(self) -> int:
        """Road track under the wheel: 0 left (y >= 0; the one track of quarter and half cars), 1 right."""
        return 0 if self.y >= 0.0 else 1


@dataclass(frozen=True, eq=False)
class VehicleSpec:
    """The sprung body of a wheeled base, its corners and the road.

    Attributes
    ----------
    mass : kg.
    roll_inertia, pitch_inertia : kg m^2 about the CG (x and y axes).
    mount : (4, 4) the chain root's frame in the body frame (origin at the CG, x forward, z up).
    corners : the suspensions.
    road : each track's profile.
    track_correlation : rho of the left and right tracks (1 with one track).
    """

    mass: float
    roll_inertia: float
    pitch_inertia: float
    mount: np.ndarray
    corners: tuple[CornerSpec, ...]
    road: RoadSpec
    track_correlation: float = 1.0


@dataclass(frozen=True)
class PayloadSpec:
    """A point mass at the tip (a tool the URDF lacks): ``mass`` kg at ``com`` m in the tip link's frame."""

    mass: float = 0.0
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True, eq=False)
class SpatialModelSpec:
    """A spatial chain model: the URDF chain, its joints' flexibility, the base and its excitation."""

    model: str
    chain: Chain
    joints: tuple[SpatialJointSpec, ...]
    intensities: tuple[float, ...]  # (6,) base acceleration intensities, BASE_AXES order (non-wheeled)
    name: str = ""
    urdf: str = ""
    vehicle: VehicleSpec | None = None
    limits: LimitsSpec = LimitsSpec()
    imu: ImuMount = ImuMount()
    modulation: ModulationSpec | None = None  # a shaken base's envelope of its white noise (None: stationary)
    plane: bool = False  # a planar model file's chain: in the x-z plane, every joint about -y
    payload: PayloadSpec = PayloadSpec()  # already among the chain's bodies

    spatial = True

    @property
    def wheeled(self) -> bool:
        return self.vehicle is not None

    @property
    def road(self) -> RoadSpec | None:
        """The road under a wheeled model (as a planar model's ``road``), None for a shaken base."""
        return self.vehicle.road if self.vehicle is not None else None

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.chain.joint_names

    @property
    def n_links(self) -> int:
        return self.chain.n_joints

    # derived once: a spatial update asks for the coordinates several times (docs/fast-paths.md)
    @cached_property
    def flexible_joints(self) -> tuple[SpatialJointSpec, ...]:
        return tuple(j for j in self.joints if not j.rigid)

    @cached_property
    def flexible_indices(self) -> tuple[int, ...]:
        return tuple(i for i, j in enumerate(self.joints) if not j.rigid)

    @cached_property
    def flexible_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.flexible_joints)

    @property
    def base_coordinates(self) -> tuple[str, ...]:
        """The free body coordinates (heave, roll, pitch; none for a shaken base)."""
        return BODY_COORDINATES.get(self.model, ())

    @cached_property
    def coordinates(self) -> tuple[str, ...]:
        return self.base_coordinates + self.flexible_names


_TOP_KEYS = {"model", "name", "description", "urdf", "xacro_args", "chain", "joints", "base_excitation", "body",
             "suspensions", "road", "limits", "imu", "payload"}
_WHEELED_KEYS = ("body", "suspensions", "road", "limits")


def is_spatial(data: Any) -> bool:
    """True for a decoded model file of a URDF chain (it names a URDF, or a chain in the robot's own)."""
    return isinstance(data, Mapping) and ("urdf" in data or "chain" in data)


def needs_robot_description(data: Any) -> bool:
    """True for a spatial model file without ``urdf``: the URDF comes from the robot (``robot_description``)."""
    return is_spatial(data) and "urdf" not in data


class ModelSource(NamedTuple):
    """A decoded model file; ``spec`` its model, or None while it waits for the robot's URDF (:meth:`with_urdf`)."""

    data: dict
    base_dir: Path
    spec: SpatialModelSpec | None

    @property
    def waiting(self) -> bool:
        return self.spec is None

    def with_urdf(self, urdf_text: str) -> SpatialModelSpec:
        """The model with the robot's URDF (a ``robot_description``)."""
        return parse_spatial_model(self.data, self.base_dir, urdf_text=urdf_text)


def read_model_source(path: str | Path) -> ModelSource:
    """A model file (a path), parsed unless it takes its URDF from the robot (:func:`needs_robot_description`).

    Raises
    ------
    ModelSpecError
        For a file that cannot be read, or a bad model, naming the key.
    """
    path = Path(path)
    data = read_model_file(path)
    base = path.resolve().parent
    return ModelSource(data, base, None if needs_robot_description(data) else parse_any_model(data, base))


def parse_spatial_model(data: Any, base_dir: str | Path = ".", urdf_text: str | None = None) -> SpatialModelSpec:
    """Validate a decoded spatial model mapping (URDF paths relative to ``base_dir``).

    ``urdf_text``: the robot's URDF (a ``robot_description``) for a model file without ``urdf``.

    Raises
    ------
    ModelSpecError
        Naming the key, or the URDF element, and the reason.
    """
    data = _mapping(data, "(top level)")
    kind = data.get("model")
    if kind != "nonwheeled" and kind not in WHEELED_KINDS:
        raise ModelSpecError("model", f"unknown model {kind!r} (expected one of: nonwheeled, "
                                      f"{', '.join(WHEELED_KINDS)})")
    _check_keys(data, _TOP_KEYS, "")
    name = data.get("name", "")
    if not isinstance(name, str):
        raise ModelSpecError("name", "must be a string")
    if "urdf" in data:
        urdf = data["urdf"]
        if not isinstance(urdf, str) or not urdf:
            raise ModelSpecError("urdf", f"must be a path to a .urdf or .xacro file, got {urdf!r}")
        path = _urdf_path(urdf, base_dir)
        xml = load_urdf_text(path, _xacro_args(data.get("xacro_args"), path))
    elif urdf_text is None:
        raise ModelSpecError("urdf", "missing: a path to the robot's URDF (or run the node, which takes the URDF "
                                     "from robot_description)")
    else:
        path, xml = "robot_description", urdf_text
    chain_data = _mapping(data.get("chain"), "chain")
    _check_keys(chain_data, {"root", "tip"}, "chain")
    for key in ("root", "tip"):
        if not isinstance(chain_data.get(key), str):
            raise ModelSpecError(f"chain.{key}", "required: a link name of the URDF")
    chain = chain_from_urdf(xml, chain_data["root"], chain_data["tip"], where=path)
    if not chain.n_joints:
        raise ModelSpecError("chain", f"no revolute or continuous joint between {chain.root!r} and {chain.tip!r}")
    joints = _parse_joints(data.get("joints"), chain)
    payload = _parse_payload(data.get("payload"))
    chain = with_payload(chain, payload.mass, payload.com)
    if kind == "nonwheeled":
        for key in _WHEELED_KEYS:
            if key in data:
                raise ModelSpecError(key, "not used by a nonwheeled model (its base accelerations are given)")
        intensities, modulation = _parse_base_excitation(data.get("base_excitation"))
        return SpatialModelSpec(kind, chain, joints, intensities, name, path, imu=parse_imu_mount(data.get("imu")),
                                modulation=modulation, payload=payload)
    if "base_excitation" in data:
        raise ModelSpecError("base_excitation", f"not used by a {kind} model (the road excites it)")
    return SpatialModelSpec(kind, chain, joints, (0.0,) * len(BASE_AXES), name, path,
                            _parse_vehicle(data, kind), parse_limits(data.get("limits")),
                            parse_imu_mount(data.get("imu")), payload=payload)


def _urdf_path(urdf: str, base_dir) -> str:
    """The file of the model file's ``urdf``: relative to the model file, absolute, ``file://`` or, as a robot's
    description package names it, ``package://PACKAGE/path`` (found by ament's index, AMENT_PREFIX_PATH)."""
    if urdf.startswith("file://"):
        return urdf[len("file://"):]
    if urdf.startswith("package://"):
        package, _, rest = urdf[len("package://"):].partition("/")
        try:
            from ament_index_python.packages import get_package_share_directory
        except ImportError as err:
            raise ModelSpecError("urdf", f"{urdf}: package:// needs ament_index_python (ROS 2's)") from err
        try:
            return str(Path(get_package_share_directory(package)) / rest)
        except (KeyError, OSError) as err:  # PackageNotFoundError is a KeyError; no AMENT_PREFIX_PATH an OSError
            raise ModelSpecError("urdf", f"{urdf}: package {package!r} not found in AMENT_PREFIX_PATH "
                                         f"({os.environ.get('AMENT_PREFIX_PATH') or 'not set'}): source the "
                                         f"workspace that installs it") from err
    return str(Path(urdf) if Path(urdf).is_absolute() else Path(base_dir) / urdf)


def _xacro_args(data: Any, path: str) -> dict[str, str]:
    """The optional ``xacro_args: {name: value}`` of a ``.xacro`` urdf (its ``xacro:arg`` values; a bool as xacro
    reads it, true or false)."""
    if data is None:
        return {}
    if not path.endswith(".xacro"):
        raise ModelSpecError("xacro_args", f"only for a .xacro urdf, not {path}")
    if not isinstance(data, dict):
        raise ModelSpecError("xacro_args", "must map xacro argument names to values")
    args = {}
    for name, value in data.items():
        if not isinstance(value, (str, int, float, bool)):
            raise ModelSpecError(f"xacro_args.{name}", f"must be a string, number or bool, got {value!r}")
        args[str(name)] = str(value).lower() if isinstance(value, bool) else str(value)
    return args


def _parse_payload(data: Any) -> PayloadSpec:
    """The optional ``payload: {mass, com}`` (kg; m in the tip link's frame)."""
    if data is None:
        return PayloadSpec()
    data = _mapping(data, "payload")
    _check_keys(data, {"mass", "com"}, "payload")
    mass = _number(data, "mass", "payload")
    if not mass >= 0.0:
        raise ModelSpecError("payload.mass", f"must be >= 0 kg, got {mass}")
    com = data.get("com", [0.0, 0.0, 0.0])
    if (not isinstance(com, (list, tuple)) or len(com) != 3
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in com)):
        raise ModelSpecError("payload.com", f"must be [x, y, z] in m (the tip link's frame), got {com!r}")
    return PayloadSpec(float(mass), tuple(float(v) for v in com))


def _parse_joints(data: Any, chain: Chain) -> tuple[SpatialJointSpec, ...]:
    data = _mapping(data, "joints")
    joints = []
    for joint in chain.joint_names:
        path_key = f"joints.{joint}"
        if joint not in data:
            raise ModelSpecError(path_key, "missing: every chain joint needs {stiffness, damping} or {rigid: true}")
        item = _mapping(data[joint], path_key)
        _check_keys(item, {"stiffness", "damping", "rigid"}, path_key)
        rigid = item.get("rigid", False)
        if not isinstance(rigid, bool):
            raise ModelSpecError(f"{path_key}.rigid", f"must be true or false, got {rigid!r}")
        if rigid:
            if "stiffness" in item or "damping" in item:
                raise ModelSpecError(path_key, "a rigid joint takes no stiffness or damping")
            joints.append(SpatialJointSpec(joint, rigid=True))
            continue
        joints.append(SpatialJointSpec(joint, _number(item, "stiffness", path_key, positive=True),
                                       _number(item, "damping", path_key, nonnegative=True)))
    extra = sorted(set(data) - set(chain.joint_names))
    if extra:
        raise ModelSpecError(f"joints.{extra[0]}", f"not a revolute or continuous joint of the chain "
                                                   f"{chain.root} -> {chain.tip} ({', '.join(chain.joint_names)})")
    if all(j.rigid for j in joints):
        raise ModelSpecError("joints", "every chain joint is rigid: nothing can vibrate")
    return tuple(joints)


def _parse_base_excitation(data: Any) -> tuple[tuple[float, ...], ModulationSpec | None]:
    exc = _mapping(data, "base_excitation")
    _check_keys(exc, {"intensity", "modulation"}, "base_excitation")
    intensity = _mapping(exc.get("intensity"), "base_excitation.intensity")
    _check_keys(intensity, set(BASE_AXES), "base_excitation.intensity")
    return (tuple(_number(intensity, axis, "base_excitation.intensity", required=False, nonnegative=True)
                  for axis in BASE_AXES), parse_modulation(exc.get("modulation"), "base_excitation.modulation"))


def _parse_vehicle(data: Mapping[str, Any], kind: str) -> VehicleSpec:
    for key in ("body", "suspensions", "road"):
        if key not in data:
            raise ModelSpecError(key, f"missing required key for a {kind} model")
    body = _mapping(data["body"], "body")
    _check_keys(body, {"mass", "inertia", "mount"}, "body")
    mass = _number(body, "mass", "body", positive=True)
    needed = [c for c in BODY_COORDINATES[kind] if c != "heave"]
    inertia = _mapping(body.get("inertia", {}), "body.inertia")
    _check_keys(inertia, {"roll", "pitch"}, "body.inertia")
    roll, pitch = (_number(inertia, axis, "body.inertia", required=axis in needed, positive=axis in needed,
                           nonnegative=True) for axis in ("roll", "pitch"))
    mount = _mapping(body.get("mount", {}), "body.mount")
    _check_keys(mount, {"xyz", "rpy"}, "body.mount")
    mount_frame = transform(vector3(mount, "xyz", "body.mount"), vector3(mount, "rpy", "body.mount"))
    corners = _parse_corners(data["suspensions"], kind)
    road_data = dict(_mapping(data["road"], "road"))
    rho = 1.0
    if kind == "full_car":
        if "track_correlation" not in road_data:
            raise ModelSpecError("road.track_correlation", "missing required key for a full_car: the correlation "
                                                           "of the left and right tracks' profiles, -1 to 1")
        rho = _number(road_data, "track_correlation", "road")
        if not -1.0 <= rho <= 1.0:
            raise ModelSpecError("road.track_correlation", f"must be within [-1, 1], got {rho}")
        del road_data["track_correlation"]
    elif "track_correlation" in road_data:
        raise ModelSpecError("road.track_correlation", f"a {kind} runs on one track")
    return VehicleSpec(mass, roll, pitch, mount_frame, corners, _parse_road(road_data, "road"), rho)


def _parse_corners(data: Any, kind: str) -> tuple[CornerSpec, ...]:
    if not isinstance(data, list):
        raise ModelSpecError("suspensions", f"must be a list of corners, got {type(data).__name__}")
    fewest, most = {"quarter_car": (1, 1), "half_car": (2, 2), "full_car": (3, None)}[kind]
    if not fewest <= len(data) <= (most or len(data)):
        wanted = f"exactly {fewest}" if most else f"{fewest} or more"
        raise ModelSpecError("suspensions", f"a {kind} needs {wanted} corner(s), got {len(data)}")
    corners = []
    for i, item in enumerate(data):
        path = f"suspensions[{i}]"
        item = _mapping(item, path)
        _check_keys(item, {"x", "y", "stiffness", "damping"}, path)
        x = _number(item, "x", path, required=kind != "quarter_car")
        y = _number(item, "y", path, required=kind == "full_car")
        if kind != "full_car" and y != 0.0:
            raise ModelSpecError(f"{path}.y", f"a {kind}'s wheels run on the centre line (y = 0), got {y}")
        if kind == "full_car" and y == 0.0:
            raise ModelSpecError(f"{path}.y", "a full_car wheel is on the left (y > 0) or right (y < 0) track")
        corners.append(CornerSpec(x, y, _number(item, "stiffness", path, positive=True),
                                  _number(item, "damping", path, nonnegative=True)))
    if kind == "half_car" and not corners[0].x > 0.0 > corners[1].x:
        raise ModelSpecError("suspensions", f"a half_car's front corner is ahead of the CG (x > 0) and its rear "
                                            f"behind (x < 0), got x = {corners[0].x}, {corners[1].x}")
    if kind == "full_car":
        support = np.array([[1.0, c.y, -c.x] for c in corners])
        if np.linalg.matrix_rank(support) < 3:
            raise ModelSpecError("suspensions", "the corners lie on one line: nothing holds the body in roll or "
                                                "pitch")
    return tuple(corners)


def planar_as_chain(planar: ModelSpec) -> SpatialModelSpec:
    """A planar model as the chain model every algorithm takes (MODEL.md sections 2 and 8): its links a chain in the
    x-z plane (:func:`~mobman_ros.core.model.chain.chain_from_links`), its body, suspensions and road a vehicle whose
    corners stand on the centre line, its base accelerations (x, z, pitch) three of the six axes.

    Raises
    ------
    ModelSpecError
        If a link's ``sign`` is not +-1 (a chain's joint turns by its position, not a multiple of it).
    """
    for i, link in enumerate(planar.links):
        if abs(link.sign) != 1.0:
            raise ModelSpecError(f"links[{i}].sign", f"must be 1 or -1 (theta = sign * position + offset), got "
                                                     f"{link.sign:g}")
    chain = chain_from_links(planar.links)
    joints = tuple(SpatialJointSpec(link.name, link.stiffness, link.damping) for link in planar.links)
    if not planar.wheeled:
        be = planar.base_excitation
        # the planar pitch (about -y) is the spatial pitch's negative: an intensity is the same for both
        intensities = (be.intensity_x, 0.0, be.intensity_z, 0.0, be.intensity_pitch, 0.0)
        return SpatialModelSpec("nonwheeled", chain, joints, intensities, planar.name, imu=planar.imu,
                                modulation=be.modulation, plane=True)
    body = planar.body
    corners = tuple(CornerSpec(s.x, 0.0, s.stiffness, s.damping) for s in planar.suspensions)
    vehicle = VehicleSpec(body.mass, 0.0, body.pitch_inertia, transform((body.mount[0], 0.0, body.mount[1])),
                          corners, planar.road)
    return SpatialModelSpec(planar.model, chain, joints, (0.0,) * len(BASE_AXES), planar.name, vehicle=vehicle,
                            limits=planar.limits, imu=planar.imu, plane=True)


def as_chain(spec: ModelSpec | SpatialModelSpec) -> SpatialModelSpec:
    """The chain model of a model: itself, or a planar :class:`ModelSpec`'s (:func:`planar_as_chain`)."""
    return spec if isinstance(spec, SpatialModelSpec) else planar_as_chain(spec)


def parse_any_model(data: Any, base_dir: str | Path = ".", urdf_text: str | None = None) -> SpatialModelSpec:
    """The chain model of a decoded model file: a URDF chain's (:func:`parse_spatial_model`) or a planar ``links``
    file's (:func:`planar_as_chain`)."""
    if is_spatial(data):
        return parse_spatial_model(data, base_dir, urdf_text)
    return planar_as_chain(parse_model(data))


def load_any_model(path: str | Path) -> SpatialModelSpec:
    """The chain model of a YAML model file (a path, or the name of a bundled config), planar or URDF; URDF paths are
    relative to the file."""
    from ...resources import model_file

    path = model_file(path)
    return parse_any_model(read_model_file(path), path.resolve().parent)


def corrected_model_data(data: Mapping[str, Any], spec: SpatialModelSpec, base_dir: str | Path,
                         out_dir: str | Path) -> dict[str, Any]:
    """A decoded model file (read from ``base_dir``) with ``spec``'s joint stiffness and damping (and a planar model's
    link masses, centroids and inertias) in place of its own: the same schema, so every tool loads it. A relative
    ``urdf`` is rewritten relative to ``out_dir``, where the new file goes (absolute when that climbs more than one
    directory: a file written far from its URDF).
    """
    import copy
    import os

    out = copy.deepcopy(dict(data))
    joints = {j.name: j for j in spec.joints}
    if not is_spatial(data):
        bodies = {b.link: b for b in spec.chain.bodies}
        for link in out["links"]:
            joint, body = joints[link["name"]], bodies[link["name"]]
            link.update(stiffness=joint.stiffness, damping=joint.damping, mass=float(body.mass),
                        com=float(body.transform[0, 3]), inertia=float(body.inertia[1, 1]))
        return out
    if spec.payload.mass > 0.0 or "payload" in out:
        out["payload"] = {"mass": spec.payload.mass, "com": list(spec.payload.com)}
    entries = out.setdefault("joints", {})
    for joint in spec.flexible_joints:
        entry = dict(entries.get(joint.name) or {})
        entry.update(stiffness=joint.stiffness, damping=joint.damping)
        entries[joint.name] = entry
    urdf = out.get("urdf")
    if isinstance(urdf, str) and not Path(urdf).is_absolute():
        target = (Path(base_dir) / urdf).resolve()
        try:
            relative = os.path.relpath(target, Path(out_dir).resolve())
        except ValueError:  # another drive (Windows): no relative path
            relative = ""
        out["urdf"] = relative if relative and not relative.startswith(os.path.join("..", "..")) else str(target)
    return out


def write_model_data(path: str | Path, data: Mapping[str, Any], comment: str = "") -> None:
    """Write a decoded model file as YAML, ``comment`` as its first line."""
    import yaml

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text((f"# {comment}\n" if comment else "") + yaml.safe_dump(dict(data), sort_keys=False),
                    encoding="utf-8")
