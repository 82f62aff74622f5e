"""Model files: validation names the key and the reason; round trip."""

import copy
import math

import pytest
import yaml

from conftest import CONFIG, rod
from mobman_ros.core.errors import ModelSpecError
from mobman_ros.core.model.spec import ImuMount, iso8608_to_exponential, load_model, model_to_dict, parse_model

QUARTER = yaml.safe_load((CONFIG / "quarter_car_two_link.yaml").read_text())
HALF = yaml.safe_load((CONFIG / "half_car_two_link.yaml").read_text())


def mutated(base, path, value, delete=False):
    data = copy.deepcopy(base)
    node = data
    for key in path[:-1]:
        node = node[key]
    if delete:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return data


@pytest.mark.parametrize("path,value,delete,key,reason", [
    (("links", 0, "mass"), None, True, "links[0].mass", "missing"),
    (("links", 0, "colour"), "red", False, "links[0].colour", "unknown key"),
    (("model",), "tricycle", False, "model", "unknown model"),
    (("links", 1, "stiffness"), "stiff", False, "links[1].stiffness", "must be a number"),
    (("links", 0, "mass"), 0.0, False, "links[0].mass", "> 0"),
    (("links", 0, "length"), -1.0, False, "links[0].length", "> 0"),
    (("links", 0, "stiffness"), -5.0, False, "links[0].stiffness", "> 0"),
    (("links", 0, "com"), 1.5, False, "links[0].com", "outside the link"),
    (("links", 0, "inertia"), -0.1, False, "links[0].inertia", ">= 0"),
    (("links", 0, "damping"), True, False, "links[0].damping", "must be a number"),
    (("road", "type"), "cobbles", False, "road.type", "unknown road type"),
    (("suspensions",), [{"stiffness": 1.0, "damping": 1.0}] * 2, False, "suspensions", "exactly 1"),
    (("body",), None, True, "body", "missing"),
    (("extra",), 1, False, "extra", "unknown key"),
])
def test_quarter_car_rejections(path, value, delete, key, reason):
    with pytest.raises(ModelSpecError) as info:
        parse_model(mutated(QUARTER, path, value, delete))
    assert info.value.key == key
    assert reason in str(info.value)


@pytest.mark.parametrize("path,value,key,reason", [
    (("road",), {"type": "iso8608", "class": "Z"}, "road.class", "unknown ISO 8608 road class"),
    (("suspensions",), [{"stiffness": 1.0, "damping": 1.0, "x": 0.5}], "suspensions", "exactly 2"),
    (("suspensions", 0, "x"), -0.2, "suspensions[0].x", "ahead of the CG"),
    (("body", "pitch_inertia"), 0.0, "body.pitch_inertia", "> 0"),
    (("body", "mount"), [0.0], "body.mount", "[x, z]"),
])
def test_half_car_rejections(path, value, key, reason):
    with pytest.raises(ModelSpecError) as info:
        parse_model(mutated(HALF, path, value))
    assert info.value.key == key and reason in str(info.value)


def test_the_imu_is_placed_by_the_model_file():
    spec = parse_model(mutated(HALF, ("imu",), {"xyz": [0.6, 0.0, 0.3], "rpy": [0.0, 0.15, 0.0]}))
    assert spec.imu.xyz == (0.6, 0.0, 0.3) and spec.imu.rpy == (0.0, 0.15, 0.0)
    # its z axis tilted 0.15 rad toward +x (a rotation about +y)
    assert spec.imu.rotation[:, 2] == pytest.approx([math.sin(0.15), 0.0, math.cos(0.15)])
    assert parse_model(model_to_dict(spec)) == spec
    assert parse_model(HALF).imu == ImuMount()  # default: at the CG, the body's axes
    for value, key, reason in [({"xyz": [0.6, 0.0]}, "imu.xyz", "three finite numbers"),
                               ({"rpy": [0.0, float("nan"), 0.0]}, "imu.rpy", "three finite numbers"),
                               ({"where": "roof"}, "imu.where", "unknown key"),
                               ([0.6, 0.0, 0.3], "imu", "must be a mapping")]:
        with pytest.raises(ModelSpecError) as info:
            parse_model(mutated(HALF, ("imu",), value))
        assert info.value.key == key and reason in str(info.value)


