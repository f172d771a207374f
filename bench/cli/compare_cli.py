"""``locobench compare RESULTS_DIR --reference DIR [--json]``: does a new run agree with a reference
folder (``locobench report ... --reference-out DIR``)? Claim by claim (same verdict) and cell by cell
(identical, consistent, inconsistent after Holm, too few seeds to tell, cannot compare); the exit
codes are :data:`EPILOG`'s."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from bench.cli import UsageError

EPILOG = """\
claims: "agree" when the verdict is the same on both sides, else "differs".
cells (task x label, the final return per seed):
  identical              the same seeds with the same final returns, bit for bit
  consistent             Welch's t-test of the two samples, Holm-adjusted over all
                         cells tested at once, p > 0.05: chance can explain the gap
  inconsistent           the same test, Holm-adjusted p <= 0.05
  too few seeds to tell  under 3 seeds on a side: not tested
  cannot compare         on one side only, another budget, or a reference without
                         per-seed returns (seeds.json) whose aggregates differ
On another CPU, float rounding makes runs drift apart: expect some cells
consistent rather than identical; that is not a failure.

exit status:
  exit 0  the claims agree (same verdicts) and no cell is inconsistent
  1       a claim's verdict differs, or a cell is inconsistent after Holm's
          adjustment, or nothing at all could be compared
  2       a missing or unreadable reference, or an unknown experiment or profile
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.epilog = EPILOG
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.add_argument("results_root", metavar="RESULTS_DIR", help="results root of the new run (e.g. ./results)")
    p.add_argument("--reference", required=True, metavar="DIR",
                   help="reference folder, e.g. reports/reference/thesis-quick")
    p.add_argument("--experiment", default=None, metavar="EXP",
                   help="experiment name or YAML path (default: the reference's meta.json)")
    p.add_argument("--profile", default=None, help="profile (default: the reference's meta.json)")
    p.add_argument("--reps", type=int, default=None,
                   help="bootstrap replications, >= 1 (default: the reference's, from meta.json)")
    p.add_argument("--json", action="store_true", help="print the comparison as JSON")


def main(args: argparse.Namespace) -> int:
    from bench.analysis.aggregate import load_for_spec
    from bench.report import reference
    from bench.run.spec import load_experiment

    try:
        meta, _, _ = reference.load_reference(args.reference)
        reference.load_seeds(args.reference)  # a malformed seeds.json is a bad reference (exit 2)
    except reference.ReferenceError as e:
        raise UsageError(str(e)) from None
    exp_arg = args.experiment or meta.get("experiment_file") or meta["experiment"]
    if not args.experiment and meta.get("experiment_file") and not Path(meta["experiment_file"]).is_file():
        exp_arg = meta["experiment"]  # a path recorded on another machine: fall back to the name
    profile = args.profile or meta["profile"]
    load_experiment(exp_arg).profile(profile)  # ExperimentError names the allowed experiments/profiles
    if not Path(args.results_root).is_dir():
        raise UsageError(f"RESULTS_DIR {args.results_root!r}: not a directory")
    reps = args.reps if args.reps is not None else int((meta.get("scoring") or {}).get("reps") or 2000)
    tables = load_for_spec(args.results_root, exp_arg, profile)
    c = reference.compare(args.reference, tables, reps, tables.experiment, profile, experiment_arg=exp_arg)
    if args.json:
        print(json.dumps(reference.jsonable(c), indent=2))
    else:
        print("\n".join(reference.comparison_lines(c)))
    return c["exit_code"]
