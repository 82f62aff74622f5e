"""The excitation estimated over a recorded bag: its IMU, odometry and joint states read, cut and estimated.

Wheeled models: the IMU's vertical acceleration, cut into stretches of a
steady speed (odometry interpolated at the IMU's stamps;
:func:`~mobman_ros.core.analysis.excitation_estimate.steady_stretches`), each against
the model's response at its speed, at the arm's median pose; the stretches
at rest are counted and left out. Non-wheeled: the base IMU's accelerations and rates. An estimate over
the whole bag, and one per window of ``window`` seconds (or the reason a
window has none).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .bag import BagError, BagReader
from .bag.reader import Decoder
from .core.model.robot import as_chain
from .core.analysis.excitation_estimate import (BaseEstimate, EstimateSettings, ExcitationError, RoadEstimate, base_intensities,
                                       estimate_base, estimate_road, steady_stretches)
from .messages import imu_readings, stamp_seconds


@dataclass(frozen=True)
class BagTopics:
    imu: str = "/base_imu"
    odometry: str = "/odom"
    joint_states: str = "/joint_states"


@dataclass
class _Series:
    t: list = field(default_factory=list)
    values: list = field(default_factory=list)


@dataclass(frozen=True)
class WindowEstimate:
    """One window's estimate, or why it has none."""

    t_start: float  # s from the bag's first IMU sample
    t_end: float
    estimate: RoadEstimate | BaseEstimate | None
    reason: str = ""


@dataclass(frozen=True)
class BagExcitation:
    """The estimate over the whole bag and per window; what was read and left out."""

    estimate: RoadEstimate | BaseEstimate
    windows: list[WindowEstimate]
    imu_samples: int
    sample_rate: float
    theta: np.ndarray
    notes: list[str]


def _read(path: str | Path, spec, topics: BagTopics):
    imu, odom, joints = _Series(), _Series(), _Series()
    decode = Decoder()
    names = list(spec.joint_names)
    bad_imu = 0
    with BagReader(path) as reader:
        wanted = [topics.imu, topics.joint_states] + ([topics.odometry] if spec.wheeled else [])
        for raw in reader.messages(topics=wanted):
            msg = decode(raw)
            t = stamp_seconds(msg.header.stamp)
            if raw.topic == topics.imu:
                accel, rates = imu_readings(msg)
                row = [*accel, *(rates or (math.nan,) * 3)]  # (NaN rates: the message has none)
                if not all(math.isfinite(v) for v in row[:3] + [t]) or any(math.isinf(v) for v in row[3:]):
                    bad_imu += 1
                    continue
                imu.t.append(t)
                imu.values.append(row)
            elif raw.topic == topics.odometry:
                odom.t.append(t)
                odom.values.append(msg.twist.twist.linear.x)
            else:
                try:
                    index = [list(msg.name).index(n) for n in names]
                except ValueError:
                    continue
                joints.t.append(t)
                joints.values.append([msg.position[i] for i in index])
    if not imu.t:
        raise BagError(f"{path}: no (finite) messages on {topics.imu}")
    if spec.wheeled and not odom.t:
        raise BagError(f"{path}: a {spec.model} needs {topics.odometry} for the speed")
    if not joints.t:
        raise BagError(f"{path}: no {topics.joint_states} message names every chain joint ({', '.join(names)})")
    notes = [f"{bad_imu} IMU message(s) with non-finite values left out"] if bad_imu else []
    if np.isnan(np.array(imu.values)[:, 3:]).any():
        notes.append("the IMU's angular rates are missing (REP-145) or not finite in some messages: the estimate "
                     "goes without them")
    theta = np.median(np.array(joints.values), axis=0)
    return (np.array(imu.t), np.array(imu.values)), (np.array(odom.t), np.array(odom.values)), theta, notes


