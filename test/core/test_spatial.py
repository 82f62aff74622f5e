"""Spatial chains from URDF: against pinocchio, the planar builder and the frequency-domain integral."""

import math

import numpy as np
import pytest
import yaml

from mobman_ros.core.builder import build_linear_model
from mobman_ros.core.chain import chain_from_urdf
from mobman_ros.core.covariance import stationary_covariance
from mobman_ros.core.errors import ModelSpecError
from mobman_ros.core.spatial import chain_kinematics, flexible_matrices, spatial_stationary_covariance
from mobman_ros.core.spatial_spec import parse_spatial_model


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
    from mobman_ros.core.spec import model_to_dict, parse_model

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

    D, C, K, F, _ = flexible_matrices(spec, chain_kinematics(spec.chain, theta))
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
    (lambda d: d.update(model="half_car"), "model", "not modelled yet"),
])
def test_bad_spatial_model_files_name_the_key(tmp_path, edit, key, message):
    joints = {j: {"stiffness": 1e4, "damping": 5.0} for j in ("j1", "j2", "j3", "j4")}
    data = spatial_model_file(tmp_path, SPATIAL_ARM, joints, {"z": 1.0}, "base", "tool")
    edit(data)
    with pytest.raises(ModelSpecError) as err:
        parse_spatial_model(data, tmp_path)
    assert err.value.key == key and message in str(err.value)
