"""`demdeck lab ...`: the lab as referee. `add_commands(subparsers)` registers the `lab` group on demdeck's
parser (cli.build_parser); each subcommand is added by one function in `SUBCOMMANDS`, so a new one
(`lab scene`, `lab run`) is a function appended there. Errors are DemErrors that cli.main prints as one
sentence with its exit code."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from demdeck import engines


def cmd_data(args) -> int:
    from demdeck.lab import data

    df = data.rows()
    sys.stdout.write(data.to_csv(df) if args.format == "csv" else data.markdown(df))
    return 0


def _add_data(lab_sub) -> None:
    p = lab_sub.add_parser("data", help="the published lab data set (conductivity, permeability, crush fines) "
                                        "with each row's source, conditions and role")
    p.add_argument("--format", choices=("csv", "markdown"), default="markdown",
                   help="csv: exactly the data set's columns; markdown: a table per product (default)")
    p.set_defaults(func=cmd_data)


def _warn_calibration_size(args) -> None:
    from demdeck.lab import compare

    for w in compare.calibration_size_warnings(_calibration(args), args.lateral_grains):
        print(f"demdeck: warning: {w}", file=sys.stderr)


def cmd_scene(args) -> int:
    from demdeck.lab import compare

    text = compare.protocol_text(args.test, compare.product(args.product), args.lateral_grains, args.stresses,
                                 args.crushing, _calibration(args))   # checks the sets' names first
    _warn_calibration_size(args)
    sys.stdout.write(text)
    return 0


def cmd_run(args) -> int:
    from demdeck.cli.sweep import run_study, study_to_precision
    from demdeck.lab import compare
    from demdeck.sweep.studyfile import load_study

    study_file = compare.write_lab_dir(args.test, args.product, args.out, replicates=args.replicates,
                                       lateral_grains=args.lateral_grains, engine=args.engine,
                                       crush_stresses_psi=args.stresses, crushing=args.crushing,
                                       calibration=_calibration(args), overrides=args.overrides)
    _warn_calibration_size(args)
    if args.precision is not None:
        study_to_precision(args, study_file, args.out / compare.STUDY_DIR, args.overrides, engine=args.engine,
                           grouped=False)
    else:
        run_study(args, load_study(study_file, args.overrides, engine=args.engine), args.out / compare.STUDY_DIR)
    return _print_comparison(args.out)


def cmd_compare(args) -> int:
    return _print_comparison(args.dir)


def _print_comparison(lab_dir) -> int:
    from demdeck.lab import compare

    comp = compare.compare(lab_dir)
    print(comp.table.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    kept = comp.kept_text()
    print(("\n" + kept if kept else "") + f"\n{comp.concentration_text()}\n{lab_dir}/{compare.COMPARISON}: "
          f"{comp.meaning}")
    for line in comp.left_out:   # stages that are no answer: blank or fewer replicates in the table
        print(f"not an answer: {line}", file=sys.stderr)
    return 0


def _add_scene(lab_sub) -> None:
    p = lab_sub.add_parser("scene", help="the scene (conductivity) or study (crush) that reproduces a lab test "
                                         "for a product of the data set, as TOML to save and edit")
    _protocol_args(p)
    p.set_defaults(func=cmd_scene)


def _add_run(lab_sub) -> None:
    from demdeck.cli.sweep import add_executor_args, add_precision_args

    p = lab_sub.add_parser("run", help="run a product's lab test (a study: local pool or Slurm, resumable) and "
                                       "write DIR/lab_comparison.csv")
    _protocol_args(p)
    p.add_argument("--out", type=Path, required=True, help="lab directory (created; reused to resume)")
    p.add_argument("--replicates", type=int, default=1, help="insertion seeds per case (default 1)")
    p.add_argument("--engine", default=engines.DEFAULT)
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="change the protocol's scene in every case, as `demdeck sweep --set` (repeatable; e.g. "
                        "a fit's candidate on a validation product: --set breakage.weibull_modulus=1.95); "
                        "lab.json and the comparison say so")
    add_executor_args(p)
    add_precision_args(p)
    p.set_defaults(func=cmd_run)


def _add_compare(lab_sub) -> None:
    p = lab_sub.add_parser("compare", help="rebuild DIR/lab_comparison.csv from a lab directory's finished runs")
    p.add_argument("dir", type=Path, help="lab directory (`demdeck lab run --out`)")
    p.set_defaults(func=cmd_compare)


def cmd_calibrate(args) -> int:
    from demdeck.lab import calibrate

    names = calibrate.parse_params(args.params)
    result = calibrate.calibrate(args.product, args.test, names, args.out, lambda study, out: _evaluate(args, study, out),
                                 budget=args.budget, lateral_grains=args.lateral_grains, engine=args.engine,
                                 crushing=args.crushing, seed=args.seed, replicates=args.replicates,
                                 calibration=_calibration(args), refit_base=args.refit_base, start=args.start,
                                 step=args.step, log=lambda m: print(m, file=sys.stderr))
    best = result["best"]
    print("best: " + ", ".join(f"{k} = {v:.4g}" for k, v in best["params"].items())
          + f" (objective {best['objective']:.4g}); {args.out}/{calibrate.CALIBRATION_JSON}, {args.out}/{calibrate.FIGURE}")
    return 0


def _evaluate(args, study, out) -> None:
    """Run one generation's study; a case that failed (its engine, its --timeout) leaves its candidate
    without values, which then scores calibrate.FAILED_OBJECTIVE, and the fit goes on."""
    from demdeck.cli.sweep import run_study
    from demdeck.errors import EngineFailed
    from demdeck.sweep.studyfile import load_study

    try:
        run_study(args, load_study(study, engine=args.engine), out)
    except EngineFailed as exc:
        print(f"calibrate: {exc}; those candidates score the failed objective", file=sys.stderr)


def _add_calibrate(lab_sub) -> None:
    from demdeck.cli.sweep import add_executor_args

    p = lab_sub.add_parser("calibrate", help="fit up to three scene parameters to calibration products' "
                                             "conductivity or crush fines with CMA-ES (evaluations are sweep cases)")
    p.add_argument("--test", choices=("conductivity", "crush"), default="conductivity",
                   help="the lab test fitted: conductivity (default) or crush (fines); of one product or several "
                        "grades of one proppant class at once, e.g. 20/40 and 40/70 (the size effect)")
    p.add_argument("--product", required=True, action="append",
                   help="a calibration product of `demdeck lab data`; given again, another of the same class")
    p.add_argument("--params", required=True, help="comma-separated, of: friction, restitution, youngs_modulus_pa, "
                                                   "characteristic_strength_pa, weibull_modulus, size_exponent, "
                                                   "coat_retained_fraction, stress_corrosion_index (the last five: "
                                                   "conductivity needs --crushing; crush fits only the four "
                                                   "before the last)")
    p.add_argument("--budget", type=int, default=24, help="evaluations in all (default 24)")
    p.add_argument("--out", type=Path, required=True, help="calibration folder (created; reused to resume)")
    p.add_argument("--lateral-grains", dest="lateral_grains", type=int, default=4,
                   help="the periodic cell's side in Sauter diameters (default 4: a fit runs many packs)")
    p.add_argument("--engine", default=engines.DEFAULT)
    p.add_argument("--seed", type=int, default=1, help="CMA-ES's random seed")
    p.add_argument("--replicates", type=int, default=1,
                   help="insertion seeds per candidate, scored on their mean (default 1; one seed's noise, 1-6 %% "
                        "of conductivity at 4 across, is of the size of neighbouring candidates' differences)")
    _crushing_arg(p)
    _calibration_arg(p, "the fit's base: a shipped calibrated set of the product's class whose values every "
                        "candidate keeps (e.g. a crush fit's strength under a stress corrosion index); given "
                        "again, another; calibration.json records them, and its set brings them along")
    p.add_argument("--refit-base", dest="refit_base", action="store_true",
                   help="fit --params that a --calibration set fits too, anew: each candidate's value replaces the "
                        "set's, its other values kept (e.g. a crush set's size exponent fitted on two grades' "
                        "conductivity); calibration.json records them")
    p.add_argument("--start", default=None, metavar="SET",
                   help="start the search at a shipped calibrated set's values of --params (its own or its base "
                        "sets'; it must give each): a refit from where that fit stopped (default: a breakage "
                        "parameter at the class's sourced value, any other mid-range)")
    p.add_argument("--step", type=float, default=None,
                   help="CMA-ES's first step, as a fraction of each parameter's range (0.01-0.5; default 0.3, a "
                        "third: smaller refines around --start)")
    add_executor_args(p)
    p.set_defaults(func=cmd_calibrate)


def _protocol_args(p) -> None:
    p.add_argument("test", choices=("conductivity", "crush"))
    p.add_argument("--product", required=True, help="a product of `demdeck lab data`")
    p.add_argument("--lateral-grains", dest="lateral_grains", type=int, default=8,
                   help="the periodic cell's side in Sauter diameters (default 8; fewer is cheaper and noisier)")
    p.add_argument("--stresses", type=_psi_list, default=None, metavar="PSI[,PSI...]",
                   help="crush only: a fresh pack at each of these closure stresses instead of the 1000 psi "
                        "staircase (e.g. the sheet's own, 7500,10000: every lab value, the K-value only bounded)")
    _crushing_arg(p)
    _calibration_arg(p, "a shipped calibrated set of the product's class (material.calibration, "
                        "docs/materials.md); given again, another that fits other values (e.g. a conductivity "
                        "fit's contact with a crush fit's strength)")


def _calibration_arg(p, text: str) -> None:
    p.add_argument("--calibration", action="append", default=None, type=str, help=text)


def _calibration(args) -> tuple[str, ...] | None:
    """--calibration as given, once or more (None: the protocol's sourced class)."""
    return tuple(args.calibration) if args.calibration else None


def _psi_list(text: str) -> list[float]:
    try:
        psi = [float(v) for v in text.split(",")]
    except ValueError:
        psi = []
    if not psi or not all(math.isfinite(v) and 0 < v <= 1.5e6 for v in psi):
        raise argparse.ArgumentTypeError(f"--stresses must be comma-separated closure stresses from above 0 to "
                                         f"1500000 psi, e.g. 7500,10000 (got {text!r})")
    return psi


def _crushing_arg(p) -> None:
    p.add_argument("--crushing", action="store_true",
                   help="conductivity test: the grains crush at every stress ([breakage] with its defaults: "
                        "Apollonian fragments, the fines kept as grains in the pores; docs/lab.md)")


#: One function per `demdeck lab` subcommand, each given the group's subparsers.
SUBCOMMANDS = [_add_data, _add_scene, _add_run, _add_compare, _add_calibrate]


def add_commands(sub) -> None:
    p = sub.add_parser("lab", help="published proppant lab tests and demdeck against them")
    lab_sub = p.add_subparsers(dest="lab_command", required=True)
    for add in SUBCOMMANDS:
        add(lab_sub)
