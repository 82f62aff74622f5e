"""The model a bag is processed with: its model file's, the URDF from the bag when the file takes it from the
robot (``robot_description``), as the node takes it."""

from __future__ import annotations

from pathlib import Path

from ..bag.errors import BagError
from ..bag.reader import BagReader, decode_messages
from ..core.model.robot import SpatialModelSpec, read_model_source
from ..resources import model_file


def model_for_bag(path: str | Path, bag: str | Path, description_topic: str = "/robot_description") -> SpatialModelSpec:
    """The chain model of the model file ``path`` (a path or a bundled model's name) for ``bag``.

    A model file without ``urdf`` takes the robot's URDF from the robot, as the node does: here from the bag's
    first ``std_msgs/msg/String`` on ``description_topic`` (robot_state_publisher's, latched, so a recording
    holds it).

    Raises
    ------
    ModelSpecError
        For a bad model file or URDF, naming the key.
    BagError
        If the model needs the robot's URDF and the bag has none on ``description_topic``.
    """
    path = model_file(path)
    source = read_model_source(path)
    if not source.waiting:
        return source.spec
    with BagReader(bag) as reader:
        topics = reader.topics()
        if description_topic not in topics:
            raise BagError(f"{bag}: the model file {path} has no urdf (it takes the robot's, robot_description) "
                           f"and the bag no {description_topic} (topics: {', '.join(sorted(topics))}); record it, "
                           f"or give the model file a urdf")
        for _, msg in decode_messages(reader.messages([description_topic])):
            return source.with_urdf(msg.data)
    raise BagError(f"{bag}: {description_topic} holds no message")
