"""Spatial chains from URDF: against pinocchio, the planar builder and the frequency-domain integral."""

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from planar_reference.builder import build_linear_model
from mobman_ros.core.model.chain import chain_from_urdf
from planar_reference.covariance import stationary_covariance
from mobman_ros.core.errors import ModelSpecError
from mobman_ros.core.dynamics.spatial import (build_spatial_model, chain_kinematics, spatial_mean_deflection,
                                     spatial_stationary_covariance)
from mobman_ros.core.model.robot import parse_spatial_model


def link_xml(name, mass=None, xyz=(0, 0, 0), rpy=(0, 0, 0), inertia=(0.1, 0.1, 0.1, 0, 0, 0)):
    if mass is None:
        return f'<link name="{name}"/>'
    ixx, iyy, izz, ixy, ixz, iyz = inertia
    return (f'<link name="{name}"><inertial><origin xyz="{" ".join(map(str, xyz))}" rpy="{" ".join(map(str, rpy))}"/>'
            f'<mass value="{mass}"/><inertia ixx="{ixx}" iyy="{iyy}" izz="{izz}" ixy="{ixy}" ixz="{ixz}" '
            f'iyz="{iyz}"/></inertial></link>')


def joint_xml(name, parent, child, kind="revolute", xyz=(0, 0, 0), rpy=(0, 0, 0), axis=(0, 0, 1)):
    limit = '<limit lower="-6.28" upper="6.28" effort="100" velocity="3"/>' if kind in ("revolute", "prismatic") else ""
    ax = f'<axis xyz="{" ".join(map(str, axis))}"/>' if kind != "fixed" else ""
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{" ".join(map(str, xyz))}" rpy="{" ".join(map(str, rpy))}"/>{ax}{limit}</joint>')


def robot(*parts):
    return '<?xml version="1.0"?><robot name="test">' + "".join(parts) + "</robot>"


#: a 4-joint arm, written here by hand: tilted axes, rotated origins, products of inertia, a fixed flange,
#: a sensor hanging off a link through a fixed joint and a camera on a movable joint off the chain
SPATIAL_ARM = robot(
    link_xml("base", 4.0, (0.01, 0.0, 0.05), inertia=(0.02, 0.03, 0.04, 0.001, 0.0, 0.002)),
    link_xml("l1", 3.7, (0.0, -0.02, 0.01), (0.1, 0.0, 0.2), (0.010, 0.011, 0.007, 0.0005, -0.0003, 0.0002)),
    link_xml("l2", 8.0, (0.21, 0.0, 0.11), (0.0, 0.3, 0.0), (0.03, 0.4, 0.41, 0.0, 0.01, 0.0)),
    link_xml("l3", 2.8, (0.15, 0.0, 0.03), inertia=(0.01, 0.1, 0.1, 0.002, 0.0, 0.0)),
    link_xml("l4", 1.4, (0.0, 0.0, 0.02), inertia=(0.003, 0.003, 0.002, 0, 0, 0)),
    link_xml("flange"), link_xml("tool", 0.5, (0.0, 0.0, 0.04), inertia=(0.001, 0.001, 0.0005, 0, 0, 0)),
    link_xml("sensor", 0.3, (0.02, 0.01, 0.0), inertia=(0.0002, 0.0003, 0.0002, 0, 0, 0)),
    link_xml("camera", 0.2, (0.0, 0.03, 0.0), inertia=(0.0001, 0.0001, 0.0001, 0, 0, 0)),
    joint_xml("j1", "base", "l1", "revolute", (0.0, 0.0, 0.16), (0, 0, 0.1), (0, 0, 1)),
    joint_xml("j2", "l1", "l2", "continuous", (0.0, 0.13, 0.0), (math.pi / 2, 0, 0), (0, 0, 1)),
    joint_xml("j3", "l2", "l3", "revolute", (0.42, 0.0, 0.0), (0, 0, 0), (0.0, 0.6, 0.8)),
    joint_xml("j4", "l3", "l4", "revolute", (0.39, 0.0, 0.13), (0.2, -0.1, 0.3), (1, 0, 0)),
    joint_xml("flange_fixed", "l4", "flange", "fixed", (0.0, 0.0, 0.1), (0, math.pi / 2, 0)),
    joint_xml("tool_fixed", "flange", "tool", "fixed", (0.05, 0.0, 0.0)),
    joint_xml("sensor_fixed", "l2", "sensor", "fixed", (0.1, 0.05, 0.0), (0.3, 0, 0)),
    joint_xml("camera_tilt", "l3", "camera", "revolute", (0.1, 0.0, 0.05), (0, 0, 0), (0, 1, 0)),
)
SPATIAL_THETA = [0.3, -0.7, 1.1, 0.4]


