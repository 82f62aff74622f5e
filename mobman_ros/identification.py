"""Identification from a campaign bag: find the tests, extract amplitudes, fit; any chain model of a shaken base.

The campaign bag holds ``/joint_states`` (the arm still in one pose per
test), ``/base_imu`` (sensor_msgs/Imu of the base: accelerations with
gravity, and angular rates) and ``/tip_pose`` (geometry_msgs/PoseStamped, in
the IMU's frame, the chain root's: position and orientation, from motion
capture). Topic names are configurable. Each still segment becomes a
candidate test; a candidate is accepted or rejected with the reason, and
accepted ones feed :func:`mobman_ros.core.identification.identify.identify`.
The shaken axis of a test is found from the IMU: a rotation when an angular
rate carries a steady sine, else the accelerometer axis that moves most.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np
from scipy.spatial.transform import Rotation

from .bag.errors import BagError
from .bag.cdr import (IMU_DOUBLES, POSE_DOUBLES, JointStateSample, StampedDoubles, decode_joint_state,
                      decode_stamped_doubles, imu_readings_of)
from .bag.reader import BagReader, Decoder, cdr_decoder, read_fields
from .core.dynamics.modes import natural_frequencies
from .core.dynamics.spatial import build_spatial_model
from .core.identification.harmonic import (estimate_frequency, excitation_runs, free_modes, required_dwell,
                                           sine_fit, still_segments, transient_bias)
from .core.identification.identify import (PLANE_COMPONENTS, TIP_COMPONENTS, HarmonicTest, IdentificationResult,
                                           identify)
from .core.model.robot import BASE_AXES, SpatialModelSpec
from .messages import imu_readings, stamp_seconds


@dataclass(frozen=True)
class CampaignConfig:
    """Topics and thresholds of test detection (all have defaults and command-line flags)."""

    joint_states_topic: str = "/joint_states"
    imu_topic: str = "/base_imu"
    tip_topic: str = "/tip_pose"
    tip_frame: str = ""  # frame the tip poses must be in; "": the IMU's
    settle: float = 2.0  # s skipped at the start of each test
    min_duration: float | None = None  # s of a test after settling; None: min_cycles of its frequency
    min_cycles: float = 3.0  # cycles of the excitation a test needs after settling (when min_duration is None)
    max_joint_speed: float = 1e-3  # rad/s
    min_accel: float = 0.05  # m/s^2 amplitude of the excitation
    min_rate: float = 0.002  # rad/s amplitude of the base's angular rate above which a test is a rotation
    min_r2: float = 0.9  # fraction of the base acceleration a sine must explain
    resonance_margin: float = 0.03  # relative distance to a nominal natural frequency
    #: a parameter the tests would determine worse than this (relative standard error) is kept at nominal
    max_relative_error: float = 0.3
    #: fits of the amplitudes beside the free response of the last identified model's modes, at most (0: none)
    free_response_passes: int = 3


@dataclass
class TestRecord:
    """A candidate test and what became of it."""

    index: int
    t_start: float
    t_end: float
    theta: list[float]
    accepted: bool = False
    reason: str = ""
    omega: float = math.nan
    axis: str = ""
    base_amplitude: complex = 0j
    tip_amplitude: list[complex] = field(default_factory=list)  # TIP_COMPONENTS; NaN where not measured
    noise: list[float] = field(default_factory=list)
    r2: dict[str, float] = field(default_factory=dict)
    transient_bias: float = math.nan  # bound on the amplitudes' bias by the free response (nominal model)
    required_dwell: float = math.nan  # s of shaking the nominal model needs for a bias bound of 1 % (default settle)
    free_response_fitted: bool = False  # the amplitudes fitted beside the free response of the corrected model's modes
    window: "_TipWindow | None" = field(default=None, repr=False)  # the tip samples the amplitudes come from

    def to_json(self) -> dict:
        def c(z: complex) -> dict | None:
            if not np.isfinite(z):
                return None
            return {"re": z.real, "im": z.imag, "abs": abs(z), "phase_rad": math.atan2(z.imag, z.real)}

        out = {"index": self.index, "t_start": self.t_start, "t_end": self.t_end, "theta": self.theta,
               "accepted": self.accepted, "reason": self.reason}
        if self.accepted or not math.isnan(self.omega):
            out.update({"omega": self.omega, "frequency_hz": self.omega / (2 * math.pi), "axis": self.axis,
                        "base_amplitude": c(self.base_amplitude),
                        "tip_amplitude": dict(zip(TIP_COMPONENTS, (c(z) for z in self.tip_amplitude))),
                        "noise": dict(zip(TIP_COMPONENTS, (v if math.isfinite(v) else None for v in self.noise))),
                        "r2": self.r2, "transient_bias": self.transient_bias, "required_dwell": self.required_dwell,
                        "free_response_fitted": self.free_response_fitted})
        return out


class _TipWindow(NamedTuple):
    """A test's tip samples: times from the fit window's start (s) and position (3) and small rotation (3)."""

    t: np.ndarray
    signals: np.ndarray


@dataclass
class _Series:
    t: list = field(default_factory=list)
    values: list = field(default_factory=list)
    frames: set = field(default_factory=set)


class _Recording:
    """The three series of a campaign bag, as arrays."""

    def __init__(self, joints: _Series, imu: _Series, tip: _Series) -> None:
        self.joint_t, self.joints = np.array(joints.t), np.array(joints.values)
        self.imu_t, self.imu = np.array(imu.t), np.array(imu.values).reshape(-1, 6)  # accel (3), rate (3)
        self.tip_t, self.tip = np.array(tip.t), np.array(tip.values).reshape(-1, 7)  # position (3), quaternion (4)
        self.imu_frames, self.tip_frames = imu.frames, tip.frames


def _read(bag_path: str | Path, spec: SpatialModelSpec, cfg: CampaignConfig) -> tuple[_Recording, list[str]]:
    joints, imu, tip = _Series(), _Series(), _Series()
    decode = Decoder()

    def joint_fields(raw):
        msg = decode(raw)
        return JointStateSample(stamp_seconds(msg.header.stamp), tuple(msg.name), tuple(msg.position))

    def imu_fields(raw):
        msg = decode(raw)
        return _ImuReading(stamp_seconds(msg.header.stamp), msg.header.frame_id, *imu_readings(msg))

    def tip_fields(raw):
        msg = decode(raw)
        p, q = msg.pose.position, msg.pose.orientation
        return StampedDoubles(stamp_seconds(msg.header.stamp), msg.header.frame_id,
                              (p.x, p.y, p.z, q.x, q.y, q.z, q.w))

    # topic -> (its type, the hand-written decoder, the fields by the generic decoder)
    readers = {cfg.joint_states_topic: ("sensor_msgs/msg/JointState", decode_joint_state, joint_fields),
               cfg.imu_topic: ("sensor_msgs/msg/Imu", _imu_readings, imu_fields),
               cfg.tip_topic: ("geometry_msgs/msg/PoseStamped", _tip_pose, tip_fields)}
    fast: dict[int, object] = {}  # channel id -> its hand-written decoder, or None
    names, index = None, []
    left_out, why = Counter(), {}  # topic -> undecodable messages left out, and the last one's reason
    with BagReader(bag_path) as reader:
        for raw in reader:
            entry = readers.get(raw.topic)
            if entry is None:
                continue
            msgtype, decoder, generic = entry
            if raw.channel.id not in fast:
                fast[raw.channel.id] = cdr_decoder(raw, msgtype, decoder)
            try:
                sample = read_fields(raw, fast[raw.channel.id], generic)
            except BagError as err:
                left_out[raw.topic] += 1
                why[raw.topic] = str(err)
                continue
            if raw.topic == cfg.joint_states_topic:
                if sample.names != names:  # (a driver sends the same names every time: mapped once)
                    try:
                        index = [sample.names.index(name) for name in spec.joint_names]
                    except ValueError as err:
                        raise BagError(f"{cfg.joint_states_topic}: joint names {list(sample.names)} lack a model "
                                       f"joint ({', '.join(spec.joint_names)})") from err
                    names = sample.names
                joints.t.append(sample.stamp)
                joints.values.append([sample.positions[i] for i in index])
            elif raw.topic == cfg.imu_topic:
                imu.t.append(sample.stamp)
                imu.values.append([*sample.accel, *(sample.rates or (0.0, 0.0, 0.0))])
                imu.frames.add(sample.frame_id)
            else:
                tip.t.append(sample.stamp)
                tip.values.append(sample.values)
                tip.frames.add(sample.frame_id)
        errors = list(reader.errors)
    errors += [f"{topic}: {n} undecodable message(s) left out ({why[topic]})" for topic, n in left_out.items()]
    for topic, series in ((cfg.joint_states_topic, joints), (cfg.imu_topic, imu), (cfg.tip_topic, tip)):
        if not series.t:
            raise BagError(f"{bag_path}: no messages on {topic}")
    return _Recording(joints, imu, tip), errors


class _ImuReading(NamedTuple):
    """What the identification reads of an Imu."""

    stamp: float  # s
    frame_id: str
    accel: tuple[float, float, float]  # m/s^2
    rates: tuple[float, float, float] | None  # rad/s; None: the message has none (REP-145)


def _imu_readings(data: bytes) -> _ImuReading:
    """An Imu's stamp, frame, acceleration and rates, by the hand-written decoder."""
    stamp, frame, values = decode_stamped_doubles(data, IMU_DOUBLES)
    return _ImuReading(stamp, frame, *imu_readings_of(values))


