"""The excitation estimated online from a base IMU (no ROS): buffered samples, a periodic estimate, its use.

A wheeled model's road roughness (:class:`OnlineRoadExcitation`), or a shaken base's acceleration intensities
(:class:`OnlineBaseExcitation`, which see).

The node buffers the IMU's vertical samples (each with the speed driven),
asks :meth:`OnlineRoadExcitation.snapshot` for a copy at its own low rate,
runs :func:`~mobman_ros.core.analysis.excitation_estimate.estimate_road` on it off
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
from typing import NamedTuple

import numpy as np

from ..core.dynamics.excitation import GRAVITY
from ..core.model.robot import as_chain
from ..core.analysis.excitation_estimate import (BASE_AXES, BaseEstimate, EstimateSettings, RoadEstimate, Stretch,
                                        base_intensities, estimate_base, estimate_road, steady_stretches,
                                        with_base_intensities)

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


class _OnlineExcitation:
    """The shared part: the buffer of the last ``window`` s of IMU samples, the estimate in use and its age."""

    def __init__(self, settings: ExcitationSettings) -> None:
        self.settings = settings
        self._samples: deque = deque()  # (stamp s, the sample's values...), oldest first
        self.in_use = None
        self.in_use_stamp = -math.inf
        self.last_failure = ""

    def _buffer(self, stamp: float, values: tuple) -> str:
        """Append one sample; "" if kept, else why not."""
        samples = self._samples
        if samples and stamp <= samples[-1][0]:
            if samples[-1][0] - stamp <= self.settings.window:
                return "IMU stamp not after the previous one"
            # more than a window back: a new timeline (a bag looped, a clock reset, or the last sample's stamp
            # was a stray far ahead); the buffer starts again rather than refusing every sample from now on
            samples.clear()
        samples.append((stamp, *values))
        while samples and samples[0][0] < stamp - self.settings.window:
            samples.popleft()
        return ""

    def _held(self) -> np.ndarray | None:
        """The buffer as rows (a copy), or None while less than a window is held."""
        samples = self._samples
        if not samples or samples[-1][0] - samples[0][0] < 0.9 * self.settings.window:
            return None
        return np.array(samples)

    @staticmethod
    def sample_rate(stamps: np.ndarray) -> float:
        return 1.0 / float(np.median(np.diff(stamps)))

    def rate(self) -> float:
        """Hz, the buffered samples' rate."""
        return self.sample_rate(np.array([sample[0] for sample in self._samples]))

    def latest_stamp(self) -> float:
        return self._samples[-1][0] if self._samples else -math.inf

    def on_imu_message(self, stamp: float, accel, rates) -> str:
        """Buffer what this estimate reads of one IMU message: ``accel`` (3,) m/s^2, ``rates`` (3,) rad/s or None
        (REP-145: none); "" if kept, else why not (a counted rejection for the caller)."""
        raise NotImplementedError

    def estimate_snapshot(self, snapshot, spec, theta):
        """The estimate of a :meth:`snapshot` for ``spec`` at the pose ``theta`` (pure: for a worker thread; the
        sample rate read with the snapshot). Raises ExcitationError when there is none."""
        raise NotImplementedError

    def spec_in_use(self, stamp: float, spec):
        """The model the estimator runs with at ``stamp``: ``spec`` (the model file's, a road's scale applied to
        its outputs: :meth:`apply`), unless the estimate replaces it."""
        return spec

    def _use(self, estimate, stamp: float) -> None:
        self.in_use, self.in_use_stamp, self.last_failure = estimate, stamp, ""

    def fail(self, reason: str) -> None:
        self.last_failure = reason

    def current(self, stamp: float):
        """The estimate in use at ``stamp`` (s), or None (the model file's excitation)."""
        if self.in_use is not None and stamp - self.in_use_stamp <= self.settings.max_age:
            return self.in_use
        return None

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
            return f"estimated: {self._describe(est)}, {stamp - self.in_use_stamp:.0f} s old" + silence
        why = self.last_failure or "no estimate yet"
        if self.in_use is not None:
            why = f"the last estimate is {stamp - self.in_use_stamp:.0f} s old; {why}"
        return f"model file: {self._model_file_text()} ({why}{silence})"

    def _describe(self, estimate) -> str:
        raise NotImplementedError

    def _model_file_text(self) -> str:
        raise NotImplementedError