def test_nonwheeled_rejects_road_and_needs_excitation():
    with pytest.raises(ModelSpecError, match="road"):
        parse_model(dict(model="nonwheeled", links=[rod("a")], base_excitation={"intensity": {"z": 1}},
                         road={"type": "exponential", "variance": 1, "alpha": 1}))
    with pytest.raises(ModelSpecError) as info:
        parse_model(dict(model="nonwheeled", links=[rod("a")]))
    assert info.value.key == "base_excitation"
    with pytest.raises(ModelSpecError) as info:
        parse_model(dict(model="nonwheeled", links=[rod("a")],
                         base_excitation={"intensity": {"z": 1}, "modulation": {"W": 1, "a1": 0.5, "a2": 0.1}}))
    assert info.value.key == "base_excitation.modulation.a2"
    shaken = parse_model(dict(model="nonwheeled", links=[rod("a")], base_excitation={"intensity": {"z": 1}},
                              imu={"xyz": [0.1, 0.0, 0.0]}))
    assert shaken.imu == ImuMount((0.1, 0.0, 0.0)) and parse_model(model_to_dict(shaken)) == shaken


def test_duplicate_joint_names():
    with pytest.raises(ModelSpecError, match="duplicate"):
        parse_model(dict(model="nonwheeled", links=[rod("a"), rod("a")], base_excitation={"intensity": {"z": 1}}))


def test_file_errors(tmp_path):
    with pytest.raises(ModelSpecError, match="cannot read"):
        load_model(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("model: [unclosed\n")
    with pytest.raises(ModelSpecError, match="not valid YAML"):
        load_model(bad)


@pytest.mark.parametrize("name", ["nonwheeled_two_link", "quarter_car_two_link", "half_car_two_link"])
def test_round_trip(name):
    spec = load_model(CONFIG / f"{name}.yaml")
    assert parse_model(yaml.safe_load(yaml.safe_dump(model_to_dict(spec)))) == spec


def test_iso8608_mapping_matches_class_psd():
    # Gd(n0) n0^2 = sigma2 alpha / pi^2 and n_c = alpha / (2 pi), MODEL.md section 4
    variance, alpha = iso8608_to_exponential("C", 100.0)
    assert alpha == pytest.approx(2 * 3.141592653589793 / 100.0)
    assert variance * alpha / 3.141592653589793 ** 2 == pytest.approx(256e-6 * 0.1 ** 2)
    # each class is 4x the previous in PSD, hence in variance
    assert iso8608_to_exponential("D", 100.0)[0] == pytest.approx(4 * variance)


def test_road_psd_helpers_against_iso_form_and_variance():
    import numpy as np
    from scipy import integrate

    from mobman_ros.core.dynamics.excitation import road_height_psd, road_spatial_psd_hz
    from mobman_ros.core.model.spec import RoadSpec

    variance, alpha = iso8608_to_exponential("D", 50.0)
    road = RoadSpec("iso8608", variance, alpha, "D", 50.0)
    # far above the cutoff the spatial PSD is the ISO 8608 class line Gd(n0) (n / n0)^-2
    n = np.array([1.0, 3.0, 10.0])
    np.testing.assert_allclose(road_spatial_psd_hz(road, n), 1024e-6 * (n / 0.1) ** -2, rtol=2e-3)
    # one-sided spatial PSD over cycles/m and two-sided temporal PSD over rad/s both integrate to sigma2
    spatial, _ = integrate.quad(lambda x: road_spatial_psd_hz(road, x), 0, np.inf, limit=500)
    temporal, _ = integrate.quad(lambda w: road_height_psd(road, 7.0, w), -np.inf, np.inf, limit=500)
    assert spatial == pytest.approx(variance, rel=1e-6)
    assert temporal == pytest.approx(variance, rel=1e-6)