def pinocchio_terms(xml, theta, tip, skip=()):
    """M over [base (6), chain joints] and the tip frame Jacobian, by pinocchio on a free-flyer root."""
    import pinocchio as pin

    model = pin.buildModelFromXML(xml, pin.JointModelFreeFlyer())
    data = model.createData()
    q = pin.neutral(model)
    names = [n for n in model.names[2:]]  # universe, root_joint, then the URDF's movable joints
    chain = [n for n in names if n not in skip]
    for name, value in zip(chain, theta):
        joint = model.getJointId(name)
        if model.nqs[joint] == 2:  # a continuous joint is (cos, sin) in pinocchio
            q[model.idx_qs[joint]:model.idx_qs[joint] + 2] = math.cos(value), math.sin(value)
        else:
            q[model.idx_qs[joint]] = value
    M = pin.crba(model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    J = pin.getFrameJacobian(model, data, model.getFrameId(tip), pin.LOCAL_WORLD_ALIGNED)
    keep = list(range(6)) + [model.idx_vs[model.getJointId(n)] for n in chain]
    return M[np.ix_(keep, keep)], J[:, keep], data.oMf[model.getFrameId(tip)].homogeneous


@pytest.mark.parametrize("theta", [SPATIAL_THETA, [0.0, 0.0, 0.0, 0.0], [-2.5, 1.9, -0.3, 3.0]])
def test_mass_matrix_and_jacobian_equal_pinocchio(theta):
    chain = chain_from_urdf(SPATIAL_ARM, "base", "tool")
    assert chain.joint_names == ("j1", "j2", "j3", "j4")
    kin = chain_kinematics(chain, theta)
    M, J, tip = pinocchio_terms(SPATIAL_ARM, theta, "tool", skip=("camera_tilt",))
    np.testing.assert_allclose(kin.mass_matrix, M, rtol=0, atol=1e-12 * np.abs(M).max())
    np.testing.assert_allclose(kin.tip_jacobian, J, rtol=0, atol=1e-13)
    np.testing.assert_allclose(kin.tip_pose, tip, rtol=0, atol=1e-13)


@pytest.mark.parametrize("theta", [[0.0, -1.2, 1.6, -1.9, -1.57, 0.0], [0.9, -0.3, 2.4, 0.7, 1.1, -2.0]])
def test_the_bundled_ur5e_equals_pinocchio(theta):

    xml = (Path(__file__).resolve().parents[2] / "config" / "ur5e" / "ur5e.urdf").read_text()
    chain = chain_from_urdf(xml, "base_link", "tool0")
    kin = chain_kinematics(chain, theta)
    M, J, tip = pinocchio_terms(xml, theta, "tool0")
    np.testing.assert_allclose(kin.mass_matrix, M, rtol=0, atol=1e-12 * np.abs(M).max())
    np.testing.assert_allclose(kin.tip_jacobian, J, rtol=0, atol=1e-13)
    np.testing.assert_allclose(kin.tip_pose, tip, rtol=0, atol=1e-13)


def planar_arm_urdf(spec):
    """The planar model's links as a URDF chain in the x-z plane: axes along -y (MODEL.md section 2)."""
    parts = [link_xml("mount")]
    parent, offset = "mount", 0.0
    for i, link in enumerate(spec.links):
        # a rod along x; its out-of-plane moments do not enter a planar motion
        parts.append(link_xml(f"link{i}", link.mass, (link.com, 0, 0), inertia=(0.01, link.inertia, link.inertia, 0, 0, 0)))
        parts.append(joint_xml(link.name, parent, f"link{i}", "continuous", (offset, 0, 0), axis=(0, -1, 0)))
        parent, offset = f"link{i}", link.length
    parts.append(link_xml("tip"))
    parts.append(joint_xml("tip_fixed", parent, "tip", "fixed", (offset, 0, 0)))
    return robot(*parts)


def spatial_model_file(tmp_path, xml, joints, intensity, root, tip, name="arm"):
    (tmp_path / f"{name}.urdf").write_text(xml)
    data = {"model": "nonwheeled", "urdf": f"{name}.urdf", "chain": {"root": root, "tip": tip},
            "joints": joints, "base_excitation": {"intensity": intensity}}
    (tmp_path / f"{name}.yaml").write_text(yaml.safe_dump(data))
    return data


@pytest.mark.parametrize("theta", [[0.0, 0.0], [0.3, 0.5], [-1.2, 2.3]])
def test_a_planar_chain_equals_the_planar_builder(tmp_path, nonwheeled, theta):
    """The thesis two-link arm as a URDF: the same joint and tip covariances as the planar model (x, z, pitch)."""
    from mobman_ros.core.model.spec import model_to_dict, parse_model

    data = model_to_dict(nonwheeled)
    data["base_excitation"]["intensity"] = {"x": 0.4, "z": 1.0, "pitch": 0.2}
    planar = parse_model(data)
    joints = {l.name: {"stiffness": l.stiffness, "damping": l.damping} for l in planar.links}
    mapping = spatial_model_file(tmp_path, planar_arm_urdf(planar), joints, {"x": 0.4, "z": 1.0, "pitch": 0.2},
                                 "mount", "tip")
    spatial = parse_spatial_model(mapping, tmp_path)
    got = spatial_stationary_covariance(spatial, theta)
    ref = stationary_covariance(build_linear_model(planar, theta))
    np.testing.assert_allclose(got.joint_covariance, ref.joint_covariance[0], rtol=1e-10, atol=1e-16)
    np.testing.assert_allclose(got.joint_velocity_covariance, ref.joint_velocity_covariance[0], rtol=1e-10,
                               atol=1e-16)
    # planar (x, z, angle) -> spatial (x, z, rot y) with rot y = -angle; nothing leaves the plane
    idx, sign = [0, 2, 4], np.array([1.0, 1.0, -1.0])
    np.testing.assert_allclose(got.tip_pose_covariance[np.ix_(idx, idx)],
                               ref.tip_covariance_full[0] * np.outer(sign, sign), rtol=1e-9, atol=1e-16)
    out = np.setdiff1d(np.arange(6), idx)
    assert np.abs(got.tip_pose_covariance[out]).max() < 1e-14 * np.abs(got.tip_pose_covariance).max()
    np.testing.assert_allclose(got.principal.variances[:2], ref.principal.variances[0], rtol=1e-9, atol=1e-16)


def frequency_domain_covariance(spec, theta):
    """R_qq = int H F W F^T H^H dw / (2 pi), H = (K - w^2 D + i w C)^-1: shares only the rigid-body terms."""
    from scipy.integrate import quad_vec

    model = build_spatial_model(spec, theta)
    D, C, K, F = model.mass, model.damping, model.stiffness, -model.base_accel_inputs
    W = np.diag(spec.intensities)
    modes = np.sqrt(np.abs(np.linalg.eigvals(np.linalg.solve(D, K))))

    def integrand(u, power):  # w = tan(u) maps [0, pi/2) onto [0, inf)
        w = math.tan(u)
        H = np.linalg.inv(K - w * w * D + 1j * w * C)
        G = H @ F
        return (w ** power * (G @ W @ G.conj().T)).real * (1.0 + w * w)

    points = sorted(math.atan(m) for m in modes)
    out = []
    for power in (0, 2):
        value, _ = quad_vec(lambda u: integrand(u, power), 0.0, math.pi / 2, points=points, epsrel=1e-11,
                            epsabs=0.0, limit=20000)
        out.append(2.0 * value / (2.0 * math.pi))  # the integrand is even in w
    return out


def test_spatial_covariance_equals_the_frequency_domain_integral(tmp_path):
    joints = {"j1": {"stiffness": 4.0e4, "damping": 30.0}, "j2": {"stiffness": 2.5e4, "damping": 20.0},
              "j3": {"rigid": True}, "j4": {"stiffness": 3.0e3, "damping": 4.0}}
    intensity = {"x": 0.2, "y": 0.1, "z": 1.0, "roll": 0.01, "pitch": 0.03, "yaw": 0.02}
    spec = parse_spatial_model(spatial_model_file(tmp_path, SPATIAL_ARM, joints, intensity, "base", "tool"), tmp_path)
    assert spec.flexible_names == ("j1", "j2", "j4")
    got = spatial_stationary_covariance(spec, SPATIAL_THETA)
    Rqq, Rvv = frequency_domain_covariance(spec, SPATIAL_THETA)
    # (reached: 1.2e-11 and 2.5e-11 of the largest entry, the quadrature's error)
    np.testing.assert_allclose(got.joint_covariance, Rqq, rtol=0, atol=1e-10 * np.abs(Rqq).max())
    np.testing.assert_allclose(got.joint_velocity_covariance, Rvv, rtol=0, atol=1e-10 * np.abs(Rvv).max())
    # and the tip: J R J^T, its principal axes an orthonormal right-handed frame
    p = got.principal
    np.testing.assert_allclose(p.axes @ np.diag(p.variances) @ p.axes.T, got.tip_covariance, rtol=1e-10,
                               atol=1e-12 * p.variances[0])
    assert np.linalg.det(p.axes) == pytest.approx(1.0) and p.variances[0] >= p.variances[1] >= p.variances[2]


@pytest.mark.parametrize("change,key,message", [
    (lambda x: x.replace('type="continuous"', 'type="prismatic"'), "urdf", "joint 'j2' on the chain is prismatic"),
    (lambda x: x.replace('<mass value="8.0"/>', '<mass value="0.0"/>'), "urdf", "link 'l2': <mass> must be positive"),
    (lambda x: x.replace('ixx="0.03" iyy="0.4" izz="0.41"', 'ixx="0.03" iyy="0.4" izz="-0.41"'), "urdf",
     "not positive semi-definite"),
    (lambda x: x.replace('ixx="0.03" iyy="0.4" izz="0.41"', 'ixx="0.001" iyy="0.4" izz="0.9"'), "urdf",
     "triangle inequality"),  # positive definite, but 0.001 + 0.4 < 0.9
    (lambda x: x.replace("</robot>", ""), "urdf", "does not parse as URDF"),
])
def test_impossible_urdfs_are_refused_by_element(tmp_path, change, key, message):
    joints = {j: {"stiffness": 1e4, "damping": 5.0} for j in ("j1", "j2", "j3", "j4")}
    with pytest.raises(ModelSpecError) as err:
        parse_spatial_model(spatial_model_file(tmp_path, change(SPATIAL_ARM), joints, {"z": 1.0}, "base", "tool"),
                            tmp_path)
    assert err.value.key == key and message in str(err.value)


@pytest.mark.parametrize("edit,key,message", [
    (lambda d: d["joints"].pop("j3"), "joints.j3", "missing"),
    (lambda d: d["joints"].update(camera_tilt={"stiffness": 1.0, "damping": 0.0}), "joints.camera_tilt",
     "not a revolute or continuous joint of the chain"),
    (lambda d: d["chain"].update(tip="nowhere"), "chain.tip", "has no link 'nowhere'"),
    (lambda d: d["chain"].update(root="l3", tip="l1"), "chain.tip", "not reachable from the root"),
    (lambda d: d["joints"]["j1"].update(stiffness=0.0), "joints.j1.stiffness", "must be > 0"),
    (lambda d: d.update(model="half_car"), "base_excitation", "not used by a half_car model"),
    (lambda d: d.update(model="half_car", base_excitation=None) or d.pop("base_excitation"), "body",
     "missing required key for a half_car"),
    (lambda d: d.update(model="tricycle"), "model", "unknown model 'tricycle'"),
    (lambda d: d.update(road={"type": "exponential", "variance": 1e-4, "alpha": 0.4}), "road",
     "not used by a nonwheeled model"),
    (lambda d: d.update(payload={"mass": -0.5}), "payload.mass", "must be >= 0 kg"),
    (lambda d: d.update(payload={"mass": 0.5, "com": [0.0, 0.1]}), "payload.com", "must be [x, y, z]"),
    (lambda d: d.update(payload={"mass": 0.5, "inertia": 0.1}), "payload.inertia", "unknown"),
])
def test_bad_spatial_model_files_name_the_key(tmp_path, edit, key, message):
    joints = {j: {"stiffness": 1e4, "damping": 5.0} for j in ("j1", "j2", "j3", "j4")}
    data = spatial_model_file(tmp_path, SPATIAL_ARM, joints, {"z": 1.0}, "base", "tool")
    edit(data)
    with pytest.raises(ModelSpecError) as err:
        parse_spatial_model(data, tmp_path)
    assert err.value.key == key and message in str(err.value)


def test_a_xacro_urdf_with_its_arguments(tmp_path):
    """A .xacro urdf is expanded with the model file's xacro_args (a driver's tf_prefix, a required argument): the
    chain of the expanded file is the plain URDF's with the prefixed names; an argument missing, or xacro_args on
    a plain URDF, names the key."""
    xml = SPATIAL_ARM.replace('<robot name="test">', '<robot name="test" xmlns:xacro="http://www.ros.org/wiki/xacro">'
                              '<xacro:arg name="tf_prefix" default=""/>')  # (mass_scale: no default, needed)
    for element in ('link name="', 'joint name="', 'parent link="', 'child link="'):
        xml = xml.replace(element, element + "$(arg tf_prefix)")
    xml = xml.replace('<mass value="8.0"/>', '<mass value="${8.0 * $(arg mass_scale)}"/>')
    (tmp_path / "arm.urdf.xacro").write_text(xml)
    joints = {j: {"stiffness": 1e4, "damping": 5.0} for j in ("j1", "j2", "j3", "j4")}
    plain = spatial_model_file(tmp_path, SPATIAL_ARM, joints, {"z": 1.0}, "base", "tool")
    data = dict(plain, urdf="arm.urdf.xacro", chain={"root": "left_base", "tip": "left_tool"},
                joints={f"left_{j}": v for j, v in joints.items()}, xacro_args={"tf_prefix": "left_", "mass_scale": 1})
    spec, reference = parse_spatial_model(data, tmp_path), parse_spatial_model(plain, tmp_path)
    assert spec.joint_names == tuple(f"left_{j}" for j in reference.joint_names)
    np.testing.assert_array_equal(spec.chain.origins, reference.chain.origins)
    np.testing.assert_array_equal(spec.chain.axes, reference.chain.axes)
    np.testing.assert_allclose(spatial_stationary_covariance(spec, SPATIAL_THETA).tip_pose_covariance,
                               spatial_stationary_covariance(reference, SPATIAL_THETA).tip_pose_covariance, rtol=1e-12)
    for edit, key, message in ((lambda d: d.update(xacro_args={"tf_prefix": "left_"}), "urdf", "xacro failed"),
                               (lambda d: d.update(xacro_args=["tf_prefix"]), "xacro_args", "must map"),
                               (lambda d: d.update(xacro_args={"tf_prefix": None}), "xacro_args.tf_prefix",
                                "must be a string")):
        bad = dict(data)
        edit(bad)
        with pytest.raises(ModelSpecError) as err:
            parse_spatial_model(bad, tmp_path)
        assert err.value.key == key and message in str(err.value), str(err.value)
    with pytest.raises(ModelSpecError, match="only for a .xacro urdf"):
        parse_spatial_model(dict(plain, xacro_args={"tf_prefix": "left_"}), tmp_path)


def test_a_urdf_named_by_its_description_package(tmp_path, monkeypatch):
    """urdf: package://PACKAGE/... (how a robot's description package names it) is found by ament's index in
    AMENT_PREFIX_PATH, file:// is a path; a package not installed names the key and the fix."""
    prefix = tmp_path / "install"
    (prefix / "share" / "ament_index" / "resource_index" / "packages").mkdir(parents=True)
    (prefix / "share" / "ament_index" / "resource_index" / "packages" / "my_description").write_text("")
    (prefix / "share" / "my_description" / "urdf").mkdir(parents=True)
    (prefix / "share" / "my_description" / "urdf" / "arm.urdf").write_text(SPATIAL_ARM)
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(prefix))
    joints = {j: {"stiffness": 1e4, "damping": 5.0} for j in ("j1", "j2", "j3", "j4")}
    plain = spatial_model_file(tmp_path, SPATIAL_ARM, joints, {"z": 1.0}, "base", "tool")
    reference = parse_spatial_model(plain, tmp_path)
    for urdf in ("package://my_description/urdf/arm.urdf", f"file://{tmp_path / 'arm.urdf'}"):
        spec = parse_spatial_model(dict(plain, urdf=urdf), tmp_path / "elsewhere")
        np.testing.assert_array_equal(spec.chain.origins, reference.chain.origins)
    with pytest.raises(ModelSpecError) as err:
        parse_spatial_model(dict(plain, urdf="package://other_description/urdf/arm.urdf"), tmp_path)
    assert err.value.key == "urdf" and "package 'other_description' not found in AMENT_PREFIX_PATH" in str(err.value)


