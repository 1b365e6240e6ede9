"""Command-line front end: a thin layer over the library. Errors go to stderr as one sentence, with the
error class's exit code and no traceback."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from demdeck import __version__
from demdeck.errors import DemError


def _scene_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("scene", type=Path, help="scene file (TOML)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scene value by its dotted path; VALUE is read as TOML (repeatable)")
    p.add_argument("--max-output", dest="max_output", type=_byte_count, default=None, metavar="BYTES",
                   help="refuse scenes whose dumps are estimated above this (e.g. 500M, 20G; 0 = no limit); "
                        "same as --set outputs.max_output_bytes=BYTES")
    p.add_argument("--allow-long", dest="allow_long", action="store_true",
                   help="run a scene estimated to take more than a day (same as --set allow_long_run=true)")


def _byte_count(text: str) -> int:
    units = {"": 1, "K": 10**3, "M": 10**6, "G": 10**9, "T": 10**12}
    t = text.strip().upper().removesuffix("B")
    try:
        value = float(t[:-1] if t[-1:] in units and t[-1:] else t) * units[t[-1:] if t[-1:] in units else ""]
    except (ValueError, KeyError):
        raise argparse.ArgumentTypeError(f"{text!r} is not a byte count (e.g. 500M, 20G, 0)") from None
    if not 0 <= value < 1e16:
        raise argparse.ArgumentTypeError(f"{text!r} is not a byte count (e.g. 500M, 20G, 0)")
    return int(value)


def _prepare(args):
    from demdeck.engines.prepare import prepare
    from demdeck.scene.load import load_scene

    overrides = list(args.overrides)
    if getattr(args, "max_output", None) is not None:
        overrides.append(f"outputs.max_output_bytes={args.max_output}")
    if getattr(args, "allow_long", False):
        overrides.append("allow_long_run=true")
    return prepare(load_scene(args.scene, overrides), args.engine)


def cmd_doctor(args) -> int:
    from demdeck.cli.doctor import report

    lines, ok = report()
    print("\n".join(lines))
    return 0 if ok else 1


def cmd_estimate(args) -> int:
    from demdeck.cost import estimate, load_model
    from demdeck.engines import get
    from demdeck.physics import stability_problems
    from demdeck.scene.load import load_scene

    loaded = load_scene(args.scene, args.overrides)
    get(args.engine)
    model = load_model(args.engine)
    est = estimate(loaded.scene, model)
    problems = stability_problems(loaded.scene)
    data = est.as_dict() | {"engine": args.engine, "problems": problems}
    if args.json:
        print(json.dumps(data, indent=2))
    else:
        rows = [
            ("Rayleigh time T_R", f"{est.rayleigh_time_s:.4g} s"),
            (f"Hertz contact time at {est.hertz_speed_m_s:g} m/s", f"{est.hertz_time_s:.4g} s"),
            ("time step dt", f"{est.dt_s:.4g} s ({est.dt_over_rayleigh:.3g} T_R, "
                             f"{est.steps_per_contact:.1f} steps per contact)"),
            ("Young's modulus used", f"{est.youngs_modulus_pa:.4g} Pa"),
            ("particles", f"{est.particles}"),
            ("steps", f"{est.steps} ({', '.join(f'{k} {v}' for k, v in est.stage_steps)})"),
            ("phases", f"{est.loose_steps} loose (before the pack jams), {est.loaded_steps} loaded"),
            ("particle-steps", f"{est.particle_steps:.4g}"),
            ("predicted wall time", f"{est.predicted_wall_s:.3g} s on 1 core "
                                    f"({est.cost_per_particle_step_loose_s:.3g} s per loose and "
                                    f"{est.cost_per_particle_step_loaded_s:.3g} s per loaded particle-step, "
                                    f"{est.cost_per_step_s:.3g} s per step, {est.startup_s:.3g} s start-up; "
                                    + (f"fitted to {model.records} measured runs)" if model.records
                                       else "built-in default until a run is measured)")),
        ]
        width = max(len(k) for k, _ in rows)
        for k, v in rows:
            print(f"{k:<{width}}  {v}")
        for p in problems:
            print(f"refused: {p}")
    return 0 if not problems else 2


def cmd_render(args) -> int:
    from demdeck.run.rundir import write_run_dir

    prepared = _prepare(args)
    out = write_run_dir(prepared, args.out, overwrite=args.overwrite)
    print(f"rendered {prepared.engine} deck for scene {prepared.scene.name} ({prepared.scene_id}) in {out}")
    return 0


def cmd_run(args) -> int:
    from demdeck.engines import runner_for
    from demdeck.run.rundir import raise_for, record_tables, write_run_dir

    if args.np < 1:
        raise DemError(f"--np must be at least 1 (got {args.np})")
    prepared = _prepare(args)
    from demdeck.tables import plateaus, render_markdown, stress_table, write_tables

    out = write_run_dir(prepared, args.out, overwrite=args.overwrite)
    est = prepared.estimate
    print(f"running {prepared.scene.name} ({prepared.scene_id}) on {prepared.engine}, {args.np} rank(s): "
          f"~{est.particles} particles, {est.steps} steps, dt {est.dt_s:.3g} s", file=sys.stderr)
    result = runner_for(prepared.engine).run(out, prepared, np=args.np, timeout_s=args.timeout)
    try:
        table = stress_table(out)
        write_tables(out, table)
        record_tables(out, table)  # result.json "tables": complete or not, rows, last step
    except (DemError, OSError) as exc:  # OSError: a full disk while writing the tables
        record_tables(out, None, str(exc))
        if isinstance(exc, OSError):
            exc = DemError(f"cannot write the tables in {out}: {exc.strerror or exc}")
        if result.status == "completed":
            raise exc from None
        print(f"demdeck: no table from the partial outputs: {exc}", file=sys.stderr)
        table = None
    raise_for(result)
    print(f"done in {result.wall_s:.1f} s; tables in {out}/stress.csv and stress.parquet", file=sys.stderr)
    if table is not None and not args.quiet:
        print(render_markdown(table, columns=RUN_COLUMNS))
        print("\nPlateaus (each stage's held load, averaged over every step once the servo settled):\n")
        print(render_markdown(plateaus(table), columns=PLATEAU_COLUMNS))
    return 0


#: What `demdeck run` prints; `demdeck table` prints every column.
RUN_COLUMNS = ["step", "time_s", "stage", "wall", "mean_normal_stress_pa", "normal_stress_pa",
               "shear_stress_pa", "wall_position_m"]
PLATEAU_COLUMNS = ["stage", "wall", "first_step", "last_step", "mean_normal_stress_pa",
                   "mean_normal_stress_std_pa", "target_stress_pa", "relative_error"]


def cmd_table(args) -> int:
    from demdeck.tables import render_markdown, stress_table

    table = stress_table(args.run_dir, dt_s=args.dt)
    if args.format == "csv":
        table.to_csv(sys.stdout, index=False)
    elif args.format == "markdown":
        print(render_markdown(table))
    else:
        if args.output is None:
            raise DemError("--format parquet needs --output FILE (Parquet is binary)")
        import io

        from demdeck.fsutil import write_bytes_atomic

        buf = io.BytesIO()
        table.to_parquet(buf, index=False)
        write_bytes_atomic(Path(args.output), buf.getvalue())
        print(f"wrote {args.output}", file=sys.stderr)
    return 0


def cmd_positions(args) -> int:
    from demdeck.analysis.positions import write_positions

    path = write_positions(args.run_dir, args.output, step=args.step, velocities=not args.at_rest)
    print(f"wrote {path}: use it as insertion.positions_file to start either engine from this state",
          file=sys.stderr)
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="demdeck", description=__doc__)
    ap.add_argument("--version", action="version", version=f"demdeck {__version__}")
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("doctor", help="engines found, versions, what is missing and how to get it")
    p.set_defaults(func=cmd_doctor)

    p = sub.add_parser("estimate", help="T_R, Hertz time, dt, particles, steps and predicted cost")
    _scene_args(p)
    p.add_argument("--engine", default="liggghts")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_estimate)

    for name, func, helptext in (("render", cmd_render, "write the deck and meshes into --out"),
                                 ("run", cmd_run, "render, run the engine, and write the stress table")):
        p = sub.add_parser(name, help=helptext)
        _scene_args(p)
        p.add_argument("--engine", default="liggghts")
        p.add_argument("--out", type=Path, required=True, help="run directory")
        p.add_argument("--overwrite", action="store_true", help="replace an existing run directory")
        if name == "run":
            p.add_argument("--np", type=int, default=1, help="MPI ranks")
            p.add_argument("--timeout", type=float, default=None, help="stop the engine after this many seconds")
            p.add_argument("--quiet", action="store_true", help="do not print the table")
        p.set_defaults(func=func)

    p = sub.add_parser("table", help="stress-versus-step table of a run directory or a LIGGGHTS post/ folder")
    p.add_argument("run_dir", type=Path)
    p.add_argument("--format", choices=("csv", "parquet", "markdown"), default="markdown")
    p.add_argument("--output", type=Path, default=None, help="file for --format parquet")
    p.add_argument("--dt", type=float, default=None, help="time step (s) when no log gives it")
    p.set_defaults(func=cmd_table)

    p = sub.add_parser("positions", help="write a run's particles as a positions CSV (a shared start for "
                                         "either engine)")
    p.add_argument("run_dir", type=Path)
    p.add_argument("--output", type=Path, required=True, help="CSV file to write")
    p.add_argument("--step", type=int, default=None, help="dump step to take (default: the last)")
    p.add_argument("--at-rest", action="store_true", help="drop the velocities: grains start at rest")
    p.set_defaults(func=cmd_positions)
    from demdeck.cli import analysis, sweep

    sweep.add_commands(sub)
    analysis.add_commands(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except DemError as exc:
        print(f"demdeck: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("demdeck: interrupted; what was written is kept", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `demdeck table ... | head`: the reader left; not an error of ours
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