def estimate_bag(path: str | Path, spec, *, topics: BagTopics = BagTopics(),
                 settings: EstimateSettings = EstimateSettings(), window: float = 60.0,
                 speed_band: float = 0.05) -> BagExcitation:
    """The excitation of ``spec``'s base over the bag (and per ``window`` s), from its IMU.

    Raises
    ------
    BagError
        If the bag lacks the IMU, the odometry (wheeled) or joint states naming the chain's joints.
    ExcitationError
        If the whole bag gives no estimate (too short, or never driven at a steady speed).
    """
    spec = as_chain(spec)
    (t, imu), (t_odom, v_odom), theta, notes = _read(path, spec, topics)
    order = np.argsort(t, kind="stable")
    t, imu = t[order], imu[order]
    fs = 1.0 / float(np.median(np.diff(t))) if t.size > 1 else 0.0
    if not (fs > 0 and math.isfinite(fs)):
        raise ExcitationError("the IMU stamps do not give a sample rate")
    if spec.wheeled:
        from .core.analysis.decisions import linear_model

        model = linear_model(spec, theta)
        speed = np.interp(t, t_odom, v_odom)

        def run(sel: np.ndarray):
            roll_rate = imu[sel, 3] if settings.fit_track_correlation else None
            if roll_rate is not None and np.isnan(roll_rate).any():
                raise ExcitationError("fit_track_correlation: the IMU's messages carry no roll rate (REP-145)")
            return estimate_road(model, steady_stretches(t[sel], imu[sel, 2], speed[sel], fs, speed_band, roll_rate),
                                 fs, settings)
    else:
        rates = None if np.isnan(imu[:, 3:]).any() else imu[:, 3:]

        def run(sel: np.ndarray):
            return estimate_base(imu[sel, :3], None if rates is None else rates[sel], fs, settings, mount=spec.imu,
                                 angular=base_intensities(spec))

    whole = run(np.ones(t.size, dtype=bool))
    windows = []
    edges = np.arange(t[0], t[-1] + 1e-9, window)
    for a in edges.tolist():
        sel = (t >= a) & (t < a + window)
        try:
            windows.append(WindowEstimate(a - t[0], min(a + window, t[-1]) - t[0], run(sel)))
        except ExcitationError as err:
            windows.append(WindowEstimate(a - t[0], min(a + window, t[-1]) - t[0], None, str(err)))
    return BagExcitation(whole, windows, int(t.size), fs, theta, notes)


def _interval_pair(interval) -> list[float]:
    return [interval.low, interval.high]


def estimate_json(estimate: RoadEstimate | BaseEstimate) -> dict:
    """The estimate as the command's JSON keys: ``road`` or ``base_excitation``."""
    if isinstance(estimate, RoadEstimate):
        return {"road": {"variance": estimate.variance.value, "variance_ci95": _interval_pair(estimate.variance),
                         "alpha": estimate.alpha, "alpha_ci95": list(estimate.alpha_ci95) if estimate.alpha_ci95
                         else None, "track_correlation": estimate.track_correlation,
                         "track_correlation_ci95": (list(estimate.track_correlation_ci95)
                                                    if estimate.track_correlation_ci95 else None),
                         "iso8608_class": estimate.iso8608_class, "speed": estimate.speed,
                         "segments": estimate.segments, "band_hz": list(estimate.band)}}
    return {"base_excitation": {"intensity": {k: v.value for k, v in estimate.intensity.items()},
                                "intensity_ci95": {k: _interval_pair(v) for k, v in estimate.intensity.items()},
                                "segments": estimate.segments, "band_hz": list(estimate.band)}}


def bag_json(result: BagExcitation) -> dict:
    """The whole command's JSON: the estimate's keys, ``windows``, and what was read."""
    out = estimate_json(result.estimate)
    out["windows"] = [dict(t_start=w.t_start, t_end=w.t_end, **(estimate_json(w.estimate) if w.estimate else
                                                                 {"error": w.reason})) for w in result.windows]
    out.update(imu_samples=result.imu_samples, sample_rate=result.sample_rate, theta=result.theta.tolist(),
               notes=result.notes)
    return out
