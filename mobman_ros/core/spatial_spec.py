"""Model files of spatial chains: a URDF, the chain in it, each joint's flexibility, the base's excitation.

```yaml
model: nonwheeled
urdf: arm.urdf                       # relative to this file; .xacro expanded
chain: {root: base_link, tip: tool0}
joints:                              # every chain joint
  shoulder_pan_joint: {stiffness: 4.0e4, damping: 25.0}
  wrist_3_joint: {rigid: true}
base_excitation:                     # root-frame accelerations of the root origin, white
  intensity: {x: 0.2, y: 0.1, z: 1.0, roll: 0.01, pitch: 0.03, yaw: 0.0}
```

Joint positions are the URDF's, in chain order. So far the non-wheeled
base only (MODEL.md section 8); wheeled spatial models are refused with
that said.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from .chain import Chain, chain_from_urdf, load_urdf_text
from .errors import ModelSpecError
from .spec import ModelSpec, _check_keys, _mapping, _number, parse_model, read_model_file

#: the base's six acceleration axes, in the order of the mass matrix's base columns
BASE_AXES = ("x", "y", "z", "roll", "pitch", "yaw")


@dataclass(frozen=True)
class SpatialJointSpec:
    """One chain joint: torsional stiffness N m/rad and damping N m s/rad, or rigid."""

    name: str
    stiffness: float = 0.0
    damping: float = 0.0
    rigid: bool = False


@dataclass(frozen=True, eq=False)
class SpatialModelSpec:
    """A spatial chain model: the URDF chain, its joints' flexibility, the base excitation."""

    model: str
    chain: Chain
    joints: tuple[SpatialJointSpec, ...]
    intensities: tuple[float, ...]  # (6,) base acceleration intensities, BASE_AXES order
    name: str = ""
    urdf: str = ""

    wheeled = False
    spatial = True

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.chain.joint_names

    @property
    def n_links(self) -> int:
        return self.chain.n_joints

    @property
    def flexible_joints(self) -> tuple[SpatialJointSpec, ...]:
        return tuple(j for j in self.joints if not j.rigid)

    @property
    def flexible_indices(self) -> tuple[int, ...]:
        return tuple(i for i, j in enumerate(self.joints) if not j.rigid)

    @property
    def flexible_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.flexible_joints)

    @property
    def coordinates(self) -> tuple[str, ...]:
        return self.flexible_names


_TOP_KEYS = {"model", "name", "description", "urdf", "chain", "joints", "base_excitation"}


def is_spatial(data: Any) -> bool:
    """True for a decoded model file that names a URDF."""
    return isinstance(data, Mapping) and "urdf" in data


def parse_spatial_model(data: Any, base_dir: str | Path = ".") -> SpatialModelSpec:
    """Validate a decoded spatial model mapping (URDF paths relative to ``base_dir``).

    Raises
    ------
    ModelSpecError
        Naming the key, or the URDF element, and the reason.
    """
    data = _mapping(data, "(top level)")
    kind = data.get("model")
    if kind in ("quarter_car", "half_car", "full_car"):
        raise ModelSpecError("model", f"a URDF chain on a {kind} is not modelled yet: only model: nonwheeled "
                                      "takes a urdf so far")
    if kind != "nonwheeled":
        raise ModelSpecError("model", f"must be nonwheeled for a URDF chain, got {kind!r}")
    _check_keys(data, _TOP_KEYS, "")
    name = data.get("name", "")
    if not isinstance(name, str):
        raise ModelSpecError("name", "must be a string")
    urdf = data["urdf"]
    if not isinstance(urdf, str) or not urdf:
        raise ModelSpecError("urdf", f"must be a path to a .urdf or .xacro file, got {urdf!r}")
    path = Path(urdf) if Path(urdf).is_absolute() else Path(base_dir) / urdf
    chain_data = _mapping(data.get("chain"), "chain")
    _check_keys(chain_data, {"root", "tip"}, "chain")
    for key in ("root", "tip"):
        if not isinstance(chain_data.get(key), str):
            raise ModelSpecError(f"chain.{key}", "required: a link name of the URDF")
    chain = chain_from_urdf(load_urdf_text(path), chain_data["root"], chain_data["tip"], where=str(path))
    if not chain.n_joints:
        raise ModelSpecError("chain", f"no revolute or continuous joint between {chain.root!r} and {chain.tip!r}")
    joints_data = _mapping(data.get("joints"), "joints")
    joints = []
    for joint in chain.joint_names:
        path_key = f"joints.{joint}"
        if joint not in joints_data:
            raise ModelSpecError(path_key, "missing: every chain joint needs {stiffness, damping} or {rigid: true}")
        item = _mapping(joints_data[joint], path_key)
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
    extra = sorted(set(joints_data) - set(chain.joint_names))
    if extra:
        raise ModelSpecError(f"joints.{extra[0]}", f"not a revolute or continuous joint of the chain "
                                                   f"{chain.root} -> {chain.tip} ({', '.join(chain.joint_names)})")
    if not any(not j.rigid for j in joints):
        raise ModelSpecError("joints", "every chain joint is rigid: nothing can vibrate")
    exc = _mapping(data.get("base_excitation"), "base_excitation")
    _check_keys(exc, {"intensity"}, "base_excitation")
    intensity = _mapping(exc.get("intensity"), "base_excitation.intensity")
    _check_keys(intensity, set(BASE_AXES), "base_excitation.intensity")
    q = tuple(_number(intensity, axis, "base_excitation.intensity", required=False, nonnegative=True)
              for axis in BASE_AXES)
    return SpatialModelSpec(kind, chain, tuple(joints), q, name, str(path))


def load_any_model(path: str | Path) -> ModelSpec | SpatialModelSpec:
    """A planar or a spatial (URDF chain) model from its YAML file; URDF paths are relative to the file."""
    data = read_model_file(path)
    if is_spatial(data):
        return parse_spatial_model(data, Path(path).resolve().parent)
    return parse_model(data)
