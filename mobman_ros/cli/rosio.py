"""rclpy plumbing shared by mobman-replay, mobman-record and the demo."""

from __future__ import annotations

import importlib
from typing import Any

from ..bag.qos import offered_qos_yaml, parse_offered_qos


def message_class(msgtype: str) -> Any:
    """The rclpy class of ``pkg/msg/Type``.

    Raises
    ------
    ImportError
        If the message package is not installed.
    """
    package, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


def qos_from_offered(text: str):
    """An rclpy QoSProfile from an offered_qos_profiles string."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    q = parse_offered_qos(text)
    return QoSProfile(
        depth=int(q["depth"]), history=HistoryPolicy.KEEP_LAST,
        reliability=ReliabilityPolicy.RELIABLE if q["reliability"] == "reliable" else ReliabilityPolicy.BEST_EFFORT,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if q["durability"] == "transient_local"
                    else DurabilityPolicy.VOLATILE))


def subscription_qos(publisher_infos: list) -> tuple[Any, str]:
    """QoS that matches every publisher of a topic, and the offered_qos_profiles text to record."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    reliable = bool(publisher_infos) and all(
        i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in publisher_infos)
    latched = bool(publisher_infos) and all(
        i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in publisher_infos)
    qos = QoSProfile(depth=100, history=HistoryPolicy.KEEP_LAST,
                     reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
    text = "".join(offered_qos_yaml(
        reliability="reliable" if i.qos_profile.reliability == ReliabilityPolicy.RELIABLE else "best_effort",
        durability="transient_local" if i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL else "volatile",
        depth=max(int(i.qos_profile.depth), 1)) for i in publisher_infos)
    return qos, text
