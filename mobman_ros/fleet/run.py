"""A fleet's bags through mobman-process's pipeline, one Ray task per bag, resumable; or one after another.

:func:`process_one` is the task: :func:`~mobman_ros.offline.process_bag`
on one bag (its output bag kept with ``outputs``, else written to a
temporary file and dropped), its estimates summarised by
:mod:`.rows`. A bag that fails is a row with its error. Each finished bag's
rows are saved under ``REPORT_DIR/bags/<key>.json`` (key: the bag's path,
size and modification time, its model's, and the settings), so a second run
over the same ``REPORT_DIR`` skips what is done, and only that. Ray is imported here only (the extra ``[fleet]``).
"""

from __future__ import annotations

import fnmatch
import glob
import hashlib
import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from .rows import Samples, bag_key, bag_rows, error_row

#: levels of the tip's sigma kept per bag for the fleet's histogram
HISTOGRAM_SAMPLES = 2000


def expand_bags(items: list[str]) -> list[Path]:
    """Files, directories (a rosbag2 directory, with metadata.yaml, is one bag; any other is searched for .mcap
    and .db3 files and rosbag2 directories) and globs, as a sorted list without repeats."""
    out: set[Path] = set()

    def add_dir(d: Path) -> None:
        if (d / "metadata.yaml").is_file():
            out.add(d.resolve())
            return
        for p in sorted(d.iterdir()):
            if p.is_dir():
                add_dir(p)
            elif p.suffix in (".mcap", ".db3"):
                out.add(p.resolve())

    for item in items:
        matches = [Path(m) for m in sorted(glob.glob(item))] or [Path(item)]
        for path in matches:
            if path.is_dir():
                add_dir(path)
            else:
                out.add(path.resolve())
    return sorted(out)


@dataclass(frozen=True)
class ModelChoice:
    """The model for each bag: one for all, or the first key of a map that matches the bag: a glob (matched
    against its path or name), or a robot's name (a folder on its path, or the file name's first part before
    an underscore: ``robots/r7/...`` or ``r7_2026-12-01.mcap``)."""

    default: str | None
    by_key: tuple[tuple[str, str], ...] = ()

    def for_bag(self, bag: Path) -> str | None:
        for key, model in self.by_key:
            if any(c in key for c in "*?["):
                if fnmatch.fnmatch(str(bag), key) or fnmatch.fnmatch(bag.name, key):
                    return model
            elif key in bag.parts[:-1] or bag.name.split("_")[0] == key or bag.stem == key:
                return model
        return self.default


@dataclass(frozen=True)
class BagSettings:
    """How every bag of a run is processed and counted: the tip_variance node's parameters
    (:mod:`mobman_ros.parameters`; those that differ from their defaults), read as by the node ``node`` in
    ``namespace`` (mobman-process --params-file, --node-name, --namespace), and the tolerance counted above."""

    tolerance: float = 0.005  # m: the major tip sigma (level) counted above
    parameters: tuple[tuple[str, object], ...] = ()  # (name, value), sorted; a list value as a tuple
    namespace: str = "/"
    node: str = "tip_variance"

    @classmethod
    def of(cls, parameters: dict, *, tolerance: float = 0.005, namespace: str = "/",
           node: str = "tip_variance") -> "BagSettings":
        """Settings with these parameters (any of :data:`~mobman_ros.parameters.PARAMETERS`; the model file aside,
        which is each bag's)."""
        from ..parameters import defaults

        base = defaults()
        changed = sorted((name, tuple(value) if isinstance(value, list) else value)
                         for name, value in parameters.items() if name != "model_file" and value != base[name])
        return cls(tolerance, tuple(changed), namespace, node)

    def values(self) -> dict:
        """Every parameter: the defaults and these."""
        from ..parameters import defaults

        return {**defaults(), **{name: list(value) if isinstance(value, tuple) else value
                                 for name, value in self.parameters}}


