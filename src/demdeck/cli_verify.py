"""`demdeck verify` and `demdeck tradeoff`: registered on demdeck's parser by `add_commands(subparsers)`
from cli.build_parser."""

from __future__ import annotations

import json
from pathlib import Path


def cmd_verify(args) -> int:
    from . import verify
    from .backends import ENGINES

    engines = list(ENGINES) if args.engine == "all" else [args.engine]
    records = verify.run(engines, workdir=args.keep, jobs=args.jobs)
    if args.json:
        print(json.dumps(verify.records_json(records), indent=1))
    else:
        print(verify.format_table(records))
    return 0 if records and all(r.passed for r in records) else 1


def add_commands(sub) -> None:
    p = sub.add_parser("verify", help="particle-impact benchmarks (Chung & Ooi 2011, the seed's hand "
                                      "calculations) on real decks against closed forms")
    p.add_argument("--engine", choices=("liggghts", "lammps", "all"), default="all")
    p.add_argument("--json", action="store_true", help="print the records as a JSON list")
    p.add_argument("--jobs", type=int, default=2, help="cases run at once (default 2)")
    p.add_argument("--keep", type=Path, default=None, metavar="DIR",
                   help="keep the run directories under DIR (default: a temporary folder, removed)")
    p.set_defaults(func=cmd_verify)
    from . import tradeoff

    tradeoff.add_command(sub)