# --- wheeled bases ---------------------------------------------------------------------------------------------

def wheeled_model_file(tmp_path, xml, joints, root, tip, kind, body, corners, road, name="car"):
    (tmp_path / f"{name}.urdf").write_text(xml)
    data = {"model": kind, "urdf": f"{name}.urdf", "chain": {"root": root, "tip": tip}, "joints": joints,
            "body": body, "suspensions": corners, "road": road}
    (tmp_path / f"{name}.yaml").write_text(yaml.safe_dump(data))
    return data


def planar_as_spatial(tmp_path, planar, name="planar"):
    """A planar wheeled model written as a URDF chain on the same body, corners on the centre line."""
    joints = {l.name: {"stiffness": l.stiffness, "damping": l.damping} for l in planar.links}
    body = {"mass": planar.body.mass, "inertia": {"pitch": planar.body.pitch_inertia},
            "mount": {"xyz": [planar.body.mount[0], 0.0, planar.body.mount[1]]}}
    corners = [{"x": s.x, "stiffness": s.stiffness, "damping": s.damping} for s in planar.suspensions]
    road = {"type": "exponential", "variance": planar.road.variance, "alpha": planar.road.alpha}
    return parse_spatial_model(wheeled_model_file(tmp_path, planar_arm_urdf(planar), joints, "mount", "tip",
                                                  planar.model, body, corners, road, name), tmp_path)


