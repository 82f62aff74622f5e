"""offered_qos_profiles channel metadata, in the string form of ROS 2 Jazzy."""

from __future__ import annotations

_INFINITE = "    sec: 9223372036\n    nsec: 854775807"


def offered_qos_yaml(reliability: str = "reliable", durability: str = "volatile",
                     depth: int = 10, history: str = "keep_last") -> str:
    """One-profile YAML list as rosbag2 records it for a publisher."""
    return (f"- history: {history}\n  depth: {depth}\n  reliability: {reliability}\n"
            f"  durability: {durability}\n  deadline:\n{_INFINITE}\n  lifespan:\n{_INFINITE}\n"
            f"  liveliness: automatic\n  liveliness_lease_duration:\n{_INFINITE}\n"
            f"  avoid_ros_namespace_conventions: false\n")


#: Named profiles used by the project's topics.
PROFILES = {
    "reliable": offered_qos_yaml(),
    "sensor": offered_qos_yaml(reliability="best_effort", depth=5),
    "latched": offered_qos_yaml(durability="transient_local", depth=1),
}
