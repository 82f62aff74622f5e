"""Offline processing of a recorded bag through the online estimator.

Deterministic and faster than real time: messages are fed in log-time order
to the same :class:`~mobman_ros.estimator.TipVarianceEstimator` and
:class:`~mobman_ros.outputs.OutputStage` the node uses, and the outputs are
written to a new MCAP. Every input message is accounted for: used, rejected
(with the reason), passed through, or not consumed.

* :mod:`.run`: :func:`process_bag` and the estimator's loop;
* :mod:`.inputs`: the bag's messages as input items, read here or by a forked process;
* :mod:`.outputs`: the outputs built and written, here or by a forked process;
* :mod:`.items`: what travels between them; :mod:`.report`: the accounting; :mod:`.fork`: the plumbing.
"""

from .report import ProcessReport
from .run import InputTopics, default_jobs, process_bag

__all__ = ["InputTopics", "ProcessReport", "default_jobs", "process_bag"]