#: planar (x, z, angle) -> spatial pose rows (x, z, rot y), rot y = -angle; planar pitch b_th = -REP-103 pitch
PLANE_ROWS, PLANE_SIGN = [0, 2, 4], np.array([1.0, 1.0, -1.0])


@pytest.mark.parametrize("kind", ["quarter_car", "half_car"])
@pytest.mark.parametrize("speed", [2.0, -1.5, 0.0])
def test_a_planar_chain_on_a_wheeled_body_equals_the_planar_builder(tmp_path, quarter_car, half_car, kind, speed):
    planar = {"quarter_car": quarter_car, "half_car": half_car}[kind]
    spatial = planar_as_spatial(tmp_path, planar)
    assert spatial.coordinates == planar.coordinates
    theta = [0.4, -0.9]
    got = spatial_stationary_covariance(spatial, theta, speed)
    ref_model = build_linear_model(planar, theta)
    ref = stationary_covariance(ref_model, speed)
    flip = np.array([-1.0 if c == "pitch" else 1.0 for c in planar.coordinates])
    scale = np.abs(ref.joint_covariance[0]).max()
    np.testing.assert_allclose(got.joint_covariance, ref.joint_covariance[0] * np.outer(flip, flip), rtol=0,
                               atol=1e-10 * scale)
    np.testing.assert_allclose(got.joint_velocity_covariance, ref.joint_velocity_covariance[0] * np.outer(flip, flip),
                               rtol=0, atol=1e-10 * np.abs(ref.joint_velocity_covariance[0]).max())
    for measure, planar_cov in (("tip_pose_covariance", ref.tip_covariance_full),
                                ("tip_pose_covariance_body", ref.tip_covariance_body_full)):
        cov = getattr(got, measure)
        np.testing.assert_allclose(cov[np.ix_(PLANE_ROWS, PLANE_ROWS)], planar_cov[0] * np.outer(PLANE_SIGN, PLANE_SIGN),
                                   rtol=0, atol=1e-10 * np.abs(planar_cov[0]).max())
    # and the mean deflection under a forward acceleration
    from planar_reference.covariance import static_mean_deflection

    mean = spatial_mean_deflection(got.model, 1.3)
    np.testing.assert_allclose(mean, static_mean_deflection(ref_model, 1.3)[0] * flip, rtol=1e-10, atol=1e-16)


