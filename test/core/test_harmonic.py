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


def test_the_transient_bias_bound_holds_and_is_not_vacuous():
    """Noise-free shaker tests on the nominal thesis arm from rest: the amplitude fitted after a settling time
    is biased by the free response by at most the bound, and the bound is reached within a factor of 2."""
    import math

    from conftest import CONFIG
    from mobman_ros.core.planar.builder import build_linear_model
    from mobman_ros.core.identification.harmonic import sine_fit, transient_bias
    from mobman_ros.core.model.spec import load_model
    from mobman_ros.core.planar.statespace import build_state_space
    from mobman_ros.sim.campaign import CampaignTest, SensorNoise, simulate_campaign

    spec = load_model(CONFIG / "thesis_arm_nominal.yaml")
    ratios = []
    for theta in ((0.0, 0.0), (0.5, 1.2)):
        for hz in (1.3, 2.4, 10.0, 35.0):
            w = 2 * math.pi * hz
            camp = simulate_campaign(spec, [CampaignTest(theta, w, "z", 1.0)], dwell=30.0, move_time=0.5,
                                     noise=SensorNoise(0.0, 0.0, 0.0))
            model = build_linear_model(spec, theta)
            ss = build_state_space(model)
            forced = model.tip_jacobian[0][:2] @ np.linalg.solve(1j * w * np.eye(ss.n_state) - ss.A[0],
                                                                  ss.noise_inputs[0][:, 1])[:model.n_free]
            window = 3.0 / hz
            for settle in (1.5, 6.0, 24.0):
                sel = (camp.times >= 0.5 + settle) & (camp.times <= 0.5 + settle + window)
                fitted = [abs(sine_fit(camp.times[sel], camp.tip[sel, c], w).amplitude) for c in (0, 1)]
                bias = max(abs(fitted[c] - abs(forced[c])) for c in (0, 1)) / np.linalg.norm(forced)
                ratios.append(bias / transient_bias(spec, theta, w, "z", settle, window))
    assert max(ratios) <= 1.0 and max(ratios) > 0.5  # (reached: 0.81)