class OnlineRoadExcitation(_OnlineExcitation):
    """Buffer, snapshot, accept and apply road-variance estimates of one wheeled model."""

    def __init__(self, model_variance: float, settings: ExcitationSettings = ExcitationSettings()) -> None:
        super().__init__(settings)
        self.model_variance = float(model_variance)
        self._speed = math.nan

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
        return self._buffer(stamp, (accel_z, self._speed))

    def on_imu_message(self, stamp: float, accel, rates) -> str:
        return self.on_imu(stamp, accel[2])

    def snapshot(self) -> tuple[list[Stretch], float] | None:
        """The buffered samples as stretches of steady speed (a copy) and their rate (Hz), or None while less than
        a window is held."""
        data = self._held()
        if data is None:
            return None
        t = data[:, 0]
        fs = self.sample_rate(t)
        return steady_stretches(t, data[:, 1], data[:, 2], fs, self.settings.speed_band), fs

    def estimate(self, model, stretches: list[Stretch], fs: float) -> RoadEstimate:
        """The estimate of the stretches (pure: for a worker thread). Raises ExcitationError when there is none."""
        return estimate_road(model, stretches, fs, self.settings.estimate)

    def estimate_snapshot(self, snapshot, spec, theta) -> RoadEstimate:
        from ..core.analysis.decisions import linear_model

        stretches, fs = snapshot
        return self.estimate(linear_model(spec, theta), stretches, fs)

    def accept(self, estimate: RoadEstimate, stamp: float) -> bool:
        """Use ``estimate`` (made of samples up to ``stamp``) if its interval is narrow enough; True if used."""
        v = estimate.variance
        if not (v.value > 0 and (v.high - v.low) / 2.0 <= self.settings.max_relative_ci * v.value):
            self.last_failure = (f"the estimate {v.value:.3g} m^2 (95 % {v.low:.3g} to {v.high:.3g}) is too uncertain "
                                 f"to use (max_relative_ci {self.settings.max_relative_ci:g})")
            return False
        self._use(estimate, stamp)
        return True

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

    def _describe(self, est: RoadEstimate) -> str:
        v = est.variance
        return (f"road variance {v.value:.3g} m^2 (95 % {v.low:.3g} to {v.high:.3g}), ISO 8608 class "
                f"{est.iso8608_class}, from {est.segments} segment(s)")

    def _model_file_text(self) -> str:
        return f"road variance {self.model_variance:.3g} m^2"


class BaseExcitationInUse(NamedTuple):
    """A shaken base's estimate with what it makes of the tip: the model with the estimated intensities, and the
    major tip variance (m^2) at the pose of the estimate for the intensities' 95 % lows, values and highs (the
    covariance grows with every intensity, so these bound it) and for the model file's."""

    estimate: BaseEstimate
    spec: object
    major: tuple[float, float, float]
    major_model_file: float


