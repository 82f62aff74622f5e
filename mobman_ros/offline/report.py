"""The accounting of a processed bag: every message read is used, rejected (why), passed through or not consumed."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field


@dataclass
class ProcessReport:
    """Accounting of a processed bag.

    ``read[topic]`` = ``used + sum(rejected) + passed + not_consumed`` for every topic; ``ignored`` says why some of
    the not consumed input messages were (joint states of no model joint).
    """

    read: Counter = field(default_factory=Counter)
    used: Counter = field(default_factory=Counter)
    rejected: dict[str, Counter] = field(default_factory=dict)
    passed: Counter = field(default_factory=Counter)
    not_consumed: Counter = field(default_factory=Counter)
    ignored: dict[str, Counter] = field(default_factory=dict)
    written: Counter = field(default_factory=Counter)
    errors: list[str] = field(default_factory=list)
    bag_seconds: float = 0.0

    def reject(self, topic: str, reason: str) -> None:
        self.rejected.setdefault(topic, Counter())[reason] += 1

    def ignore(self, topic: str, reason: str) -> None:
        """An input message that was for no part of the model: not consumed, and why."""
        self.not_consumed[topic] += 1
        self.ignored.setdefault(topic, Counter())[reason] += 1

    def balanced(self) -> bool:
        """True when every read message is accounted for."""
        return all(self.read[t] == self.used[t] + sum(self.rejected.get(t, Counter()).values())
                   + self.passed[t] + self.not_consumed[t] for t in self.read)

    def lines(self) -> list[str]:
        """Human-readable table."""
        out = [f"{'topic':<34} {'read':>7} {'used':>7} {'rejected':>9} {'passed':>7} {'ignored':>8}"]
        for topic in sorted(self.read):
            rej = sum(self.rejected.get(topic, Counter()).values())
            out.append(f"{topic:<34} {self.read[topic]:7d} {self.used[topic]:7d} {rej:9d} "
                       f"{self.passed[topic]:7d} {self.not_consumed[topic]:8d}")
            for reason, count in sorted(self.rejected.get(topic, Counter()).items()):
                out.append(f"    rejected {count}: {reason}")
            for reason, count in sorted(self.ignored.get(topic, Counter()).items()):
                out.append(f"    ignored {count}: {reason}")
        out.append("written:")
        for topic in sorted(self.written):
            out.append(f"  {topic:<32} {self.written[topic]:7d}")
        for err in self.errors:
            out.append(f"error: {err}")
        return out
