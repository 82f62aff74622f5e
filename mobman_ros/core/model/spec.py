"""Model description: plain typed data, parsed and validated at the boundary.

A model file (YAML, SI units) describes the robot; see ``config/*.yaml`` and
the README for the schema. :func:`parse_model` turns the decoded mapping into
a :class:`ModelSpec`, rejecting anything malformed with a
:class:`~mobman_ros.core.errors.ModelSpecError` that names the key and the
reason; :func:`model_to_dict` is its inverse, so a corrected model written by
a tool loads in every other tool.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..errors import ModelSpecError

MODEL_KINDS = ("nonwheeled", "quarter_car", "half_car")

#: ISO 8608 class geometric means of Gd(n0) at n0 = 0.1 cycle/m, m^3.
ISO8608_GD_N0 = {
    "A": 16e-6, "B": 64e-6, "C": 256e-6, "D": 1024e-6,
    "E": 4096e-6, "F": 16384e-6, "G": 65536e-6, "H": 262144e-6,
}
ISO8608_N0 = 0.1  # cycles/m
DEFAULT_CUTOFF_WAVELENGTH = 100.0  # m


@dataclass(frozen=True)
class LinkSpec:
    """One rigid link and the flexible joint at its base (SI units).

    Attributes
    ----------
    name : JointState name of the joint at this link's base.
    length : m, joint to next joint (or tip).
    mass : kg.
    com : m, from the joint to the centroid along the link.
    inertia : kg m^2, centroidal.
    stiffness : N m / rad, joint torsional stiffness.
    damping : N m s / rad, joint torsional damping.
    sign, offset : model angle ``theta = sign * position + offset`` (rad).
    """

    name: str
    length: float
    mass: float
    com: float
    inertia: float
    stiffness: float
    damping: float
    sign: float = 1.0
    offset: float = 0.0

    @property
    def first_moment(self) -> float:
        """kg m, ``mass * com``."""
        return self.mass * self.com

    @property
    def joint_inertia(self) -> float:
        """kg m^2, inertia about the joint, ``inertia + mass * com**2``."""
        return self.inertia + self.mass * self.com ** 2


@dataclass(frozen=True)
class BodySpec:
    """Vehicle body of a wheeled model.

    Attributes
    ----------
    mass : kg.
    pitch_inertia : kg m^2 about the CG (used by the half car).
    mount : (x, z) of the first joint from the body CG, m.
    """

    mass: float
    pitch_inertia: float = 0.0
    mount: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True)
class SuspensionSpec:
    """One suspension: stiffness N/m, damping N s/m, x from the CG in m."""

    stiffness: float
    damping: float
    x: float = 0.0


@dataclass(frozen=True)
class RoadSpec:
    """Road roughness with exponential correlation R(dx) = variance e^{-alpha|dx|}.

    An ISO 8608 class is stored with its class letter and cutoff; it maps
    onto the same exponential model (MODEL.md section 4).
    """

    type: str
    variance: float  # m^2
    alpha: float  # 1/m
    road_class: str | None = None
    cutoff_wavelength: float | None = None  # m


@dataclass(frozen=True)
class ModulationSpec:
    """Envelope Omega(t) = W (e^{-a1 t} - e^{-a2 t}) of modulated white noise."""

    W: float
    a1: float  # 1/s
    a2: float  # 1/s


@dataclass(frozen=True)
class BaseExcitationSpec:
    """White base accelerations of a non-wheeled model.

    Intensities q in E[a(t) a(t')] = q delta(t - t'): (m/s^2)^2 s for x and z,
    (rad/s^2)^2 s for pitch. The axes are taken as independent.
    """

    intensity_x: float = 0.0
    intensity_z: float = 0.0
    intensity_pitch: float = 0.0
    modulation: ModulationSpec | None = None

    @property
    def intensities(self) -> tuple[float, float, float]:
        """(x, z, pitch) intensities."""
        return (self.intensity_x, self.intensity_z, self.intensity_pitch)


@dataclass(frozen=True)
class LimitsSpec:
    """The vehicle's physical range (wheeled models): odometry beyond it is rejected as a fault.

    Attributes
    ----------
    max_speed : m/s, forward or backward.
    max_accel : m/s^2, forward acceleration or braking.
    """

    max_speed: float | None = None
    max_accel: float | None = None


@dataclass(frozen=True)
class ImuMount:
    """Where a base IMU sits (the model file's ``imu``): its origin ``xyz`` (m) and axes ``rpy`` (rad, URDF
    convention) in the body frame of a wheeled model (x forward, y left, z up, origin at the CG), the chain root's
    frame of a shaken base. The default: at the origin, with its axes."""

    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    placed: bool = field(default=False, compare=False)  # the model file places one (an ``imu`` key)

    @property
    def rotation(self) -> np.ndarray:
        """(3, 3) the IMU's axes in the body frame (columns)."""
        from .chain import rotation_rpy

        return rotation_rpy(self.rpy)


@dataclass(frozen=True)
class ModelSpec:
    """A whole robot: arm links base to tip, and its base."""

    model: str
    links: tuple[LinkSpec, ...]
    body: BodySpec | None = None
    suspensions: tuple[SuspensionSpec, ...] = ()
    road: RoadSpec | None = None
    base_excitation: BaseExcitationSpec | None = None
    name: str = ""
    limits: LimitsSpec = LimitsSpec()
    imu: ImuMount = ImuMount()

    spatial = False  # a planar chain (SpatialModelSpec: a URDF chain)

    def __hash__(self) -> int:
        # the spec keys the builder's caches on every update: hash the tree once
        try:
            return self.__dict__["_hash"]
        except KeyError:
            value = hash(tuple(getattr(self, f.name) for f in fields(self)))
            object.__setattr__(self, "_hash", value)
            return value

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state.pop("_hash", None)  # string hashes differ between processes
        return state

    @property
    def wheeled(self) -> bool:
        """True for the quarter and half car."""
        return self.model != "nonwheeled"

    @property
    def n_links(self) -> int:
        """Number of links (and flexible joints)."""
        return len(self.links)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """JointState names, base to tip."""
        return tuple(link.name for link in self.links)

    def model_angles(self, positions) -> np.ndarray:
        """Model angles theta = sign * position + offset (rad) of JointState positions, last axis in link order."""
        signs = np.array([link.sign for link in self.links])
        return signs * np.asarray(positions, dtype=float) + np.array([link.offset for link in self.links])

    def joint_positions(self, theta) -> np.ndarray:
        """JointState positions of model angles (the inverse of :meth:`model_angles`)."""
        offsets = np.array([link.offset for link in self.links])
        return (np.asarray(theta, dtype=float) - offsets) / np.array([link.sign for link in self.links])

    @property
    def base_coordinates(self) -> tuple[str, ...]:
        """Names of the free base coordinates (empty, heave, heave + pitch)."""
        return {"nonwheeled": (), "quarter_car": ("heave",),
                "half_car": ("heave", "pitch")}[self.model]

    @property
    def coordinates(self) -> tuple[str, ...]:
        """Names of all free coordinates, base first."""
        return self.base_coordinates + self.joint_names

    @property
    def wheelbase(self) -> float:
        """m, front to rear suspension (half car only, else 0)."""
        if self.model != "half_car":
            return 0.0
        return self.suspensions[0].x - self.suspensions[1].x


# --------------------------------------------------------------------------
# parsing


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _number(data: Mapping[str, Any], key: str, path: str, *, required: bool = True,
            default: float | None = None, positive: bool = False,
            nonnegative: bool = False) -> float:
    full = f"{path}.{key}" if path else key
    if key not in data:
        if required:
            raise ModelSpecError(full, "missing required key")
        return float(default) if default is not None else 0.0
    value = data[key]
    if not _is_number(value):
        raise ModelSpecError(full, f"must be a number, got {type(value).__name__} {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ModelSpecError(full, f"must be finite, got {value}")
    if positive and value <= 0.0:
        raise ModelSpecError(full, f"must be > 0, got {value}")
    if nonnegative and value < 0.0:
        raise ModelSpecError(full, f"must be >= 0, got {value}")
    return value


def _mapping(data: Any, path: str) -> Mapping[str, Any]:
    if not isinstance(data, Mapping):
        raise ModelSpecError(path, f"must be a mapping, got {type(data).__name__}")
    return data


def _check_keys(data: Mapping[str, Any], allowed: set[str], path: str) -> None:
    for key in data:
        if key not in allowed:
            full = f"{path}.{key}" if path else str(key)
            raise ModelSpecError(full, f"unknown key (expected one of: {', '.join(sorted(allowed))})")


_LINK_KEYS = {"name", "length", "mass", "com", "inertia", "stiffness", "damping", "sign", "offset"}


def _parse_link(data: Any, path: str) -> LinkSpec:
    data = _mapping(data, path)
    _check_keys(data, _LINK_KEYS, path)
    if "name" not in data:
        raise ModelSpecError(f"{path}.name", "missing required key")
    name = data["name"]
    if not isinstance(name, str) or not name:
        raise ModelSpecError(f"{path}.name", "must be a non-empty string")
    length = _number(data, "length", path, positive=True)
    mass = _number(data, "mass", path, positive=True)
    com = _number(data, "com", path, nonnegative=True)
    if com > length:
        raise ModelSpecError(f"{path}.com", f"centroid {com} m lies outside the link (length {length} m)")
    inertia = _number(data, "inertia", path, nonnegative=True)
    stiffness = _number(data, "stiffness", path, positive=True)
    damping = _number(data, "damping", path, nonnegative=True)
    sign = _number(data, "sign", path, required=False, default=1.0)
    if sign == 0.0:
        raise ModelSpecError(f"{path}.sign", "must be non-zero (theta = sign * position + offset)")
    offset = _number(data, "offset", path, required=False, default=0.0)
    return LinkSpec(name, length, mass, com, inertia, stiffness, damping, sign, offset)


def _parse_road(data: Any, path: str) -> RoadSpec:
    data = _mapping(data, path)
    if "type" not in data:
        raise ModelSpecError(f"{path}.type", "missing required key (exponential or iso8608)")
    kind = data["type"]
    if kind == "exponential":
        _check_keys(data, {"type", "variance", "alpha"}, path)
        return RoadSpec("exponential", _number(data, "variance", path, positive=True),
                        _number(data, "alpha", path, positive=True))
    if kind == "iso8608":
        _check_keys(data, {"type", "class", "cutoff_wavelength"}, path)
        if "class" not in data:
            raise ModelSpecError(f"{path}.class", "missing required key (A to H)")
        road_class = data["class"]
        if not isinstance(road_class, str) or road_class.upper() not in ISO8608_GD_N0:
            raise ModelSpecError(f"{path}.class", f"unknown ISO 8608 road class {road_class!r} (expected A to H)")
        cutoff = _number(data, "cutoff_wavelength", path, required=False,
                         default=DEFAULT_CUTOFF_WAVELENGTH, positive=True)
        variance, alpha = iso8608_to_exponential(road_class.upper(), cutoff)
        return RoadSpec("iso8608", variance, alpha, road_class.upper(), cutoff)
    raise ModelSpecError(f"{path}.type", f"unknown road type {kind!r} (expected exponential or iso8608)")


def iso8608_to_exponential(road_class: str, cutoff_wavelength: float) -> tuple[float, float]:
    """Map an ISO 8608 class onto the exponential road model.

    Gd(n) = Gd(n0) (n / n0)^-2 with a low-wavenumber cutoff n_c = alpha/(2 pi)
    equals the exponential model with Gd(n0) n0^2 = sigma2 alpha / pi^2.

    Returns
    -------
    (variance m^2, alpha 1/m)
    """
    gd_n0 = ISO8608_GD_N0[road_class]
    alpha = 2.0 * math.pi / cutoff_wavelength
    variance = gd_n0 * ISO8608_N0 ** 2 * math.pi ** 2 / alpha
    return variance, alpha


def _parse_base_excitation(data: Any, path: str) -> BaseExcitationSpec:
    data = _mapping(data, path)
    _check_keys(data, {"intensity", "modulation"}, path)
    if "intensity" not in data:
        raise ModelSpecError(f"{path}.intensity", "missing required key")
    ipath = f"{path}.intensity"
    intensity = _mapping(data["intensity"], ipath)
    _check_keys(intensity, {"x", "z", "pitch"}, ipath)
    qx = _number(intensity, "x", ipath, required=False, nonnegative=True)
    qz = _number(intensity, "z", ipath, required=False, nonnegative=True)
    qp = _number(intensity, "pitch", ipath, required=False, nonnegative=True)
    return BaseExcitationSpec(qx, qz, qp, parse_modulation(data.get("modulation"), f"{path}.modulation"))


def parse_modulation(data: Any, path: str) -> ModulationSpec | None:
    """The optional envelope ``{W, a1, a2}`` of a shaken base's white noise (None: stationary)."""
    if data is None:
        return None
    mod = _mapping(data, path)
    _check_keys(mod, {"W", "a1", "a2"}, path)
    w = _number(mod, "W", path, positive=True)
    a1 = _number(mod, "a1", path, positive=True)
    a2 = _number(mod, "a2", path, positive=True)
    if not a1 < a2:
        raise ModelSpecError(f"{path}.a2", f"must exceed a1 ({a1}), got {a2}")
    return ModulationSpec(w, a1, a2)


_TOP_KEYS = {"model", "name", "description", "links", "body", "suspensions", "road", "base_excitation", "limits",
             "imu"}


def vector3(data: Mapping[str, Any], key: str, path: str) -> tuple[float, float, float]:
    """``data[key]``: three finite numbers (default zeros)."""
    value = data.get(key, [0.0, 0.0, 0.0])
    if (not isinstance(value, (list, tuple)) or len(value) != 3
            or not all(_is_number(v) and math.isfinite(v) for v in value)):
        raise ModelSpecError(f"{path}.{key}", f"must be three finite numbers, got {value!r}")
    return tuple(float(v) for v in value)


def parse_imu_mount(data: Any) -> ImuMount:
    """The optional ``imu: {xyz, rpy}`` of a model file."""
    if data is None:
        return ImuMount()
    data = _mapping(data, "imu")
    _check_keys(data, {"xyz", "rpy"}, "imu")
    return ImuMount(vector3(data, "xyz", "imu"), vector3(data, "rpy", "imu"), placed=True)


def parse_limits(data: Any) -> LimitsSpec:
    """The optional ``limits`` mapping of a wheeled model (None: no limits given)."""
    if data is None:
        return LimitsSpec()
    data = _mapping(data, "limits")
    _check_keys(data, {"max_speed", "max_accel"}, "limits")
    return LimitsSpec(*(_number(data, key, "limits", positive=True) if key in data else None
                        for key in ("max_speed", "max_accel")))


def parse_model(data: Any) -> ModelSpec:
    """Validate a decoded model mapping and build a :class:`ModelSpec`.

    Raises
    ------
    ModelSpecError
        On a missing or unknown key, a wrong type or an impossible value.
    """
    data = _mapping(data, "(top level)")
    _check_keys(data, _TOP_KEYS, "")
    if "model" not in data:
        raise ModelSpecError("model", f"missing required key ({', '.join(MODEL_KINDS)})")
    kind = data["model"]
    if kind not in MODEL_KINDS:
        raise ModelSpecError("model", f"unknown model {kind!r} (expected one of: {', '.join(MODEL_KINDS)})")
    name = data.get("name", "")
    if not isinstance(name, str):
        raise ModelSpecError("name", "must be a string")

    if "links" not in data:
        raise ModelSpecError("links", "missing required key")
    raw_links = data["links"]
    if not isinstance(raw_links, list) or not raw_links:
        raise ModelSpecError("links", "must be a non-empty list of links, base to tip")
    links = tuple(_parse_link(item, f"links[{i}]") for i, item in enumerate(raw_links))
    seen: set[str] = set()
    for i, link in enumerate(links):
        if link.name in seen:
            raise ModelSpecError(f"links[{i}].name", f"duplicate joint name {link.name!r}")
        seen.add(link.name)

    wheeled = kind != "nonwheeled"
    if not wheeled:
        for key in ("body", "suspensions", "road", "limits"):
            if key in data:
                raise ModelSpecError(key, "not used by a nonwheeled model (its base accelerations are given)")
        if "base_excitation" not in data:
            raise ModelSpecError("base_excitation", "missing required key for a nonwheeled model")
        return ModelSpec(kind, links, base_excitation=_parse_base_excitation(data["base_excitation"], "base_excitation"),
                         name=name, imu=parse_imu_mount(data.get("imu")))

    if "base_excitation" in data:
        raise ModelSpecError("base_excitation", f"not used by a {kind} model (the road excites it)")
    limits = parse_limits(data.get("limits"))
    if "body" not in data:
        raise ModelSpecError("body", f"missing required key for a {kind} model")
    bdata = _mapping(data["body"], "body")
    _check_keys(bdata, {"mass", "pitch_inertia", "mount"}, "body")
    body_mass = _number(bdata, "mass", "body", positive=True)
    if kind == "half_car":
        pitch_inertia = _number(bdata, "pitch_inertia", "body", positive=True)
    else:
        pitch_inertia = _number(bdata, "pitch_inertia", "body", required=False, nonnegative=True)
    mount = bdata.get("mount", [0.0, 0.0])
    if (not isinstance(mount, (list, tuple)) or len(mount) != 2
            or not all(_is_number(v) and math.isfinite(v) for v in mount)):
        raise ModelSpecError("body.mount", f"must be [x, z] in m, got {mount!r}")
    body = BodySpec(body_mass, pitch_inertia, (float(mount[0]), float(mount[1])))

    if "suspensions" not in data:
        raise ModelSpecError("suspensions", f"missing required key for a {kind} model")
    raw_susp = data["suspensions"]
    expected = 1 if kind == "quarter_car" else 2
    if not isinstance(raw_susp, list) or len(raw_susp) != expected:
        got = len(raw_susp) if isinstance(raw_susp, list) else type(raw_susp).__name__
        raise ModelSpecError("suspensions", f"a {kind} needs exactly {expected} suspension(s), got {got}")
    suspensions = []
    for i, item in enumerate(raw_susp):
        path = f"suspensions[{i}]"
        item = _mapping(item, path)
        _check_keys(item, {"stiffness", "damping", "x"}, path)
        suspensions.append(SuspensionSpec(
            _number(item, "stiffness", path, positive=True),
            _number(item, "damping", path, nonnegative=True),
            _number(item, "x", path, required=(kind == "half_car"), default=0.0)))
    if kind == "half_car":
        if not suspensions[0].x > 0.0:
            raise ModelSpecError("suspensions[0].x", f"front suspension must be ahead of the CG (x > 0), got {suspensions[0].x}")
        if not suspensions[1].x < 0.0:
            raise ModelSpecError("suspensions[1].x", f"rear suspension must be behind the CG (x < 0), got {suspensions[1].x}")

    if "road" not in data:
        raise ModelSpecError("road", f"missing required key for a {kind} model")
    road = _parse_road(data["road"], "road")
    return ModelSpec(kind, links, body=body, suspensions=tuple(suspensions), road=road, name=name, limits=limits,
                     imu=parse_imu_mount(data.get("imu")))


def load_model(path: str | Path) -> ModelSpec:
    """Read and validate a YAML model file of a planar model.

    Raises
    ------
    ModelSpecError
        If the file cannot be read or parsed, or the model is invalid.
    """
    data = read_model_file(path)
    if isinstance(data, Mapping) and ("urdf" in data or "chain" in data):
        raise ModelSpecError("urdf", f"{path} is a URDF chain model: this command takes planar models so far "
                                     "(mobman-covariance and the tip_variance node take both)")
    return parse_model(data)


def _yaml_loader():
    """A safe YAML loader that reads ``3.0e4`` as the number YAML 1.2 says it is (PyYAML, YAML 1.1, reads a string)."""
    import re

    import yaml

    class Loader(yaml.SafeLoader):
        pass

    Loader.add_implicit_resolver("tag:yaml.org,2002:float", re.compile(
        r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"), list("-+0123456789"))
    return Loader


def read_model_file(path: str | Path) -> Any:
    """The decoded YAML of a model file (no validation): a path, or the name of a bundled config."""
    import yaml

    from ...resources import model_file

    path = model_file(path)
    try:
        data = yaml.load(path.read_text(encoding="utf-8"), Loader=_yaml_loader())
    except OSError as err:
        raise ModelSpecError("", f"cannot read model file {path}: {err.strerror or err}") from err
    except yaml.YAMLError as err:
        raise ModelSpecError("", f"model file {path} is not valid YAML: {err}") from err
    if data is None:
        raise ModelSpecError("", f"model file {path} is empty")
    return data


def model_to_dict(spec: ModelSpec) -> dict[str, Any]:
    """Inverse of :func:`parse_model`: a mapping that parses back to ``spec``."""
    out: dict[str, Any] = {"model": spec.model}
    if spec.name:
        out["name"] = spec.name
    out["links"] = [
        {"name": l.name, "length": l.length, "mass": l.mass, "com": l.com, "inertia": l.inertia,
         "stiffness": l.stiffness, "damping": l.damping, "sign": l.sign, "offset": l.offset}
        for l in spec.links
    ]
    if spec.body is not None:
        body: dict[str, Any] = {"mass": spec.body.mass, "mount": list(spec.body.mount)}
        if spec.model == "half_car" or spec.body.pitch_inertia:
            body["pitch_inertia"] = spec.body.pitch_inertia
        out["body"] = body
    if spec.suspensions:
        out["suspensions"] = [{"stiffness": s.stiffness, "damping": s.damping, "x": s.x}
                              for s in spec.suspensions]
    if spec.road is not None:
        if spec.road.type == "iso8608":
            out["road"] = {"type": "iso8608", "class": spec.road.road_class,
                           "cutoff_wavelength": spec.road.cutoff_wavelength}
        else:
            out["road"] = {"type": "exponential", "variance": spec.road.variance, "alpha": spec.road.alpha}
    limits = {key: value for key, value in (("max_speed", spec.limits.max_speed),
                                             ("max_accel", spec.limits.max_accel)) if value is not None}
    if limits:
        out["limits"] = limits
    if spec.base_excitation is not None:
        be = spec.base_excitation
        exc: dict[str, Any] = {"intensity": {"x": be.intensity_x, "z": be.intensity_z, "pitch": be.intensity_pitch}}
        if be.modulation is not None:
            exc["modulation"] = {"W": be.modulation.W, "a1": be.modulation.a1, "a2": be.modulation.a2}
        out["base_excitation"] = exc
    if spec.imu.placed or spec.imu != ImuMount():
        out["imu"] = {"xyz": list(spec.imu.xyz), "rpy": list(spec.imu.rpy)}
    return out


__all__ = [
    "MODEL_KINDS", "ISO8608_GD_N0", "LinkSpec", "BodySpec", "SuspensionSpec", "RoadSpec",
    "ModulationSpec", "BaseExcitationSpec", "LimitsSpec", "ImuMount", "ModelSpec", "parse_model", "load_model",
    "model_to_dict", "iso8608_to_exponential",
]