#: a full car's corners, staggered so that every pair of wheels has its own delay
CORNERS = [{"x": 0.52, "y": 0.31, "stiffness": 2.9e4, "damping": 1.1e3},
           {"x": 0.50, "y": -0.33, "stiffness": 3.1e4, "damping": 1.0e3},
           {"x": -0.45, "y": 0.30, "stiffness": 2.6e4, "damping": 0.9e3},
           {"x": -0.47, "y": -0.29, "stiffness": 2.7e4, "damping": 1.2e3}]
ARM_JOINTS = {"j1": {"stiffness": 4.0e4, "damping": 30.0}, "j2": {"stiffness": 2.5e4, "damping": 20.0},
              "j3": {"rigid": True}, "j4": {"stiffness": 3.0e3, "damping": 4.0}}
FULL_BODY = {"mass": 95.0, "inertia": {"roll": 4.1, "pitch": 9.7},
             "mount": {"xyz": [0.21, -0.05, 0.24], "rpy": [0.02, -0.03, 0.25]}}


def full_car(tmp_path, rho=0.55, corners=CORNERS, joints=ARM_JOINTS):
    road = {"type": "exponential", "variance": 1.4e-4, "alpha": 0.41, "track_correlation": rho}
    return parse_spatial_model(wheeled_model_file(tmp_path, SPATIAL_ARM, joints, "base", "tool", "full_car",
                                                  FULL_BODY, corners, road), tmp_path)


def road_frequency_domain_covariance(spec, theta, speed):
    """R = int H G S G^H H^H dw over both tracks (MODEL.md section 8), written from the model's definition.

    S_ij = rho_ij S(w) e^{i w (d_i - d_j)}, G_(:,i) = (k_i + i w c_i) e_i, e_i = [1, y_i, -x_i, 0...]; K and C
    assembled here from the corners and joints. The velocity integrand tends to A_ij S(w) e^{i w (d_i - d_j)},
    A_ij = c_i c_j D^-1 e_i e_j^T D^-1, whose integral is closed (rho_ij A_ij sigma2 e^{-alpha |v| |d_i - d_j|}):
    it is subtracted so that what quad integrates decays.
    """
    from scipy.integrate import quad_vec

    D = build_spatial_model(spec, theta).mass  # the rigid-body terms, checked against pinocchio above
    vehicle = spec.vehicle
    f, nb = D.shape[0], 3
    E = np.zeros((len(vehicle.corners), f))
    for i, c in enumerate(vehicle.corners):
        E[i, :3] = 1.0, c.y, -c.x
    k = np.array([c.stiffness for c in vehicle.corners])
    c = np.array([c.damping for c in vehicle.corners])
    K = E.T @ np.diag(k) @ E + np.diag([0.0] * nb + [j.stiffness for j in spec.flexible_joints])
    C = E.T @ np.diag(c) @ E + np.diag([0.0] * nb + [j.damping for j in spec.flexible_joints])
    same_side = np.sign([c.y for c in vehicle.corners])
    rho = np.where(same_side[:, None] == same_side[None, :], 1.0, vehicle.track_correlation)
    delay = np.array([c.x for c in vehicle.corners]) / speed
    phase = delay[:, None] - delay[None, :]
    a, var = vehicle.road.alpha * abs(speed), vehicle.road.variance
    Dinv_E = np.linalg.solve(D, E.T)  # (f, c)
    A = np.einsum("ai,bj,i,j->ijab", Dinv_E, Dinv_E, c, c)  # (c, c, f, f)
    modes = np.sqrt(np.abs(np.linalg.eigvals(np.linalg.solve(D, K))))

    def integrand(u, power):  # w = tan(u) maps [0, pi/2) onto [0, inf)
        w = math.tan(u)
        HG = np.linalg.solve(K - w * w * D + 1j * w * C, E.T * (k + 1j * w * c))  # (f, c)
        S = var * a / (math.pi * (w * w + a * a)) * rho * np.exp(1j * w * phase)
        terms = w ** power * np.einsum("ai,bj->ijab", HG, HG.conj())
        if power == 2:
            terms = terms - A
        return np.einsum("ij,ijab->ab", S, terms).real * (1.0 + w * w)

    points = sorted({math.atan(m) for m in modes} | {math.atan(a)})
    out = []
    for power in (0, 2):
        value, _ = quad_vec(lambda u: integrand(u, power), 0.0, math.pi / 2, points=points, epsrel=1e-7,
                            epsabs=0.0, limit=20000)
        value = 2.0 * value  # the integrand at -w is the conjugate of that at w
        if power == 2:
            value = value + np.einsum("ij,ijab->ab", rho * var * np.exp(-a * np.abs(phase)), A)
        out.append(value)
    return out


