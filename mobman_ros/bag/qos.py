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


def parse_offered_qos(text: str) -> dict[str, object]:
    """Reliability, durability and depth of the first profile of an offered_qos_profiles string.

    Accepts the string policy names of Jazzy and the integers older
    distributions wrote (1 reliable / 2 best_effort; 1 transient_local / 2 volatile).
    Defaults (reliable, volatile, 10) fill what is missing or unparsable.
    """
    import yaml

    out: dict[str, object] = {"reliability": "reliable", "durability": "volatile", "depth": 10}
    try:
        profiles = yaml.safe_load(text) if text and text.strip() else None
    except yaml.YAMLError:
        return out
    if not isinstance(profiles, list) or not profiles or not isinstance(profiles[0], dict):
        return out
    first = profiles[0]
    rel = first.get("reliability")
    dur = first.get("durability")
    out["reliability"] = {1: "reliable", 2: "best_effort"}.get(rel, rel) if rel in (1, 2, "reliable", "best_effort") \
        else "reliable"
    out["durability"] = {1: "transient_local", 2: "volatile"}.get(dur, dur) \
        if dur in (1, 2, "transient_local", "volatile") else "volatile"
    depth = first.get("depth")
    if isinstance(depth, int) and depth > 0:
        out["depth"] = depth
    return out
