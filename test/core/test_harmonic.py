"""Amplitude extraction: exact without noise, unbiased with noise; segments."""

import numpy as np
import pytest

from mobman_ros.core.identification.harmonic import estimate_frequency, sine_fit, still_segments


def test_exact_on_noise_free_signals():
    t = np.arange(0, 4, 0.005)
    A, w = 0.3 - 0.7j, 2 * np.pi * 3.37
    s = (A * np.exp(1j * w * t)).real + 1.25
    w_est = estimate_frequency(t, s)
    assert w_est == pytest.approx(w, rel=1e-8)
    fit = sine_fit(t, s, w_est)
    assert fit.amplitude == pytest.approx(A, abs=1e-7) and fit.offset == pytest.approx(1.25, abs=1e-7)
    assert fit.r2 > 1 - 1e-12


def test_unbiased_with_noise_and_honest_errors():
    rng = np.random.default_rng(0)
    t = np.arange(0, 5, 0.005)
    A, w, sigma = 0.02 + 0.05j, 2 * np.pi * 4.1, 0.01
    est, err = [], []
    for _ in range(400):
        s = (A * np.exp(1j * w * t)).real + sigma * rng.standard_normal(t.size)
        fit = sine_fit(t, s, w)
        est.append(fit.amplitude)
        err.append(fit.amplitude_std)
    est = np.array(est)
    mean_err = np.mean(err)
    assert abs(est.mean() - A) < 4 * mean_err / np.sqrt(est.size)  # unbiased
    assert np.std(est.real) == pytest.approx(mean_err, rel=0.15)  # the reported error is the real scatter
    assert np.std(est.imag) == pytest.approx(mean_err, rel=0.15)


def test_still_segments_and_dropped_samples():
    t = np.arange(0, 20, 0.01)
    pos = np.where(t < 5, 0.0, np.where(t < 7, (t - 5) * 0.5, 1.0))[:, None] * np.array([1.0, -1.0])
    segs, notes = still_segments(t, pos, min_duration=3.0)
    assert len(segs) == 2 and notes == []
    np.testing.assert_allclose(segs[1].positions, [1.0, -1.0])
    gappy = np.delete(np.arange(t.size), np.arange(1500, 1520))  # 0.2 s dropped in the second segment
    segs, notes = still_segments(t[gappy], pos[gappy], min_duration=3.0)
    assert "dropped samples" in notes[0] and len(segs) == 3


def _forced_and_campaign(spec, theta, w, dwell, move_time=0.5):
    from mobman_ros.core.dynamics.spatial import build_spatial_model, spatial_state_space
    from mobman_ros.sim.campaign import CampaignTest, SensorNoise, simulate_campaign

    camp = simulate_campaign(spec, [CampaignTest(theta, w, "z", 1.0)], dwell=dwell, move_time=move_time,
                             noise=SensorNoise(0.0, 0.0, 0.0, 0.0))
    model = build_spatial_model(spec, theta)
    ss = spatial_state_space(model)
    forced = model.tip_jacobian @ np.linalg.solve(1j * w * np.eye(ss.A.shape[0]) - ss.A,
                                                  ss.noise_inputs[:, 2])[:model.n_free]
    # the tip motion as the identification reads it: position, and the rotation about the pose's own (y, planar)
    signals = np.concatenate([camp.tip_position, camp.tip_position[:, :1] * 0.0], axis=1)
    from scipy.spatial.transform import Rotation

    rot = Rotation.from_quat(camp.tip_orientation)
    signals[:, 3] = (rot * Rotation.from_matrix(model.tip_pose[:3, :3]).inv()).as_rotvec()[:, 1]
    return camp, forced[[0, 2, 4]], signals


def test_the_transient_bias_bound_holds_and_is_not_vacuous():
    """Noise-free shaker tests on the nominal thesis arm from rest: the amplitude fitted after a settling time
    is biased by the free response by at most the bound, and the bound is reached within a factor of 2."""
    import math

    from conftest import CONFIG
    from mobman_ros.core.identification.harmonic import sine_fit, transient_bias
    from mobman_ros.core.model.robot import load_any_model

    spec = load_any_model(CONFIG / "thesis_arm_nominal.yaml")
    ratios = []
    for theta in ((0.0, 0.0), (0.5, 1.2)):
        for hz in (1.3, 2.4, 10.0, 35.0):
            w = 2 * math.pi * hz
            camp, forced, signals = _forced_and_campaign(spec, theta, w, 30.0)
            window = 3.0 / hz
            for settle in (1.5, 6.0, 24.0):
                sel = (camp.times >= 0.5 + settle) & (camp.times <= 0.5 + settle + window)
                fitted = np.array([sine_fit(camp.times[sel], signals[sel, c], w).amplitude for c in (0, 2, 3)])
                position = np.max(np.abs(np.abs(fitted[:2]) - np.abs(forced[:2]))) / np.linalg.norm(forced[:2])
                rotation = abs(abs(fitted[2]) - abs(forced[2])) / abs(forced[2])
                ratios.append(max(position, rotation) / transient_bias(spec, theta, w, "z", settle, window))
    assert max(ratios) <= 1.0 and max(ratios) > 0.5  # (reached: 0.81)


def test_the_free_response_fitted_beside_the_sine_leaves_no_bias():
    """The thesis arm (damped 0.4 %) 1.5 s after an abrupt start at 1.3 Hz: a plain sine fit is biased by several per
    cent; fitted beside the free response of the arm's own modes, the amplitude is the forced one to rounding."""
    import math

    from conftest import CONFIG
    from mobman_ros.core.identification.harmonic import free_modes, sine_fit, transient_bias
    from mobman_ros.core.model.robot import load_any_model

    spec = load_any_model(CONFIG / "thesis_arm_nominal.yaml")
    theta, w, settle = (0.5, 1.2), 2 * math.pi * 1.3, 1.5
    camp, forced, signals = _forced_and_campaign(spec, theta, w, 8.0)
    sel = camp.times >= 0.5 + settle
    t = camp.times[sel] - camp.times[sel][0]
    plain = sine_fit(t, signals[sel, 2], w).amplitude
    free = sine_fit(t, signals[sel, 2], w, free_modes(spec, theta, settle)).amplitude
    start = np.exp(1j * w * (camp.times[sel][0] - 0.5))  # the forced phase at the window's start
    assert abs(plain / start - forced[1]) / abs(forced[1]) > 0.01
    assert abs(free / start - forced[1]) / abs(forced[1]) < 1e-7
    assert transient_bias(spec, theta, w, "z", settle, t[-1]) > 0.01


def test_the_required_dwell_meets_the_bias_it_promises():
    import math

    from conftest import CONFIG
    from mobman_ros.core.identification.harmonic import required_dwell, transient_bias
    from mobman_ros.core.model.robot import load_any_model

    spec = load_any_model(CONFIG / "thesis_arm_nominal.yaml")
    for theta, hz in (((0.0, 0.0), 1.6), ((0.8, 2.0), 5.5), ((0.3, -1.0), 12.7)):
        w = 2 * math.pi * hz
        dwell = required_dwell(spec, theta, w, "z", 2.0)
        bias = transient_bias(spec, theta, w, "z", 2.0, dwell - 2.0)
        # the bound at the dwell is 1 % (or below it when three cycles are the longer need), and not before
        assert bias <= 0.01 * (1 + 1e-9)
        assert bias > 0.0099 or dwell - 2.0 == 3.0 / hz