@pytest.mark.parametrize("speed", [1.7, -0.9])
def test_full_car_covariance_equals_the_frequency_domain_integral(tmp_path, speed):
    spec = full_car(tmp_path)
    assert spec.coordinates == ("heave", "roll", "pitch", "j1", "j2", "j4")
    got = spatial_stationary_covariance(spec, SPATIAL_THETA, speed)
    Rqq, Rvv = road_frequency_domain_covariance(spec, SPATIAL_THETA, speed)
    # (reached: 5.7e-10 and 1.0e-8 of the largest entry, the quadrature's error at epsrel 1e-7; 2e-13 and 7e-11
    # at 1e-10, in 30 s a speed)
    np.testing.assert_allclose(got.joint_covariance, Rqq, rtol=0, atol=2e-9 * np.abs(Rqq).max())
    np.testing.assert_allclose(got.joint_velocity_covariance, Rvv, rtol=0, atol=3e-8 * np.abs(Rvv).max())


def symmetric_full_car(tmp_path, half_car):
    """The planar half car's arm and body as a full car: mirror-symmetric corners of half the stiffness and
    damping at y = +-0.4 m, one road under both tracks; and the half car itself, through the spatial builder."""
    corners = [{"x": s.x, "y": side * 0.4, "stiffness": s.stiffness / 2, "damping": s.damping / 2}
               for s in half_car.suspensions for side in (1.0, -1.0)]
    road = {"type": "exponential", "variance": half_car.road.variance, "alpha": half_car.road.alpha,
            "track_correlation": 1.0}
    body = {"mass": half_car.body.mass, "inertia": {"roll": 3.0, "pitch": half_car.body.pitch_inertia},
            "mount": {"xyz": [half_car.body.mount[0], 0.0, half_car.body.mount[1]]}}
    joints = {l.name: {"stiffness": l.stiffness, "damping": l.damping} for l in half_car.links}
    full = parse_spatial_model(wheeled_model_file(tmp_path, planar_arm_urdf(half_car), joints, "mount", "tip",
                                                  "full_car", body, corners, road, "full"), tmp_path)
    return full, planar_as_spatial(tmp_path, half_car, "half")


def test_a_symmetric_full_car_on_one_road_equals_the_half_car(tmp_path, half_car):
    """rho = 1 and mirror-symmetric corners of half the stiffness: roll is never excited, the rest is the half car."""
    full, half = symmetric_full_car(tmp_path, half_car)
    theta = [0.4, -0.9]
    for speed in (1.2, -2.0, 0.0):
        got = spatial_stationary_covariance(full, theta, speed)
        ref = spatial_stationary_covariance(half, theta, speed)
        keep = [0, 2, 3, 4]  # heave, pitch, the joints: roll (1) dropped
        assert got.joint_covariance[1, 1] < 1e-12 * got.joint_covariance[0, 0]
        np.testing.assert_allclose(got.joint_covariance[np.ix_(keep, keep)], ref.joint_covariance, rtol=0,
                                   atol=1e-10 * np.abs(ref.joint_covariance).max())
        np.testing.assert_allclose(got.tip_pose_covariance, ref.tip_pose_covariance, rtol=0,
                                   atol=1e-10 * np.abs(ref.tip_pose_covariance).max())
        np.testing.assert_allclose(got.tip_pose_covariance_body, ref.tip_pose_covariance_body, rtol=0,
                                   atol=1e-10 * np.abs(ref.tip_pose_covariance_body).max())