def process_one(bag: str, model_path: str, outputs: str | None, settings: BagSettings = BagSettings()) -> dict:
    """One bag: {"rows": [...], "sigmas": [...]} (never raises: a failure is an error row)."""
    from ..bag import BagError
    from ..core.errors import CoreError
    from ..offline import process_bag
    from ..offline.model import model_for_bag
    from ..parameters import (ParameterError, estimator_config, excitation_settings, input_topics, node_fqn,
                              output_config, resolve_topic)

    name = str(bag)
    p, node = settings.values(), node_fqn(settings.node, settings.namespace)
    try:
        spec = model_for_bag(model_path, bag, resolve_topic(p["robot_description_topic"], settings.namespace))
    except (CoreError, OSError) as err:
        return {"rows": [error_row(name, str(model_path), f"model {model_path}: {err}")], "sigmas": []}
    except BagError as err:
        return {"rows": [error_row(name, str(model_path), str(err))], "sigmas": []}
    samples = Samples.empty()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            target = Path(outputs) / f"{Path(bag).stem}_tip_variance.mcap" if outputs else Path(tmp) / "out.mcap"
            report = process_bag(bag, spec, target, estimator=estimator_config(p),
                                 outputs=output_config(p, spec.wheeled, prefix=node, name=node,
                                                       hardware_id=spec.name or spec.model),
                                 topics=input_topics(p, settings.namespace), jobs=1, observer=samples.add,
                                 excitation=excitation_settings(p), stamp_source=p["stamp_source"])
    except (BagError, CoreError, OSError, ParameterError) as err:
        return {"rows": [error_row(name, str(model_path), str(err))], "sigmas": []}
    except Exception as err:  # noqa: BLE001 - one bag's failure of any kind is its row, never the run's end
        return {"rows": [error_row(name, str(model_path), f"{type(err).__name__}: {err}")], "sigmas": []}
    read = sum(report.read.values())
    rejected = sum(sum(c.values()) for c in report.rejected.values())
    rows = bag_rows(name, str(model_path), samples, settings.tolerance, read, rejected)
    if report.errors:
        rows[0]["error"] = "; ".join(report.errors)  # read in part: the rows say what was readable
    sigma = samples.level_sigmas().tolist()
    step = max(1, len(sigma) // HISTOGRAM_SAMPLES)
    return {"rows": rows, "sigmas": sigma[::step]}


@dataclass
class FleetRun:
    """What a run did: every bag's result (this run's and the saved ones), and how many it computed."""

    results: dict[str, dict]  # bag -> {"rows", "sigmas"}
    computed: int
    skipped: int


def _done_path(report_dir: Path, bag: Path, model: str | None, settings: BagSettings) -> Path:
    """Where a bag's result is saved: keyed by the bag, its model (a file's size and time too) and the settings,
    so that a run with another model file or other settings computes the bag again."""
    model_file = Path(model) if model else None
    stat = model_file.stat() if model_file is not None and model_file.is_file() else None
    model_key = f"{model}|{stat.st_size}|{stat.st_mtime_ns}" if stat else str(model)
    key = hashlib.sha1(f"{bag_key(bag)}|{model_key}|{settings!r}".encode()).hexdigest()[:16]
    return report_dir / "bags" / f"{key}.json"


def run_fleet(bags: list[Path], models: ModelChoice, report_dir: Path, *, settings: BagSettings = BagSettings(),
              outputs: str | None = None, jobs: int | None = None,
              address: str | None = None, progress: Callable[[str, int, int], None] | None = None,
              use_ray: bool = True) -> FleetRun:
    """Every bag once (the saved ones skipped), on Ray (local with ``jobs`` CPUs, or the cluster at
    ``address``), or one after another with ``use_ray=False``; ``progress(bag, done, total)`` as each finishes."""
    (report_dir / "bags").mkdir(parents=True, exist_ok=True)
    if outputs:
        Path(outputs).mkdir(parents=True, exist_ok=True)
    results, todo = {}, []
    model_of = {bag: models.for_bag(bag) for bag in bags}
    for bag in bags:
        done = _done_path(report_dir, bag, model_of[bag], settings)
        if done.is_file():
            results[str(bag)] = json.loads(done.read_text())
        else:
            todo.append(bag)
    skipped = len(results)

    def finish(bag: Path, result: dict) -> None:
        done = _done_path(report_dir, bag, model_of[bag], settings)
        partial = done.with_suffix(".tmp")
        partial.write_text(json.dumps(result))
        os.replace(partial, done)  # a run killed now leaves nothing half-written
        results[str(bag)] = result
        if progress is not None:
            progress(str(bag), len(results), len(bags))

    jobs_for = [(bag, model_of[bag]) for bag in todo]
    for bag, model in jobs_for:
        if model is None:
            finish(bag, {"rows": [error_row(str(bag), "", "no model matches this bag")], "sigmas": []})
    jobs_for = [(bag, model) for bag, model in jobs_for if model is not None]
    if not use_ray:
        for bag, model in jobs_for:
            finish(bag, process_one(str(bag), model, outputs, settings))
        return FleetRun(results, len(todo), skipped)
    if jobs_for:
        import ray

        started_here = not ray.is_initialized()
        if started_here:
            if address:
                ray.init(address=address, log_to_driver=False, configure_logging=False)
            else:  # local: loopback only, no dashboard
                ray.init(num_cpus=jobs or os.cpu_count() or 1, include_dashboard=False,
                         _node_ip_address="127.0.0.1", log_to_driver=False, configure_logging=False)
        try:
            task = ray.remote(num_cpus=1, max_retries=0)(process_one)
            pending = {task.remote(str(bag), model, outputs, settings): bag
                       for bag, model in jobs_for}
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                for ref in ready:
                    bag = pending.pop(ref)
                    try:
                        result = ray.get(ref)
                    except Exception as err:  # noqa: BLE001 - a task that dies is that bag's error row
                        result = {"rows": [error_row(str(bag), "", f"task failed: {err}")], "sigmas": []}
                    finish(bag, result)
        finally:
            if started_here:
                ray.shutdown()
    return FleetRun(results, len(todo), skipped)
