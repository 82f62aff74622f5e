"""What the tip-variance outputs say and when: shared by the node and mobman-process.

:class:`OutputStage` turns estimates and the passage of (input) time into
``(topic, type, message)`` tuples, the message a CDR payload (pose,
velocity and principal for every estimate, markers at most
``marker_rate`` per second) or a mapping (diagnostics every
``diagnostics_period`` seconds).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from . import messages
from .estimator.online import Counters, Estimate

#: (topic, message type, CDR payload or mapping of the message)
Output = tuple[str, str, "bytes | dict"]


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

    frame_id: str = "base_footprint"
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
        self._stamps: dict[str, deque[float]] = {}
        self.last_regime = "waiting for input"
        self.last_cost = 0.0
        self._topics = {name: self.topic(name) for name in ("pose", "velocity", "principal", "markers")}

    def topic(self, name: str) -> str:
        """Full topic of output ``name`` (pose, velocity, principal, markers)."""
        return f"{self.config.prefix}/{name}"

    def note_input(self, source: str, stamp: float) -> None:
        """Record an input's stamp for the rate estimate (last second)."""
        window = self._stamps.get(source)
        if window is None:
            window = self._stamps[source] = deque()
        window.append(stamp)
        while window and window[0] < stamp - 1.0:
            window.popleft()

    def rates(self) -> dict[str, float]:
        """Input rates over the last second, Hz."""
        out = {}
        for source, window in self._stamps.items():
            span = window[-1] - window[0] if len(window) > 1 else 0.0
            out[source] = (len(window) - 1) / span if span > 0 else 0.0
        return out

    def note_estimate(self, est: Estimate) -> None:
        """Keep what the diagnostics report of the latest estimate (done by :meth:`on_estimate` too)."""
        self.last_regime = est.regime
        self.last_cost = est.update_seconds

    def on_estimate(self, est: Estimate) -> list[Output]:
        """Outputs for one estimate."""
        c = self.config
        self.note_estimate(est)
        stamp = messages.stamp_parts(est.stamp)  # one stamp and one list of the moments for the three
        flat = est.moments.flat.tolist()
        out: list[Output] = [
            (self._topics["pose"], messages.TYPES["pose"], messages.pose_payload(est, c.frame_id, stamp, flat)),
            (self._topics["velocity"], messages.TYPES["velocity"],
             messages.velocity_payload(est, c.frame_id, stamp, flat)),
            (self._topics["principal"], messages.TYPES["principal"],
             messages.principal_payload(est, c.frame_id, stamp, flat)),
        ]
        due = (self._last_marker is None or c.marker_rate <= 0
               or est.stamp - self._last_marker >= 1.0 / c.marker_rate - 1e-9)
        if due:
            self._last_marker = est.stamp
            out.append((self._topics["markers"], messages.TYPES["markers"],
                        messages.markers_payload(est, c.frame_id, c.sigma_scale, c.marker_exaggeration)))
        return out

    def on_time(self, now: float, counters: Counters, stale: str = "") -> list[Output]:
        """Diagnostics when due at time ``now`` (s)."""
        c = self.config
        if self._last_diag is not None and now - self._last_diag < c.diagnostics_period - 1e-9:
            return []
        self._last_diag = now
        msg = messages.diagnostics_message(now, counters, name=c.name, hardware_id=c.hardware_id,
                                           regime=self.last_regime, rates=self.rates(),
                                           update_seconds=self.last_cost, stale=stale)
        return [("/diagnostics", messages.TYPES["diagnostics"], msg)]