class OnlineBaseExcitation(_OnlineExcitation):
    """Buffer, snapshot, accept and apply a shaken base's acceleration intensities (one non-wheeled model).

    Each axis is linear in its own intensity, not the covariance as a whole in one number: an estimate in use
    replaces the model's intensities (:func:`~mobman_ros.core.analysis.excitation_estimate.with_base_intensities`), and its
    band is the tip's major variance at the intervals' lows and highs. Without rates (the message's
    angular_velocity_covariance[0] = -1, REP-145) the angular intensities stay the model file's.
    """

    def __init__(self, spec, settings: ExcitationSettings = ExcitationSettings()) -> None:
        super().__init__(settings)
        self.model_spec = as_chain(spec)

    def on_imu_message(self, stamp: float, accel, rates) -> str:
        return self.on_imu(stamp, accel, rates)

    def on_imu(self, stamp: float, accel, gyro=None) -> str:
        """Buffer one sample: ``accel`` (3,) m/s^2 (gravity included), ``gyro`` (3,) rad/s or None."""
        accel = tuple(float(a) for a in accel)
        gyro = (math.nan,) * 3 if gyro is None else tuple(float(g) for g in gyro)
        if not (math.isfinite(stamp) and all(map(math.isfinite, accel))
                and (all(map(math.isfinite, gyro)) or all(map(math.isnan, gyro)))):
            return "non-finite IMU sample"
        if max(map(abs, accel)) > SATURATION:
            return f"IMU beyond {SATURATION:.0f} m/s^2 (saturated)"
        return self._buffer(stamp, accel + gyro)

    def snapshot(self) -> tuple[np.ndarray, np.ndarray | None, float] | None:
        """(accel (n, 3), gyro (n, 3) or None, Hz) of the buffer, or None while less than a window is held."""
        data = self._held()
        if data is None:
            return None
        gyro = data[:, 4:7]
        return data[:, 1:4], (None if np.isnan(gyro).any() else gyro), self.sample_rate(data[:, 0])

    def estimate(self, snapshot, theta) -> BaseExcitationInUse:
        """The intensities of a snapshot and the tip variance they make at ``theta`` (pure: for a worker
        thread). Raises ExcitationError when there is none."""
        from ..core.analysis.decisions import major_sigma

        accel, gyro, fs = snapshot
        est = estimate_base(accel, gyro, fs, self.settings.estimate, mount=self.model_spec.imu,
                            angular=base_intensities(self.model_spec))
        axes = [axis for axis in BASE_AXES if axis in est.intensity]

        def at(pick):
            return with_base_intensities(self.model_spec, {axis: pick(est.intensity[axis]) for axis in axes})

        def major(spec) -> float:
            return major_sigma(spec, theta, 0.0, "level") ** 2

        spec = at(lambda i: i.value)
        return BaseExcitationInUse(est, spec, (major(at(lambda i: i.low)), major(spec), major(at(lambda i: i.high))),
                                   major(self.model_spec))

    def estimate_snapshot(self, snapshot, spec, theta) -> BaseExcitationInUse:
        return self.estimate(snapshot, theta)

    def accept(self, result: BaseExcitationInUse, stamp: float) -> bool:
        """Use ``result`` if the tip's major variance is known within ``max_relative_ci``; True if used."""
        low, value, high = result.major
        if not (value > 0 and (high - low) / 2.0 <= self.settings.max_relative_ci * value):
            self.last_failure = (f"the estimate puts the tip's major variance at {value:.3g} m^2 (95 % {low:.3g} to "
                                 f"{high:.3g}): too uncertain to use (max_relative_ci "
                                 f"{self.settings.max_relative_ci:g})")
            return False
        self._use(result, stamp)
        return True

    def spec_in_use(self, stamp: float, spec=None):
        """The model with the intensities in use at ``stamp``: estimated, or the model file's."""
        result = self.current(stamp)
        return self.model_spec if result is None else result.spec

    def apply(self, estimate):
        """(the estimate as it is: the estimator already runs with the intensities in use; its band as
        :meth:`band`), as :meth:`OnlineRoadExcitation.apply`."""
        return estimate, self.band(estimate, estimate.stamp)

    def band(self, estimate, stamp: float) -> tuple[float, float, float] | None:
        """(low, high) of ``estimate``'s major variance's 95 % band and its ratio to the model file's excitation's
        (inf where the model file's moves the tip not at all), or None while the model file's is in use."""
        result = self.current(stamp)
        if result is None:
            return None
        low, value, high = result.major  # (value > 0: see accept)
        major = float(estimate.principal_variances[0])
        ratio = value / result.major_model_file if result.major_model_file > 0.0 else math.inf
        return major * low / value, major * high / value, ratio

    def _describe(self, result: BaseExcitationInUse) -> str:
        words = ", ".join(f"{axis} {i.value:.3g} (95 % {i.low:.3g} to {i.high:.3g})"
                          for axis, i in result.estimate.intensity.items())
        return f"base intensities {words}, from {result.estimate.segments} segment(s)"

    def _model_file_text(self) -> str:
        values = base_intensities(self.model_spec)
        return "base intensities " + ", ".join(f"{axis} {q:.3g}" for axis, q in values.items())