def _tip_pose(data: bytes) -> StampedDoubles:
    """A PoseStamped's stamp, frame and (position, orientation), by the hand-written decoder."""
    return decode_stamped_doubles(data, POSE_DOUBLES)


#: s, the windows in which the shaken axis is told
AXIS_WINDOW = 1.0
#: the share of a window's variance a sine must hold (within two FFT bins of its peak) to count as excitation
MIN_CONCENTRATION = 0.5


def _concentration(window: np.ndarray) -> np.ndarray:
    """(channels,) the share of each column's variance within two bins of its spectral peak (Hann window): near 1 for
    a steady sine, a few per cent for noise."""
    x = (window - window.mean(axis=0)) * np.hanning(window.shape[0])[:, None]
    power = np.abs(np.fft.rfft(x, axis=0)) ** 2
    power[0] = 0.0
    peak = np.argmax(power, axis=0)
    near = np.abs(np.arange(power.shape[0])[:, None] - peak[None, :]) <= 2
    total = power.sum(axis=0)
    return np.where(total > 0.0, (power * near).sum(axis=0) / np.where(total > 0.0, total, 1.0), 0.0)


def _axis_stretches(t: np.ndarray, imu: np.ndarray, cfg: CampaignConfig) -> list[tuple[int, int, int]]:
    """[(start, stop, axis)]: sample ranges of one shaken axis (index into BASE_AXES) in a still segment.

    In each window of ``AXIS_WINDOW`` s a channel is excited when a sine holds most of its variance
    (``MIN_CONCENTRATION``) at an amplitude above ``min_rate`` (rates) or ``min_accel`` (accelerations). The axis is a
    rotation when a rate is excited (a translation does not turn the base; a rotation does tilt gravity onto the
    accelerometer), else the excited accelerometer axis that moves most; consecutive windows of one axis form a
    stretch."""
    dt = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    n = max(int(round(AXIS_WINDOW / dt)), 8)
    floor = np.array([cfg.min_accel] * 3 + [cfg.min_rate] * 3)
    labels = []
    for start in range(0, t.size, n):
        window = imu[start:start + n]
        if window.shape[0] < 8:
            labels.append(-1)
            continue
        amplitude = np.sqrt(2.0) * window.std(axis=0)
        excited = (amplitude > floor) & (_concentration(window) > MIN_CONCENTRATION)
        if excited[3:].any():
            labels.append(3 + int(np.argmax(np.where(excited[3:], amplitude[3:], -1.0))))
        elif excited[:3].any():
            labels.append(int(np.argmax(np.where(excited[:3], amplitude[:3], -1.0))))
        else:
            labels.append(-1)
    stretches = []
    for k, label in enumerate(labels):
        if label < 0:
            continue
        if stretches and stretches[-1][2] == label and stretches[-1][1] == k * n:
            stretches[-1][1] = min((k + 1) * n, t.size)
        else:
            stretches.append([k * n, min((k + 1) * n, t.size), label])
    return [tuple(x) for x in stretches]


