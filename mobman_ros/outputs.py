"""What the tip-variance outputs say and when: shared by the node and mobman-process.

:class:`OutputStage` turns estimates and the passage of (input) time into
``(topic, type, message)`` tuples, the message a CDR payload (pose,
velocity and principal for every estimate, markers at most
``marker_rate`` per second) or a mapping (diagnostics every
``diagnostics_period`` seconds).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from . import messages
from .estimator.core import Estimate
from .estimator.online import Counters

#: (topic, message type, CDR payload or mapping of the message)
Output = tuple[str, str, "bytes | dict"]


def default_frame(wheeled: bool) -> str:
    """The output frame when none is given (REP-105): the vehicle's footprint, or the shaken base itself."""
    return "base_footprint" if wheeled else "base_link"


@dataclass(frozen=True)
class OutputConfig:
    """Settings of the outputs.

    Attributes
    ----------
    frame_id : frame of the pose, markers (REP-103 base frame).
    sigma_scale : k of the k-sigma ellipse marker.
    marker_rate : Hz, at most; 0 = with every estimate.
    marker_exaggeration : scale of the ellipse and arrow (mm on an arm of m).
    diagnostics_period : s between diagnostics.
    prefix : topic prefix of the estimates.
    """

    frame_id: str = default_frame(True)
    sigma_scale: float = 3.0
    marker_rate: float = 10.0
    marker_exaggeration: float = 10.0
    diagnostics_period: float = 1.0
    prefix: str = "/tip_variance"
    name: str = "tip_variance"
    hardware_id: str = ""


class OutputStage:
    """Decides which output messages an estimate, or a tick of time, produces."""

    def __init__(self, config: OutputConfig) -> None:
        self.config = config
        self._last_marker: float | None = None
        self._last_diag: float | None = None
        self._last_totals: messages.ReportWindow | None = None  # the counts at the last diagnostics
        self._stamps: dict[str, list[float]] = {}  # source -> stamps of about the last second, oldest first
        self.last_regime = "waiting for input"
        self.last_cost = 0.0
        self._topics = {name: self.topic(name) for name in ("pose", "velocity", "principal", "markers")}
        self.marker_note = ""  # a second line of the marker label (the node's speed limit and settled gate)

    def topic(self, name: str) -> str:
        """Full topic of output ``name`` (pose, velocity, principal, markers)."""
        return f"{self.config.prefix}/{name}"

    def note_input(self, source: str, stamp: float) -> None:
        """Record an input's stamp for the rate estimate (last second).

        (Runs on every input: the window is trimmed when the rates are read,
        or when it grows long, not on every stamp.)
        """
        window = self._stamps.get(source)
        if window is None:
            window = self._stamps[source] = []
        window.append(stamp)
        if len(window) > _TRIM_AT:
            _trim(window)

    def rates(self) -> dict[str, float]:
        """Input rates over the last second before each source's latest stamp, Hz."""
        out = {}
        for source, window in self._stamps.items():
            _trim(window)
            span = window[-1] - window[0] if len(window) > 1 else 0.0
            out[source] = (len(window) - 1) / span if span > 0 else 0.0
        return out

    def note_estimate(self, est: Estimate) -> None:
        """Keep what the diagnostics report of the latest estimate (done by :meth:`on_estimate` too)."""
        self.last_regime = est.regime
        self.last_cost = est.update_seconds

    def on_estimate(self, est: Estimate) -> list[Output]:
        """Note an estimate (:meth:`note_estimate`) and return its outputs (:meth:`estimate_outputs`)."""
        self.note_estimate(est)
        return self.estimate_outputs(est)

    def estimate_outputs(self, est: Estimate) -> list[Output]:
        """Outputs for one estimate: pose, velocity, principal, and the markers when due (estimates in order)."""
        items = self.estimate_messages(est)
        if self.marker_due(est.stamp):
            items.append(self.markers_message(est))
        return items

    def estimate_messages(self, est: Estimate) -> list[Output]:
        """The pose, velocity and principal messages of an estimate."""
        topics, types = self._topics, messages.TYPES
        pose, velocity, principal = messages.estimate_payloads(est, self.config.frame_id)
        return [(topics["pose"], types["pose"], pose), (topics["velocity"], types["velocity"], velocity),
                (topics["principal"], types["principal"], principal)]

    def markers_message(self, est: Estimate) -> Output:
        """The marker array of an estimate (whether it is due: :meth:`marker_due`)."""
        c = self.config
        return (self._topics["markers"], messages.TYPES["markers"],
                messages.markers_payload(est, c.frame_id, c.sigma_scale, c.marker_exaggeration, self.marker_note))

    def marker_due(self, stamp: float) -> bool:
        """Markers at most ``marker_rate`` a second (0: with every estimate); notes the one sent."""
        rate = self.config.marker_rate
        period = 1.0 / rate - 1e-9 if rate > 0 else -math.inf
        if self._last_marker is None or stamp - self._last_marker >= period:
            self._last_marker = stamp
            return True
        return False

    def on_time(self, now: float, counters: Counters, stale: str = "",
                extra: dict[str, str] | None = None) -> list[Output]:
        """Diagnostics when due at time ``now`` (s); ``extra`` key-values are added."""
        c = self.config
        if self._last_diag is not None and now - self._last_diag < c.diagnostics_period - 1e-9:
            return []
        self._last_diag = now
        totals = messages.ReportWindow.totals(counters)
        window = totals if self._last_totals is None else totals.since(self._last_totals)
        self._last_totals = totals
        msg = messages.diagnostics_message(now, counters, name=c.name, hardware_id=c.hardware_id,
                                           regime=self.last_regime, rates=self.rates(),
                                           update_seconds=self.last_cost, stale=stale, extra=extra, window=window)
        return [("/diagnostics", messages.TYPES["diagnostics"], msg)]


_TRIM_AT = 4096  # stamps a rate window holds before it is trimmed between reads


def _trim(window: list[float]) -> None:
    """Drop the stamps from the oldest up to the first within a second of the latest (all of them after a NaN)."""
    if not window:
        return
    cutoff = window[-1] - 1.0
    start = 0
    for stamp in window:
        if stamp >= cutoff:
            break
        start += 1
    del window[:start]
