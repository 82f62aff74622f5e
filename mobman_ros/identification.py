"""Identification from a campaign bag: find the tests, extract amplitudes, fit.

The campaign bag holds ``/joint_states`` (the arm still in one pose per
test), ``/base_imu`` (sensor_msgs/Imu, base frame, gravity included) and
``/tip_pose`` (geometry_msgs/PoseStamped, base frame). Topic names are
configurable. Each still segment becomes a candidate test; a candidate is
accepted or rejected with the reason, and accepted ones feed
:func:`mobman_ros.core.identification.identify.identify`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .bag.errors import BagError
from .bag.reader import BagReader, Decoder
from .core.planar.builder import build_linear_model, modal_frequencies
from .core.identification.harmonic import estimate_frequency, excitation_runs, sine_fit, still_segments, transient_bias
from .core.identification.identify import HarmonicTest, IdentificationResult, identify
from .core.model.spec import ModelSpec
from .messages import stamp_seconds


@dataclass(frozen=True)
class CampaignConfig:
    """Topics and thresholds of test detection (all have defaults and command-line flags)."""

    joint_states_topic: str = "/joint_states"
    imu_topic: str = "/base_imu"
    tip_topic: str = "/tip_pose"
    tip_frame: str = "base_link"
    settle: float = 2.0  # s skipped at the start of each test
    min_duration: float | None = None  # s of a test after settling; None: min_cycles of its frequency
    min_cycles: float = 3.0  # cycles of the excitation a test needs after settling (when min_duration is None)
    max_joint_speed: float = 1e-3  # rad/s
    min_accel: float = 0.05  # m/s^2 amplitude of the excitation
    min_r2: float = 0.9  # fraction of the base acceleration a sine must explain
    resonance_margin: float = 0.03  # relative distance to a nominal natural frequency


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
    tip_amplitude: list[complex] = field(default_factory=list)
    noise: list[float] = field(default_factory=list)
    r2: dict[str, float] = field(default_factory=dict)
    transient_bias: float = math.nan  # bound on the amplitudes' bias by the free response (nominal model)

    def to_json(self) -> dict:
        def c(z: complex) -> dict:
            return {"re": z.real, "im": z.imag, "abs": abs(z), "phase_rad": math.atan2(z.imag, z.real)}

        out = {"index": self.index, "t_start": self.t_start, "t_end": self.t_end, "theta": self.theta,
               "accepted": self.accepted, "reason": self.reason}
        if self.accepted or not math.isnan(self.omega):
            out.update({"omega": self.omega, "frequency_hz": self.omega / (2 * math.pi), "axis": self.axis,
                        "base_amplitude": c(self.base_amplitude),
                        "tip_amplitude": [c(z) for z in self.tip_amplitude], "noise": self.noise, "r2": self.r2,
                        "transient_bias": self.transient_bias})
        return out


@dataclass
class _Series:
    t: list = field(default_factory=list)
    values: list = field(default_factory=list)
    frames: set = field(default_factory=set)


def _read(bag_path: str | Path, spec: ModelSpec, cfg: CampaignConfig):
    joints, imu, tip = _Series(), _Series(), _Series()
    index = None
    decode = Decoder()
    with BagReader(bag_path) as reader:
        for raw in reader:
            if raw.topic == cfg.joint_states_topic:
                msg = decode(raw)
                names = list(msg.name)
                try:
                    index = [names.index(link.name) for link in spec.links]
                except ValueError as err:
                    raise BagError(f"{cfg.joint_states_topic}: joint names {names} lack a model joint "
                                   f"({', '.join(spec.joint_names)})") from err
                pos = np.array(msg.position)[index]
                joints.t.append(stamp_seconds(msg.header.stamp))
                joints.values.append(spec.model_angles(pos))
            elif raw.topic == cfg.imu_topic:
                msg = decode(raw)
                imu.t.append(stamp_seconds(msg.header.stamp))
                a = msg.linear_acceleration
                imu.values.append([a.x, a.z])
                imu.frames.add(msg.header.frame_id)
            elif raw.topic == cfg.tip_topic:
                msg = decode(raw)
                tip.t.append(stamp_seconds(msg.header.stamp))
                p, q = msg.pose.position, msg.pose.orientation
                pitch = 2.0 * math.atan2(q.y, q.w)  # a rotation about y (the planar model)
                tip.values.append([p.x, p.z, -pitch])
                tip.frames.add(msg.header.frame_id)
        errors = list(reader.errors)
    for topic, series in ((cfg.joint_states_topic, joints), (cfg.imu_topic, imu), (cfg.tip_topic, tip)):
        if not series.t:
            raise BagError(f"{bag_path}: no messages on {topic}")
    return ((np.array(joints.t), np.array(joints.values)), (np.array(imu.t), np.array(imu.values), imu.frames),
            (np.array(tip.t), np.array(tip.values), tip.frames), errors)


def extract_tests(bag_path: str | Path, spec: ModelSpec, cfg: CampaignConfig | None = None
                  ) -> tuple[list[TestRecord], list[str]]:
    """Candidate tests of a campaign bag, each accepted or rejected with the reason; plus notes."""
    cfg = cfg or CampaignConfig()
    (jt, jv), (it, iv, iframes), (tt, tv, tframes), errors = _read(bag_path, spec, cfg)
    shortest = cfg.settle + (cfg.min_duration if cfg.min_duration is not None else 0.5)
    segments, notes = still_segments(jt, jv, max_speed=cfg.max_joint_speed, min_duration=shortest)
    del iframes  # the IMU frame is the base frame by contract; only the tip frame is checked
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
        ti_seg, acc_seg = it[in_seg], iv[in_seg]
        if ti_seg.size < 20:
            rec = TestRecord(len(records), float(s0 - origin), float(s1 - origin), seg.positions.tolist())
            rec.reason = "too few IMU samples in the still segment (dropped samples?)"
            records.append(rec)
            continue
        centred = acc_seg - acc_seg.mean(axis=0)
        axis_index = int(np.argmax(centred.std(axis=0)))
        runs = excitation_runs(ti_seg, acc_seg[:, axis_index], min_amplitude=cfg.min_accel)
        if not runs:
            rec = TestRecord(len(records), float(s0 - origin), float(s1 - origin), seg.positions.tolist())
            rec.reason = f"no excitation (no steady base acceleration above {cfg.min_accel:g} m/s^2)"
            records.append(rec)
            continue
        for r0, r1, omega in runs:
            t0, t1 = ti_seg[r0] + cfg.settle, ti_seg[r1 - 1]
            shown = t0 if t1 >= t0 else ti_seg[r0]  # a run shorter than the settling time: where it starts
            rec = TestRecord(len(records), float(shown - origin), float(t1 - origin), seg.positions.tolist())
            records.append(rec)
            if cfg.min_duration is not None:
                needed, why = cfg.min_duration, "--min-duration"
            else:
                needed = cfg.min_cycles * 2.0 * math.pi / omega
                why = f"--min-cycles {cfg.min_cycles:g} at {omega / (2 * math.pi):.2f} Hz; or --min-duration"
            if t1 - t0 < needed:
                rec.reason = (f"steady excitation lasts {t1 - t0 + cfg.settle:.1f} s; needs {cfg.settle + needed:.1f} "
                              f"s: --settle {cfg.settle:g} s + {needed:.1f} s ({why})")
                continue
            _evaluate(rec, spec, cfg, seg.positions, t0, t1, it, iv[:, axis_index], ("x", "z")[axis_index],
                      tt, tv, tframes)
    return records, notes


def _evaluate(rec, spec, cfg, theta, t0, t1, it, acc, axis, tt, tv, tframes) -> None:
    """Fill one candidate from the window [t0, t1]; accept it or say why not."""
    in_imu = (it >= t0) & (it <= t1)
    in_tip = (tt >= t0) & (tt <= t1)
    if in_imu.sum() < 20 or in_tip.sum() < 20:
        rec.reason = "too few IMU or tip samples in the test (dropped samples?)"
        return
    if tframes and tframes != {cfg.tip_frame}:
        rec.reason = f"tip data in frame {sorted(tframes)}, expected {cfg.tip_frame!r}"
        return
    ti = it[in_imu]
    omega = estimate_frequency(ti, acc[in_imu])
    base = sine_fit(ti - t0, acc[in_imu], omega)
    rec.omega, rec.axis, rec.base_amplitude = omega, axis, base.amplitude
    rec.r2["base"] = base.r2
    if base.r2 < cfg.min_r2:
        rec.reason = f"excitation not a steady sinusoid (a sine explains {100 * base.r2:.1f} % of it)"
        return
    wn = modal_frequencies(build_linear_model(spec, theta))[0]
    closest = float(wn[np.argmin(np.abs(omega / wn - 1.0))])
    if abs(omega / closest - 1.0) < cfg.resonance_margin:
        rec.reason = (f"ill-conditioned: {omega / (2 * math.pi):.3f} Hz is within "
                      f"{100 * cfg.resonance_margin:g} % of a nominal resonance ({closest / (2 * math.pi):.3f} Hz)")
        return
    fits = [sine_fit(tt[in_tip] - t0, tv[in_tip, c], omega) for c in range(3)]
    rec.tip_amplitude = [f.amplitude for f in fits]
    rec.noise = [max(f.amplitude_std, 1e-15) for f in fits]
    rec.r2.update({name: f.r2 for name, f in zip(("tip_x", "tip_z", "tip_rot"), fits)})
    rec.transient_bias = transient_bias(spec, theta, omega, axis, cfg.settle, t1 - t0)
    rec.accepted = True


def harmonic_tests(records: list[TestRecord]) -> list[HarmonicTest]:
    """The accepted records as inputs of :func:`identify`."""
    return [HarmonicTest(np.array(r.theta), r.omega, r.axis, r.base_amplitude, np.array(r.tip_amplitude),
                         np.array(r.noise)) for r in records if r.accepted]


def default_parameters(spec: ModelSpec, tests: list[HarmonicTest], names: list[str],
                       max_relative_error: float = 0.3) -> tuple[list[str], list[str]]:
    """Drop damping parameters the tests cannot see (far from resonance); return (kept, notes)."""
    from .core.identification.identify import predicted_relative_errors

    if not tests:
        return names, []
    damping = [n for n in names if n.endswith(".damping")]
    if not damping:
        return names, []
    errors = dict(zip(names, predicted_relative_errors(spec, tests, names)))
    dropped = [n for n in damping if not errors[n] <= max_relative_error]
    notes = [f"{n} not fitted: not excited enough to see it (predicted relative error "
             f"{100 * errors[n]:.0f} %; test closer to a resonance to identify it)" for n in dropped]
    return [n for n in names if n not in dropped], notes


def report(spec: ModelSpec, result: IdentificationResult | None, records: list[TestRecord],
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
        "not_identified": {name: "not separable from the identified parameters with these tests "
                                 "(kept at its nominal value)"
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


DEFAULT_KINDS = ("stiffness", "damping", "first_moment", "joint_inertia")


@dataclass
class CampaignRun:
    """Everything one identification run produced."""

    spec: ModelSpec  # the nominal model with the known values applied
    records: list[TestRecord]
    notes: list[str]
    names: list[str]
    result: IdentificationResult | None = None
    error: str = ""


def run(bag_path: str | Path, spec: ModelSpec, *, params: list[str] | None = None, known: str = "",
        cfg: CampaignConfig | None = None, max_iterations: int = 30) -> CampaignRun:
    """Extract the tests and identify; never raises on bad data (``error`` says what went wrong).

    Raises
    ------
    BagError
        If the bag cannot be read or lacks a topic.
    ValueError
        On a malformed ``known``.
    """
    from .core.errors import CoreError
    from .core.identification.identify import parameter_names, with_parameters

    known_names, known_values = parse_known(known)
    if known_values:
        spec = with_parameters(spec, list(known_values), list(known_values.values()))
    records, notes = extract_tests(bag_path, spec, cfg)
    tests = harmonic_tests(records)
    names = [n for n in (params or parameter_names(spec, DEFAULT_KINDS)) if n not in known_names]
    if not params:
        names, dropped = default_parameters(spec, tests, names)
        notes = notes + dropped
    out = CampaignRun(spec, records, notes, names)
    try:
        out.result = identify(spec, tests, names, max_iterations=max_iterations)
    except CoreError as err:
        out.error = str(err)
    return out