def extract_tests(bag_path: str | Path, spec: SpatialModelSpec, cfg: CampaignConfig | None = None
                  ) -> tuple[list[TestRecord], list[str]]:
    """Candidate tests of a campaign bag, each accepted or rejected with the reason; plus notes."""
    cfg = cfg or CampaignConfig()
    rec, errors = _read(bag_path, spec, cfg)
    jt, it = rec.joint_t, rec.imu_t
    shortest = cfg.settle + (cfg.min_duration if cfg.min_duration is not None else 0.5)
    segments, notes = still_segments(jt, rec.joints, max_speed=cfg.max_joint_speed, min_duration=shortest)
    notes = errors + notes
    if not segments:
        notes.append("no still segments: the joints never stayed still long enough "
                     f"({shortest:g} s below {cfg.max_joint_speed:g} rad/s; --settle, --min-duration, "
                     "--max-joint-speed)")
    records = []
    origin = float(jt[0])
    for seg in segments:
        s0, s1 = jt[seg.start], jt[seg.stop - 1]
        in_seg = (it >= s0) & (it <= s1)
        if in_seg.sum() < 20:
            record = TestRecord(len(records), float(s0 - origin), float(s1 - origin), seg.positions.tolist())
            record.reason = "too few IMU samples in the still segment (dropped samples?)"
            records.append(record)
            continue
        ti_seg, imu_seg = it[in_seg], rec.imu[in_seg]
        stretches = _axis_stretches(ti_seg, imu_seg, cfg)
        found = []
        for a0, a1, axis in stretches:
            threshold = cfg.min_rate if axis >= 3 else cfg.min_accel
            found += [(a0 + r0, a0 + r1, omega, axis)
                      for r0, r1, omega in excitation_runs(ti_seg[a0:a1], imu_seg[a0:a1, axis], min_amplitude=threshold)]
        if not found:
            record = TestRecord(len(records), float(s0 - origin), float(s1 - origin), seg.positions.tolist())
            record.reason = (f"no excitation (no steady base acceleration above {cfg.min_accel:g} m/s^2, nor rate above "
                             f"{cfg.min_rate:g} rad/s)")
            records.append(record)
            continue
        for r0, r1, omega, axis in found:
            t0, t1 = ti_seg[r0] + cfg.settle, ti_seg[r1 - 1]
            shown = t0 if t1 >= t0 else ti_seg[r0]  # a run shorter than the settling time: where it starts
            record = TestRecord(len(records), float(shown - origin), float(t1 - origin), seg.positions.tolist())
            records.append(record)
            if cfg.min_duration is not None:
                needed, why = cfg.min_duration, "--min-duration"
            else:
                needed = cfg.min_cycles * 2.0 * math.pi / omega
                why = f"--min-cycles {cfg.min_cycles:g} at {omega / (2 * math.pi):.2f} Hz; or --min-duration"
            if t1 - t0 < needed:
                record.reason = (f"steady excitation lasts {t1 - t0 + cfg.settle:.1f} s; needs "
                                 f"{cfg.settle + needed:.1f} s: --settle {cfg.settle:g} s + {needed:.1f} s ({why})")
                continue
            _evaluate(record, spec, cfg, rec, _Candidate(seg.positions, t0, t1, axis))
    return records, notes