def test_turning_the_pan_joint_under_vertical_excitation_rotates_the_covariance(tmp_path):
    """z excitation only: the first joint (a vertical axis) turned by phi turns the arm and its covariance about z."""
    intensity = {"z": 1.0}
    spec = parse_spatial_model(spatial_model_file(tmp_path, SPATIAL_ARM, ARM_JOINTS, intensity, "base", "tool"),
                               tmp_path)
    ref = spatial_stationary_covariance(spec, SPATIAL_THETA)
    for phi in (0.7, math.pi / 2, -2.4):
        c, s = math.cos(phi), math.sin(phi)
        Rz = np.kron(np.eye(2), [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        got = spatial_stationary_covariance(spec, [SPATIAL_THETA[0] + phi] + SPATIAL_THETA[1:])
        np.testing.assert_allclose(got.joint_covariance, ref.joint_covariance, rtol=0,
                                   atol=1e-10 * np.abs(ref.joint_covariance).max())
        np.testing.assert_allclose(got.tip_pose_covariance, Rz @ ref.tip_pose_covariance @ Rz.T, rtol=0,
                                   atol=1e-10 * np.abs(ref.tip_pose_covariance).max())
    # with x excitation the physics changes with the pan: the same rotation does not hold
    spec_x = parse_spatial_model(spatial_model_file(tmp_path, SPATIAL_ARM, ARM_JOINTS, {"x": 1.0, "z": 1.0}, "base",
                                                    "tool"), tmp_path)
    a = spatial_stationary_covariance(spec_x, SPATIAL_THETA).joint_covariance
    b = spatial_stationary_covariance(spec_x, [SPATIAL_THETA[0] + math.pi / 2] + SPATIAL_THETA[1:]).joint_covariance
    assert np.abs(a - b).max() > 0.01 * np.abs(a).max()


def test_the_full_car_at_rest_is_the_slow_limit_of_driving(tmp_path):
    """At v = 0 the body rests on both tracks' random heights; driving ever slower tends to it."""
    spec = full_car(tmp_path)
    rest = spatial_stationary_covariance(spec, SPATIAL_THETA, 0.0)
    assert np.abs(rest.joint_covariance[3:]).max() == 0.0  # the arm is not deflected at rest
    errors = []
    for speed in (1e-3, 1e-4):
        slow = spatial_stationary_covariance(spec, SPATIAL_THETA, speed)
        errors.append(np.abs(slow.tip_pose_covariance - rest.tip_pose_covariance).max()
                      / np.abs(rest.tip_pose_covariance).max())
    # (reached: 1.4e-5 and 1.4e-6, linear in v)
    assert errors[1] < 3e-6 and errors[1] < 0.15 * errors[0]


@pytest.mark.parametrize("edit,key,message", [
    (lambda d: d["road"].pop("track_correlation"), "road.track_correlation", "missing required key for a full_car"),
    (lambda d: d["road"].update(track_correlation=1.5), "road.track_correlation", "within [-1, 1]"),
    (lambda d: d["suspensions"][2].update(y=0.0), "suspensions[2].y", "left (y > 0) or right (y < 0)"),
    (lambda d: d["suspensions"].pop(), "suspensions", None),  # three corners are a valid full car
    (lambda d: d.update(suspensions=d["suspensions"][:2]), "suspensions", "3 or more corner(s), got 2"),
    (lambda d: [c.update(x=0.1 * i, y=0.2 + 0.1 * i) for i, c in enumerate(d["suspensions"])], "suspensions",
     "lie on one line"),
    (lambda d: d["body"]["inertia"].pop("roll"), "body.inertia.roll", "missing required key"),
    (lambda d: d["body"]["mount"].update(xyz=[0.1, 0.2]), "body.mount.xyz", "three finite numbers"),
    (lambda d: d.update(model="half_car", suspensions=[{"x": 0.5, "stiffness": 1e4, "damping": 1e2},
                                                       {"x": -0.5, "stiffness": 1e4, "damping": 1e2}]),
     "road.track_correlation", "runs on one track"),
    (lambda d: d.update(base_excitation={"intensity": {"z": 1.0}}), "base_excitation", "the road excites it"),
    (lambda d: d.update(limits={"max_speed": -1.0}), "limits.max_speed", "must be > 0"),
])
def test_bad_wheeled_spatial_model_files_name_the_key(tmp_path, edit, key, message):
    road = {"type": "exponential", "variance": 1.4e-4, "alpha": 0.41, "track_correlation": 0.5}
    data = wheeled_model_file(tmp_path, SPATIAL_ARM, ARM_JOINTS, "base", "tool", "full_car",
                              {"mass": 95.0, "inertia": {"roll": 4.1, "pitch": 9.7}, "mount": {"xyz": [0, 0, 0.2]}},
                              [dict(c) for c in CORNERS], road)
    edit(data)
    if message is None:
        assert len(parse_spatial_model(data, tmp_path).vehicle.corners) == 3
        return
    with pytest.raises(ModelSpecError) as err:
        parse_spatial_model(data, tmp_path)
    assert err.value.key == key and message in str(err.value)


def test_half_car_corners_must_straddle_the_centre_of_gravity(tmp_path, half_car):
    planar_as_spatial(tmp_path, half_car, "ok")
    data = yaml.safe_load((tmp_path / "ok.yaml").read_text())
    data["suspensions"].reverse()
    with pytest.raises(ModelSpecError) as err:
        parse_spatial_model(data, tmp_path)
    assert err.value.key == "suspensions" and "front corner is ahead of the CG" in str(err.value)


@pytest.mark.parametrize("speed", [0.8, -1.1, 0.0])
def test_a_batch_of_poses_equals_pose_by_pose_and_solves_the_lyapunov_equation(speed):
    """The bundled UR5e full car: a batch of poses (what a sweep runs) equals one pose at a time, and the modal
    solution solves A P + P A^T + Q = 0 (Q through Pade exponentials) as well as scipy's Bartels-Stewart does.

    The equation is ill-conditioned here (lightly damped modes 3 decades apart): the two solutions differ by up
    to 2e-7 of the largest entry though each leaves a residual of 1e-10 of Q (the modal one 0.9e-10 at most,
    Bartels-Stewart's 3.8e-10)."""
    from mobman_ros.core.dynamics.modes import DenseDynamics
    from mobman_ros.core.dynamics.spatial import road_noise_intensity_matrix, stationary_state, spatial_state_space
    from mobman_ros.core.model.robot import load_any_model

    spec = load_any_model(Path(__file__).resolve().parents[2] / "config" / "ur5e_husky.yaml")
    poses = np.array([0.0, -1.2, 1.6, -1.9, -1.57, 0.0]) + np.random.default_rng(3).uniform(-1.0, 1.0, (5, 6))
    batch = spatial_stationary_covariance(spec, poses, speed)
    for i, pose in enumerate(poses):
        one = spatial_stationary_covariance(spec, pose, speed)
        np.testing.assert_allclose(batch.state_covariance[i], one.state_covariance, rtol=0,
                                   atol=1e-13 * np.abs(one.state_covariance).max())
        np.testing.assert_allclose(batch.principal.variances[i], one.principal.variances, rtol=1e-12)
        if not speed:
            continue
        ss = spatial_state_space(one.model, speed)
        dense = DenseDynamics(ss.A)
        Q = road_noise_intensity_matrix(spec.vehicle, ss, speed, dense)

        def residual(P):
            return np.abs(ss.A @ P + P @ ss.A.T + Q).max() / np.abs(Q).max()

        assert residual(one.state_covariance) < 2e-10
        assert residual(one.state_covariance) < 2 * residual(stationary_state(spec, ss, speed, dense))


def test_ill_conditioned_modes_fall_back_to_the_dense_forms(monkeypatch):
    """Where the eigenvectors are too ill-conditioned to trust (here: all of them, COND_LIMIT = 1), the
    stationary solution (a batch, pose by pose) and the transient steps use Pade and Bartels-Stewart, and agree
    with the modal forms to the Lyapunov equation's own conditioning (see above)."""
    from mobman_ros.core.dynamics import modes as dynamics
    from mobman_ros.core.model.robot import load_any_model
    from mobman_ros.core.dynamics.spatial_transient import SpatialTransientPropagator

    spec = load_any_model(Path(__file__).resolve().parents[2] / "config" / "ur5e_husky.yaml")
    poses = np.array([0.0, -1.2, 1.6, -1.9, -1.57, 0.0]) + np.random.default_rng(3).uniform(-1.0, 1.0, (3, 6))

    def run():
        cov = spatial_stationary_covariance(spec, poses, 0.8).state_covariance
        prop = SpatialTransientPropagator(spec)
        prop.initialize(poses[0], 0.0)
        for k in range(50):
            prop.step(0.01, poses[0], 0.04 * k, 4.0)
        return cov, prop.P

    modal = run()
    monkeypatch.setattr(dynamics, "COND_LIMIT", 1.0)
    assert isinstance(spatial_state_space_dynamics(spec, poses[0], 0.8), dynamics.DenseDynamics)
    dense = run()
    for a, b, tolerance in zip(modal, dense, (1e-7, 1e-9)):  # (reached 1.9e-8 and 1.2e-10)
        np.testing.assert_allclose(b, a, rtol=0, atol=tolerance * np.abs(a).max())


def spatial_state_space_dynamics(spec, theta, speed):
    from mobman_ros.core.dynamics.spatial import state_at_speed

    return state_at_speed(build_spatial_model(spec, theta), speed).dynamics


def test_a_spatial_model_file_places_its_imu(tmp_path):
    from conftest import CONFIG
    from mobman_ros.core.model.spec import ImuMount, read_model_file

    data = dict(read_model_file(CONFIG / "ur5e_husky.yaml"))
    data["imu"] = {"xyz": [0.1, -0.2, 0.35], "rpy": [0.0, 0.0, 1.5707963267948966]}
    spec = parse_spatial_model(data, CONFIG)
    assert spec.imu == ImuMount((0.1, -0.2, 0.35), (0.0, 0.0, math.pi / 2))
    assert parse_spatial_model({k: v for k, v in data.items() if k != "imu"}, CONFIG).imu == ImuMount()
    data["imu"] = {"xyz": [0.1, "up", 0.35]}
    with pytest.raises(ModelSpecError) as err:
        parse_spatial_model(data, CONFIG)
    assert err.value.key == "imu.xyz"
    joints = {j: {"stiffness": 1e4, "damping": 5.0} for j in ("j1", "j2", "j3", "j4")}
    shaken = spatial_model_file(tmp_path, SPATIAL_ARM, joints, {"z": 1.0}, "base", "tool")
    assert parse_spatial_model({**shaken, "imu": {"rpy": [0.1, 0.0, 0.0]}}, tmp_path).imu.rpy == (0.1, 0.0, 0.0)


def test_impossible_poses_are_refused_by_name(tmp_path):
    """Joint positions of the wrong length or not finite (one pose, or one pose of a batch) name ``theta``; a joint
    whose only mass lies on its axis moves no inertia, and its mass matrix is named singular, not inverted."""
    from mobman_ros.core.errors import SingularMassMatrixError

    spec = parse_spatial_model(spatial_model_file(tmp_path, SPATIAL_ARM, ARM_JOINTS, {"z": 1.0}, "base", "tool"),
                               tmp_path)
    with pytest.raises(ModelSpecError, match="theta.*expected 4 joint position"):
        build_spatial_model(spec, SPATIAL_THETA[:3])
    for bad in (np.nan, np.inf):
        poses = np.array([SPATIAL_THETA] * 3)
        poses[1, 2] = bad
        for theta in (poses[1], poses):
            with pytest.raises(ModelSpecError, match="theta.*must be finite"):
                build_spatial_model(spec, theta)
    xml = robot(link_xml("base", 2.0), link_xml("bob", 1.0, inertia=(0, 0, 0, 0, 0, 0)),
                joint_xml("spin", "base", "bob", axis=(0, 0, 1)))
    data = spatial_model_file(tmp_path, xml, {"spin": {"stiffness": 100.0, "damping": 1.0}}, {"x": 1.0}, "base",
                              "bob", name="bob")
    with pytest.raises(SingularMassMatrixError, match="singular"):
        build_spatial_model(parse_spatial_model(data, tmp_path), [0.3])


def test_a_payload_is_a_point_mass_at_the_tip(tmp_path):
    """payload: {mass, com} adds the point mass to the chain where pinocchio sees a link of that mass at that point."""
    joints = {j: {"stiffness": 1e4, "damping": 5.0} for j in ("j1", "j2", "j3", "j4")}
    data = spatial_model_file(tmp_path, SPATIAL_ARM, joints, {"z": 1.0}, "base", "tool")
    data["payload"] = {"mass": 0.7, "com": [0.02, -0.01, 0.05]}
    spec = parse_spatial_model(data, tmp_path)
    tool = link_xml("tool_mass", 0.7, inertia=(0.0, 0.0, 0.0, 0, 0, 0))
    fixed = ('<joint name="tool_mount" type="fixed"><parent link="tool"/><child link="tool_mass"/>'
             '<origin xyz="0.02 -0.01 0.05" rpy="0 0 0"/></joint>')
    xml = SPATIAL_ARM.replace("</robot>", tool + fixed + "</robot>")
    kin = chain_kinematics(spec.chain, SPATIAL_THETA)
    M, _, _ = pinocchio_terms(xml, SPATIAL_THETA, "tool", skip=("camera_tilt",))
    np.testing.assert_allclose(kin.mass_matrix, M, rtol=0, atol=1e-12 * np.abs(M).max())
