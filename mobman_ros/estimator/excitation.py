"""The road roughness estimated online from a body IMU (no ROS): buffered samples, a periodic estimate, its use.

The node buffers the IMU's vertical samples (each with the speed driven),
asks :meth:`OnlineRoadExcitation.snapshot` for a copy at its own low rate,
runs :func:`~mobman_ros.core.excitation_estimate.estimate_road` on it off
the update path, and hands the answer back (:meth:`accept`). Every
covariance is linear in the road variance (MODEL.md section 4: the road's
innovation intensity is 2 alpha sigma2 v), so the estimate is applied by
scaling the published covariances by sigma2_hat / sigma2_model; the mean
deflection does not depend on it. An estimate is used only while it is
younger than ``max_age`` (in the IMU's time) and its 95 % interval is within
``max_relative_ci`` of it; otherwise the model file's excitation is used,
and :meth:`status` says which and why.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from ..core.excitation import GRAVITY
from ..core.excitation_estimate import EstimateSettings, RoadEstimate, Stretch, estimate_road, steady_stretches

#: m/s^2: a sample beyond this is a saturated or broken sensor (16 g, the usual full scale)
SATURATION = 16.0 * GRAVITY
#: s of input time without an IMU sample that the status reports as the IMU's silence
SILENCE = 1.0


@dataclass(frozen=True)
class ExcitationSettings:
    """window : s of IMU samples an estimate uses; period : s between estimates; max_age : s an estimate stays in
    use; max_relative_ci : the largest half-width of its 95 % interval, relative to it, for it to be used;
    speed_band : the relative speed change that ends a stretch of steady driving; estimate : how the spectra are
    estimated."""

    window: float = 60.0
    period: float = 5.0
    max_age: float = 120.0
    max_relative_ci: float = 0.5
    speed_band: float = 0.05
    estimate: EstimateSettings = EstimateSettings()


class OnlineRoadExcitation:
    """Buffer, snapshot, accept and apply road-variance estimates of one wheeled model."""

    def __init__(self, model_variance: float, settings: ExcitationSettings = ExcitationSettings()) -> None:
        self.model_variance = float(model_variance)
        self.settings = settings
        self._samples: deque = deque()  # (stamp s, vertical acceleration m/s^2, speed m/s)
        self._speed = math.nan
        self.in_use: RoadEstimate | None = None
        self.in_use_stamp = -math.inf
        self.last_failure = ""

    def note_speed(self, speed: float) -> None:
        """The forward speed now (m/s; from accepted odometry)."""
        self._speed = float(speed)

    def on_imu(self, stamp: float, accel_z: float) -> str:
        """Buffer one vertical sample; "" if kept, else why not (a counted rejection for the caller)."""
        if not (math.isfinite(stamp) and math.isfinite(accel_z)):
            return "non-finite IMU sample"
        if abs(accel_z) > SATURATION:
            return f"IMU beyond {SATURATION:.0f} m/s^2 (saturated)"
        if not math.isfinite(self._speed):
            return "no odometry yet (the IMU's speed is unknown)"
        samples = self._samples
        if samples and stamp <= samples[-1][0]:
            if samples[-1][0] - stamp <= self.settings.window:
                return "IMU stamp not after the previous one"
            # more than a window back: a new timeline (a bag looped, a clock reset, or the last sample's stamp
            # was a stray far ahead); the buffer starts again rather than refusing every sample from now on
            samples.clear()
        samples.append((stamp, accel_z, self._speed))
        while samples and samples[0][0] < stamp - self.settings.window:
            samples.popleft()
        return ""

    def snapshot(self) -> list[Stretch] | None:
        """The buffered samples as stretches of steady speed (a copy), or None while less than a window is held."""
        samples = self._samples
        if not samples or samples[-1][0] - samples[0][0] < 0.9 * self.settings.window:
            return None
        data = np.array(samples)
        t = data[:, 0]
        return steady_stretches(t, data[:, 1], data[:, 2], self.sample_rate(t), self.settings.speed_band)

    @staticmethod
    def sample_rate(stamps: np.ndarray) -> float:
        return 1.0 / float(np.median(np.diff(stamps)))

    def rate(self) -> float:
        """Hz, the buffered samples' rate."""
        return self.sample_rate(np.array([sample[0] for sample in self._samples]))

    def latest_stamp(self) -> float:
        return self._samples[-1][0] if self._samples else -math.inf

    def estimate(self, model, stretches: list[Stretch], fs: float) -> RoadEstimate:
        """The estimate of a snapshot (pure: for a worker thread). Raises ExcitationError when there is none."""
        return estimate_road(model, stretches, fs, self.settings.estimate)

    def accept(self, estimate: RoadEstimate, stamp: float) -> bool:
        """Use ``estimate`` (made of samples up to ``stamp``) if its interval is narrow enough; True if used."""
        v = estimate.variance
        if not (v.value > 0 and (v.high - v.low) / 2.0 <= self.settings.max_relative_ci * v.value):
            self.last_failure = (f"the estimate {v.value:.3g} m^2 (95 % {v.low:.3g} to {v.high:.3g}) is too uncertain "
                                 f"to use (max_relative_ci {self.settings.max_relative_ci:g})")
            return False
        self.in_use, self.in_use_stamp, self.last_failure = estimate, stamp, ""
        return True

    def fail(self, reason: str) -> None:
        self.last_failure = reason

    def current(self, stamp: float) -> RoadEstimate | None:
        """The estimate in use at ``stamp`` (s), or None (the model file's excitation)."""
        if self.in_use is not None and stamp - self.in_use_stamp <= self.settings.max_age:
            return self.in_use
        return None

    def scale(self, stamp: float) -> tuple[float, float, float]:
        """(ratio, its 95 % low, high) of the road variance in use to the model file's (1, 1, 1 for the file's)."""
        est = self.current(stamp)
        if est is None:
            return 1.0, 1.0, 1.0
        v = est.variance
        return v.value / self.model_variance, max(v.low, 0.0) / self.model_variance, v.high / self.model_variance

    def apply(self, estimate):
        """(the estimate scaled to the road variance in use, or as it is; (low, high) of its major variance's 95 %
        band and the ratio, or None while the model file's excitation is in use)."""
        if self.current(estimate.stamp) is None:
            return estimate, None
        ratio, low, high = self.scale(estimate.stamp)
        major = float(estimate.principal_variances[0])
        return estimate.scaled(ratio), (major * low, major * high, ratio)

    def due(self, stamp: float, last: float) -> bool:
        """True when an estimate made at ``last`` (IMU time) is ``period`` old at ``stamp``."""
        return stamp - last >= self.settings.period

    def status(self, stamp: float) -> str:
        """Which excitation is in use at ``stamp`` (s, the inputs' time) and why, for /diagnostics; an IMU silent for
        over SILENCE s by then is said (its last estimate stays in use until ``max_age``)."""
        last = self.latest_stamp()
        if last == -math.inf:
            silence = "; no IMU sample yet"
        else:
            silence = f"; the IMU silent for {stamp - last:.1f} s" if stamp - last > SILENCE else ""
        est = self.current(stamp)
        if est is not None:
            v = est.variance
            return (f"estimated: road variance {v.value:.3g} m^2 (95 % {v.low:.3g} to {v.high:.3g}), ISO 8608 class "
                    f"{est.iso8608_class}, {stamp - self.in_use_stamp:.0f} s old, from {est.segments} segment(s)"
                    + silence)
        why = self.last_failure or "no estimate yet"
        if self.in_use is not None:
            why = f"the last estimate is {stamp - self.in_use_stamp:.0f} s old; {why}"
        return f"model file: road variance {self.model_variance:.3g} m^2 ({why}{silence})"