class _Candidate(NamedTuple):
    """A candidate test: the pose (rad), the fit window [t0, t1] (s), the shaken axis (index into BASE_AXES)."""

    theta: np.ndarray
    t0: float
    t1: float
    axis: int


def _evaluate(record: TestRecord, spec: SpatialModelSpec, cfg: CampaignConfig, rec: _Recording,
              candidate: _Candidate) -> None:
    """Fill one candidate from its window; accept it or say why not."""
    theta, t0, t1, axis = candidate
    signal = rec.imu[:, axis]
    in_imu = (rec.imu_t >= t0) & (rec.imu_t <= t1)
    in_tip = (rec.tip_t >= t0) & (rec.tip_t <= t1)
    if in_imu.sum() < 20 or in_tip.sum() < 20:
        record.reason = "too few IMU or tip samples in the test (dropped samples?)"
        return
    expected = {cfg.tip_frame} if cfg.tip_frame else rec.imu_frames
    if rec.tip_frames and rec.tip_frames != expected:
        record.reason = (f"tip data in frame {sorted(rec.tip_frames)}, expected {sorted(expected)} "
                         f"({'--tip-frame' if cfg.tip_frame else 'the IMU frame; --tip-frame'})")
        return
    ti = rec.imu_t[in_imu]
    omega = estimate_frequency(ti, signal[in_imu])
    base = sine_fit(ti - t0, signal[in_imu], omega)
    amplitude = base.amplitude * (1j * omega if axis >= 3 else 1.0)  # an angular rate's derivative
    record.omega, record.axis, record.base_amplitude = omega, BASE_AXES[axis], amplitude
    record.r2["base"] = base.r2
    if base.r2 < cfg.min_r2:
        record.reason = f"excitation not a steady sinusoid (a sine explains {100 * base.r2:.1f} % of it)"
        return
    model = build_spatial_model(spec, theta)
    wn = natural_frequencies(model.mass, model.stiffness)
    closest = float(wn[np.argmin(np.abs(omega / wn - 1.0))])
    if abs(omega / closest - 1.0) < cfg.resonance_margin:
        record.reason = (f"ill-conditioned: {omega / (2 * math.pi):.3f} Hz is within "
                         f"{100 * cfg.resonance_margin:g} % of a nominal resonance ({closest / (2 * math.pi):.3f} Hz)")
        return
    tt, tip = rec.tip_t[in_tip] - t0, rec.tip[in_tip]
    rotations = Rotation.from_quat(tip[:, 3:])
    # small rotations about the test's mean orientation, in the root frame (as the model's Jacobian gives them)
    turned = (rotations * rotations.mean().inv()).as_rotvec()
    record.window = _TipWindow(tt, np.concatenate([tip[:, :3], turned], axis=1))
    _fit_tip(record, spec)
    record.transient_bias = transient_bias(spec, theta, omega, BASE_AXES[axis], cfg.settle, t1 - t0)
    record.required_dwell = required_dwell(spec, theta, omega, BASE_AXES[axis], CampaignConfig.settle,
                                           min_cycles=CampaignConfig.min_cycles)
    record.accepted = True


