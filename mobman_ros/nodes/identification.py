"""identification: fit parameter deviations from a campaign bag on request.

Service ``~/run`` (std_srvs/srv/Trigger) identifies from the bag in
parameter ``bag_path``; the JSON report goes to ``~/report``
(std_msgs/msg/String, transient-local: a late subscriber still gets the last
one), the corrected model to ``output_file``, and, when
``tip_variance_node`` names a running tip_variance node, that node's
``model_file`` is set to it. Only the work is here; everything is computed by
:mod:`mobman_ros.identification`, as ``mobman-identify`` does.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue, ParameterDescriptor
from rcl_interfaces.srv import SetParameters
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from std_srvs.srv import Trigger

from ..bag.errors import BagError
from ..core.errors import CoreError
from ..core.model.robot import corrected_model_data, write_model_data
from ..identification import report
from ..identification import run as run_campaign
from . import ParameterError, run_node
from .tip_variance import _load_model_parameter

PARAMETERS = {
    "model_file": ("", "nominal model of a shaken base (non-wheeled; planar links or a URDF chain): a path or a "
                       "bundled config name"),
    "bag_path": ("", "campaign bag to identify from (.mcap, .db3 or rosbag2 directory)"),
    "known": ("", "parameters known absolutely, name or name=value, comma-separated (e.g. j1.stiffness=4656)"),
    "params": ("", "parameters to fit, comma-separated; empty: every flexible joint's stiffness and damping (if "
                   "excited), and a planar model's link first moments and joint inertias"),
    "fit_payload": (False, "also fit the payload (a point mass at the tip): payload.mass and payload.com"),
    "output_file": ("", "where to write the corrected model (YAML); empty: next to the bag"),
    "tip_variance_node": ("", "a running tip_variance node to hand the corrected model to (e.g. /tip_variance)"),
    "run_on_start": (False, "identify once at start-up"),
}


class IdentificationNode(Node):
    def __init__(self) -> None:
        super().__init__("identification")
        for name, (default, description) in PARAMETERS.items():
            self.declare_parameter(name, default, ParameterDescriptor(description=description))
        source = _load_model_parameter(self.get_parameter("model_file").value)
        if source.waiting:
            raise ParameterError("model_file: identification needs a model file that names its URDF (urdf:), not one "
                                 "that waits for robot_description")
        if source.spec.wheeled:
            raise ParameterError("model_file: identification takes the model of a non-wheeled, shaken base (model: "
                                 f"nonwheeled), got a {source.spec.model}")
        self.source = source
        self.spec = source.spec
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.report_pub = self.create_publisher(String, "~/report", latched)
        self._group = ReentrantCallbackGroup()  # the service waits while the client's answer arrives
        self.create_service(Trigger, "~/run", self._on_run, callback_group=self._group)
        if self.get_parameter("run_on_start").value:
            self.create_timer(0.5, self._run_once, callback_group=self._group)
        self._ran_once = False

    def _run_once(self) -> None:
        if not self._ran_once:
            self._ran_once = True
            ok, message = self.identify()
            (self.get_logger().info if ok else self.get_logger().error)(message)

    def _on_run(self, request, response):
        response.success, response.message = self.identify()
        return response

    def identify(self) -> tuple[bool, str]:
        """Run once; returns (success, message). Never raises on bad input."""
        bag = self.get_parameter("bag_path").value
        if not bag:
            return False, "bag_path is empty"
        params = [p for p in self.get_parameter("params").value.split(",") if p] or None
        try:
            outcome = run_campaign(bag, self.spec, params=params, known=self.get_parameter("known").value,
                                   payload=self.get_parameter("fit_payload").value)
        except (BagError, CoreError, ValueError, OSError) as err:
            self._publish({"success": False, "error": str(err)})
            return False, f"identification failed: {err}"
        spec, records, notes, result = outcome.spec, outcome.records, outcome.notes, outcome.result
        if result is None:
            self._publish({**report(spec, None, records, notes), "success": False, "error": outcome.error})
            return False, f"identification failed: {outcome.error}"
        rep = report(spec, result, records, notes)
        rep["success"] = bool(result.converged)
        if not result.converged:
            self._publish(rep)
            return False, "the fit did not converge; no corrected model written"
        out = Path(self.get_parameter("output_file").value or Path(bag).with_suffix(".corrected.yaml"))
        write_model_data(out, corrected_model_data(self.source.data, result.corrected(spec), self.source.base_dir,
                                                   out.parent), f"corrected by the identification node from {bag}")
        rep["corrected_model"] = str(out)
        message = f"rank {result.identifiability.rank}, {sum(r.accepted for r in records)} tests; wrote {out}"
        target = self.get_parameter("tip_variance_node").value
        if target:
            handed, why = self._hand_over(target, str(out))
            rep["handed_to"] = {"node": target, "accepted": handed, "reason": why}
            message += f"; {target}: {'model replaced' if handed else 'refused: ' + why}"
        self._publish(rep)
        return True, message

    def _publish(self, rep: dict) -> None:
        self.report_pub.publish(String(data=json.dumps(rep)))

    def _hand_over(self, node: str, path: str) -> tuple[bool, str]:
        client = self.create_client(SetParameters, f"{node.rstrip('/')}/set_parameters", callback_group=self._group)
        try:
            if not client.wait_for_service(timeout_sec=5.0):
                return False, "its parameter service did not answer"
            value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=path)
            future = client.call_async(SetParameters.Request(parameters=[Parameter(name="model_file", value=value)]))
            # the answer is handled by the executor's other thread (reentrant group)
            deadline = time.monotonic() + 30.0  # a node on its first run may still be compiling
            while not future.done() and time.monotonic() < deadline:
                time.sleep(0.01)
            if not future.done():
                return False, "no answer to set_parameters"
            result = future.result().results[0]
            return bool(result.successful), result.reason
        finally:
            self.destroy_client(client)


def main(args: list[str] | None = None) -> int:
    """Entry point of the ``identification`` executable."""
    return run_node(IdentificationNode, "identification", args, threads=2, parameters=PARAMETERS,
                    summary="Fits joint stiffness and damping from a shaker campaign bag (the ~/run service, or "
                            "run_on_start), publishes the report on ~/report and can hand the corrected model to "
                            "a running tip_variance node; docs/identification.md has the rest.")


if __name__ == "__main__":
    sys.exit(main())
