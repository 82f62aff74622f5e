"""mobman-fleet: a fleet's bags through mobman-process's pipeline on Ray, one task per bag, with one report."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Sequence

from .common import (CliError, DefaultsHelpFormatter, Progress, add_bag_input_arguments, add_node_parameter_arguments,
                     node_parameters, run, say_live_only)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mobman-fleet", formatter_class=DefaultsHelpFormatter,
        description="Process many bags as mobman-process does, one Ray task per bag (a local Ray with the machine's "
                    "cores by default, a cluster with --address), and report per bag and regime: the tip's major "
                    "sigma percentiles (level and body measures), the time above a tolerance, the worst pose and "
                    "speed, the messages read and rejected, and errors. A re-run with the same REPORT_DIR skips the "
                    "bags already done (by path, size and modification time). Needs the extra [fleet] (ray, "
                    "pyarrow).")
    parser.add_argument("bags", nargs="+", help="bag files, directories (a rosbag2 directory is one bag) or globs")
    model = parser.add_mutually_exclusive_group()
    model.add_argument("--model", help="one model file (or bundled model name) for every bag (one of --model, "
                                       "--models, or model_file in --params-file)")
    model.add_argument("--models", help="YAML map from a glob (matched against the bag's path or name) or a robot's "
                                        "name (a folder on the bag's path, or its file name's first part before an "
                                        "underscore) to a model file; the first match wins")
    parser.add_argument("-o", "--report", required=True, metavar="REPORT_DIR",
                        help="fleet.parquet, summary.txt and summary.png go here, with what each bag left")
    parser.add_argument("--outputs", default=None, metavar="DIR", help="also keep each bag's output bag here")
    parser.add_argument("--tolerance", type=float, default=0.005, help="m, the major tip sigma (level) counted above")
    parser.add_argument("--speed-tolerance", type=float, default=0.0,
                        help="m/s, the estimator's (mobman-process --speed-tolerance; default 0)")
    add_bag_input_arguments(parser)
    add_node_parameter_arguments(parser)
    parser.add_argument("--jobs", type=int, default=None, help="CPUs of the local Ray (default: all)")
    parser.add_argument("--address", default=None, help="a Ray cluster's address (ray://HOST:10001), else local")
    parser.add_argument("--sequential", action="store_true", help="no Ray: one bag after another, in this process")
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    return parser


#: option (its argparse name) -> the node's parameter it sets
_PARAMETER_OPTIONS = {"stamps": "stamp_source", **{name: name for name in (
    "speed_tolerance", "joint_states_topic", "joint_prefix", "odom_topic", "accel_topic")}}


def _models(args, model_file: str):
    """The model of each bag: --models' map, else --model, else the params file's model_file."""
    from ..fleet.run import ModelChoice

    if not args.models:
        if not (args.model or model_file):
            raise CliError("--model or --models: required (or model_file in --params-file)")
        return ModelChoice(args.model or model_file)
    import yaml

    try:
        data = yaml.safe_load(Path(args.models).read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as err:
        raise CliError(f"--models: cannot read {args.models}: {err}") from err
    if not isinstance(data, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in data.items()):
        raise CliError("--models: expected a map from a glob or robot name to a model file")
    base = Path(args.models).resolve().parent
    # a path relative to the map's file, else as given (a bundled model's name)
    return ModelChoice(None, tuple((k, str(base / v) if (base / v).is_file() else v) for k, v in data.items()))


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    from ..fleet.report import plot_summary, summary_lines, table_rows, write_table
    from ..fleet.run import BagSettings, expand_bags, run_fleet

    if not (math.isfinite(args.tolerance) and args.tolerance > 0):
        raise CliError(f"--tolerance: must be a positive number of metres, got {args.tolerance:g}")
    p, _ = node_parameters(build_parser, argv, args, _PARAMETER_OPTIONS)
    say_live_only(p)
    if args.jobs is not None and args.jobs < 1:
        raise CliError(f"--jobs: must be 1 or more, got {args.jobs}")
    bags = expand_bags(args.bags)
    missing = [b for b in bags if not b.exists()]
    if missing:
        raise CliError(f"no such bag: {missing[0]}")
    if not bags:
        raise CliError("no bags found")
    models = _models(args, p["model_file"])
    report = Path(args.report)
    progress = Progress("bags", quiet=args.quiet)
    settings = BagSettings.of(p, tolerance=args.tolerance, namespace=args.namespace, node=args.node_name)
    result = run_fleet(bags, models, report, settings=settings, outputs=args.outputs, jobs=args.jobs,
                       address=args.address, progress=lambda bag, done, total: progress(done, total),
                       use_ray=not args.sequential)
    progress.close()
    rows = table_rows(result.results, bags)
    write_table(report / "fleet.parquet", rows)
    lines = [f"computed {result.computed} bag(s), {result.skipped} already done"] + summary_lines(rows, args.tolerance)
    (report / "summary.txt").write_text("\n".join(lines) + "\n", encoding="utf-8")
    sigmas = [s for bag in bags for s in result.results[str(bag)]["sigmas"]]
    plot_summary(report / "summary.png", rows, sigmas, args.tolerance)
    print("\n".join(lines))
    print(f"wrote {report / 'fleet.parquet'}, {report / 'summary.txt'}, {report / 'summary.png'}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``mobman-fleet``."""
    return run(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