def _fit_tip(record: TestRecord, spec: SpatialModelSpec, modes: np.ndarray | None = None) -> None:
    """The record's tip amplitudes and their noise from its window; ``modes``: free-response eigenvalues fitted beside
    (:func:`~mobman_ros.core.identification.harmonic.sine_fit`)."""
    window = record.window
    measured = PLANE_COMPONENTS if spec.plane else range(6)
    fits = {c: sine_fit(window.t, window.signals[:, c], record.omega, modes) for c in measured}
    record.tip_amplitude = [fits[c].amplitude if c in fits else complex(math.nan, math.nan) for c in range(6)]
    record.noise = [max(fits[c].amplitude_std, 1e-15) if c in fits else math.nan for c in range(6)]
    record.r2.update({f"tip_{TIP_COMPONENTS[c]}": fit.r2 for c, fit in fits.items()})
    record.free_response_fitted = modes is not None


def refit_free_response(records: list[TestRecord], spec: SpatialModelSpec, settle: float) -> None:
    """Fit every accepted record's tip amplitudes again beside the free response of ``spec``'s modes at its pose (an
    identified model's: its modes are the robot's, so the free response a shaker's abrupt start leaves is data)."""
    for record in records:
        if record.accepted:
            _fit_tip(record, spec, free_modes(spec, record.theta, settle))


def harmonic_tests(records: list[TestRecord]) -> list[HarmonicTest]:
    """The accepted records as inputs of :func:`identify`."""
    return [HarmonicTest(np.array(r.theta), r.omega, r.axis, r.base_amplitude, np.array(r.tip_amplitude),
                         np.array(r.noise)) for r in records if r.accepted]


def report(spec: SpatialModelSpec, result: IdentificationResult | None, records: list[TestRecord],
           notes: list[str]) -> dict:
    """The JSON report (keys as the README documents)."""
    out: dict = {"model": spec.name or spec.model, "tests": [r.to_json() for r in records], "notes": notes}
    if result is None:
        return out
    ident = result.identifiability
    out.update({
        "parameters": {name: {"nominal": float(result.nominal[i]), "estimate": float(result.estimate[i]),
                              "std_error": None if math.isnan(result.std_error[i]) else float(result.std_error[i]),
                              "identified": bool(result.identified[i])}
                       for i, name in enumerate(result.names)},
        "singular_values": ident.singular_values.tolist(),
        "kappa": [None if not math.isfinite(k) else float(k) for k in ident.kappa],
        "rank": ident.rank, "Id": ident.Id,
        "residual_rms_before": result.residual_rms_before, "residual_rms_after": result.residual_rms_after,
        "iterations": result.iterations, "converged": result.converged,
        "not_identified": {name: f"{result.reasons.get(name, 'not determined')} (kept at its nominal value)"
                           for i, name in enumerate(result.names) if not result.identified[i]},
    })
    return out


def parse_known(text: str) -> tuple[list[str], dict[str, float]]:
    """``name`` or ``name=value`` items, comma-separated: (all names, the given values).

    Raises
    ------
    ValueError
        On an item whose value is not a number.
    """
    names, values = [], {}
    for item in filter(None, (p.strip() for p in text.split(","))):
        name, sep, value = item.partition("=")
        names.append(name)
        if sep:
            try:
                values[name] = float(value)
            except ValueError as err:
                raise ValueError(f"known: {item!r} is not name=number") from err
    return names, values


#: the kinds fitted by default (a planar model's link masses are left out: base excitation fixes only ratios)
DEFAULT_KINDS = ("stiffness", "damping", "first_moment", "joint_inertia")


@dataclass
class CampaignRun:
    """Everything one identification run produced."""

    spec: SpatialModelSpec  # the nominal model with the known values applied
    records: list[TestRecord]
    notes: list[str]
    names: list[str]
    result: IdentificationResult | None = None
    error: str = ""


def run(bag_path: str | Path, spec: SpatialModelSpec, *, params: list[str] | None = None, known: str = "",
        cfg: CampaignConfig | None = None, max_iterations: int = 30, payload: bool = False) -> CampaignRun:
    """Extract the tests and identify; never raises on bad data (``error`` says what went wrong).

    ``params``: the parameters to fit (default: ``DEFAULT_KINDS`` of every joint); ``payload``: also the payload's
    mass and centroid.

    Raises
    ------
    BagError
        If the bag cannot be read or lacks a topic.
    ValueError
        On a malformed ``known``.
    """
    from .core.errors import CoreError
    from .core.identification.parameters import PAYLOAD, expand_names, parameter_names, with_parameters

    known_names, known_values = parse_known(known)
    if "payload.com" in known_values:
        raise ValueError("known: payload.com takes no value; give payload.com_x, _y, _z")
    if known_values:
        spec = with_parameters(spec, list(known_values), list(known_values.values()))
    records, notes = extract_tests(bag_path, spec, cfg)
    tests = harmonic_tests(records)
    names = expand_names(list(params or parameter_names(spec, DEFAULT_KINDS)) + (list(PAYLOAD) if payload else []))
    known_names = expand_names(known_names)
    names = [n for n in dict.fromkeys(names) if n not in known_names]
    out = CampaignRun(spec, records, notes, names)
    cfg = cfg or CampaignConfig()
    try:
        out.result = identify(spec, tests, names, max_iterations=max_iterations,
                              max_relative_error=cfg.max_relative_error)
        for _ in range(cfg.free_response_passes if tests else 0):
            if not out.result.converged:
                break
            refit_free_response(records, out.result.corrected(spec), cfg.settle)
            previous = out.result
            out.result = identify(spec, harmonic_tests(records), names, max_iterations=max_iterations,
                                  max_relative_error=cfg.max_relative_error)
            moved = np.abs(out.result.estimate - previous.estimate) / np.where(out.result.identified,
                                                                             out.result.std_error, np.inf)
            if np.nanmax(moved, initial=0.0) < 0.05:  # the modes no longer change what the fit says
                break
    except CoreError as err:
        out.error = str(err)
    return out
