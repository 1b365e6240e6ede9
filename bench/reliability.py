"""Reliability: the fuzzers and fault injections of the test suite, with fixed seeds, counted.

`python -m bench reliability` (or `python -m bench.reliability [--cases N] [--seed S] [--quick]`) writes
the "Reliability" section of
BENCHMARKS.md (between `<!-- reliability:begin -->` and `<!-- reliability:end -->`, keeping the rest;
the file is created if missing):

- parsers (tests/test_fuzz_parsers.py): N seeded damaged copies (truncations, bit flips, bytes,
  insertions, deletions, dictionary tokens, zero-filled tails and runs, duplicated/deleted lines) of
  the real engine files in tests/data, per target: unhandled exceptions, oracle violations, refusals
  (ParseError naming the file; how many name a line), and faithful parses;
- scene loader (tests/test_fuzz_scene.py): damaged scene files, random values in every field, random
  `--set` overrides, random TOML documents;
- hostile scenes (tests/test_hostile.py): injection attempts into every field, refused or harmless
  (the deck is byte for byte that of the value's typed meaning); LAMMPS too when its backend exists;
- faults (tests/test_faults.py, tests/test_soak.py): engine SIGKILL/SIGTERM at random dumps, full disk,
  file-size limit, timeouts, dumps changed while parsed, interrupted writes, interrupted sweeps.

`--quick` skips the LAMMPS hostile cases and the soak (about 1 minute instead of 3).
"""

from __future__ import annotations

import argparse
import contextlib
import random
import sys
import tempfile
import time
import traceback
from pathlib import Path

from bench.common import ROOT, markdown_table, write_section

sys.path.insert(0, str(ROOT / "tests"))

COMMAND = "python -m bench reliability"


def _parsers(cases: int, seed: int, tmp: Path) -> tuple[list[list], int]:
    import test_fuzz_parsers as F

    rows, bad = [], 0
    for name in [*F.TARGETS, "vtk_other"]:
        t0 = time.monotonic()
        c = F.run_target(name, cases, seed, tmp / name)
        bad += c["violations"]
        accepted = c["accepted_same"] + c["accepted_edits"] + c["accepted_prefix"]
        files = len(F.OTHER_VTK if name == "vtk_other" else F.TARGETS[name].files)
        rows.append([name, files, c["cases"], c["unhandled"], c["violations"], c["refused"],
                     c["refused_with_line"], f"{accepted} ({c['accepted_same']} / {c['accepted_edits']} / "
                                             f"{c['accepted_prefix']})", f"{time.monotonic() - t0:.1f}"])
        if c["first_violation"]:
            print(f"  {name}: {c['first_violation']}", file=sys.stderr)
    return rows, bad


def _scene(cases: int, seed: int, tmp: Path) -> tuple[dict, int]:
    import test_fuzz_scene as S

    c = S.fuzz_scene_cases(cases, seed, tmp / "scene")
    if c["first_violation"]:
        print(f"  scene: {c['first_violation']}", file=sys.stderr)
    return c, c["violations"]


def _hostile(cases: int, seed: int, engines: list[str]) -> tuple[dict, int]:
    import test_hostile as H

    c = H.hostile_cases(cases, seed, engines)
    if c["first_violation"]:
        print(f"  hostile {engines}: {c['first_violation']}", file=sys.stderr)
    return c, c["violations"]


def _faults(seed: int, tmp: Path, soak: bool) -> tuple[list[list], int]:
    import pytest
    import test_faults as T

    rng = random.Random(seed)
    ref = T.reference_run(tmp / "reference")
    tally: dict[str, list[int]] = {}
    bad = 0
    for k, (what, case) in enumerate(T.fault_cases(rng)):
        row = tally.setdefault(what, [0, 0, 0])
        d = tmp / f"fault{k}"
        d.mkdir()
        mp = pytest.MonkeyPatch()
        try:
            case(d, ref, mp)
            row[0] += 1
            row[1] += 1
        except pytest.skip.Exception:
            row[2] += 1
        except Exception:  # noqa: BLE001 - counted, and shown
            row[0] += 1
            bad += 1
            print(f"  fault {what}: {traceback.format_exc(limit=3)}", file=sys.stderr)
        finally:
            mp.undo()
    if soak:
        import test_soak as K

        for what, fn, n in (("sweep driver interrupted at random (SIGKILL/SIGINT/SIGTERM)",
                             K.test_interrupted_sweeps_lose_nothing, 4),
                            ("two sweeps started at once into one directory", K.test_two_sweeps_into_one_directory, 1)):
            d = tmp / what[:10].replace(" ", "_")
            d.mkdir()
            row = tally.setdefault(what, [0, 0, 0])
            try:
                fn(d)
                row[0] += n
                row[1] += n
            except Exception:  # noqa: BLE001
                row[0] += n
                bad += 1
                print(f"  soak {what}: {traceback.format_exc(limit=3)}", file=sys.stderr)
    return [[w, a, b, s] for w, (a, b, s) in tally.items()], bad


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench reliability")
    ap.add_argument("--cases", type=int, default=2000, help="fuzz cases per parser target (default 2000)")
    ap.add_argument("--seed", type=int, default=20240611)
    ap.add_argument("--quick", action="store_true", help="no LAMMPS hostile cases, no soak")
    args = ap.parse_args([] if argv is None else argv)  # `python -m bench reliability`: the defaults
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="demdeck-reliability-") as tmpdir, contextlib.redirect_stdout(sys.stderr):
        tmp = Path(tmpdir)
        prow, pbad = _parsers(args.cases, args.seed, tmp)
        scene, sbad = _scene(2 * args.cases, args.seed, tmp)
        hostile, hbad = _hostile(max(args.cases, 1000), args.seed, ["liggghts"])
        import test_hostile as H

        lammps = None
        if not args.quick and "lammps" in H.ENGINES:
            lammps, lbad = _hostile(max(args.cases // 20, 50), args.seed, ["lammps"])
            hbad += lbad
        frows, fbad = _faults(args.seed, tmp, soak=not args.quick)
    wall = time.monotonic() - t0

    total_parse = sum(r[2] for r in prow)
    lines = ["## Reliability", "",
             f"Fuzzers and fault injections of the test suite, run with fixed seeds (seed {args.seed}, "
             f"{args.cases} cases per parser target); {wall:.0f} s. Every number below comes from this run.", "",
             f"### Parsers: {total_parse} damaged files, {sum(r[3] for r in prow)} unhandled exceptions, "
             f"{sum(r[4] for r in prow)} silently wrong tables", "",
             "Seeded damage (truncations, bit flips, random bytes, insertions, deletions, dictionary tokens such "
             "as `1_0`, `nan`, `\\u0663`, zero-filled tails and runs, duplicated and deleted lines) of every real "
             "engine file in tests/data. The oracle (tests/test_fuzz_parsers.py) accepts only a ParseError naming "
             "the file, or exactly the numbers the file holds: the original ones (damage in whitespace, comments, "
             "names), the edited values (a digit changed into another valid number), or an exact prefix of the "
             "rows for a cut log or ave/time file (a log must then say it is truncated).", "",
             markdown_table(["target", "files", "cases", "unhandled exceptions", "oracle violations",
                             "refused (ParseError)", "... naming a line", "parsed faithfully (same / edited / prefix)",
                             "s"], prow), "",
             f"### Scene loader: {scene['cases']} cases, {scene['violations']} errors other than a one-line SceneError",
             "",
             markdown_table(["generator", "cases", "refused (SceneError, one line)", "accepted and rendered",
                             "other DemError", "violations"],
                            [["damaged scene files, random field values, random `--set`, random TOML documents",
                              scene["cases"], scene["refused"], scene["accepted"], scene["unrenderable"],
                              scene["violations"]]]), "",
             "### Hostile scenes: injection attempts", "",
             "A value in any scene field (names, numbers as strings, literals, list entries) with newlines, `&`, "
             "`$`, `#`, `${...}`, `v_`, quotes, Unicode, `shell`/`python`/`include` lines. Accepted values must give "
             "a deck whose lines all start with the templates' own commands (no `$` but the processor grid, no "
             "mid-line `#`, no quotes) and that equals, byte for byte, the deck of the value's typed meaning.", ""]
    hrows = [["LIGGGHTS", hostile["cases"], hostile["injection_attempts"], hostile["injection_refused"],
              hostile["injection_accepted_harmless"], hostile["violations"]]]
    if lammps is not None:
        hrows.append(["LAMMPS", lammps["cases"], lammps["injection_attempts"], lammps["injection_refused"],
                      lammps["injection_accepted_harmless"], lammps["violations"]])
    lines += [markdown_table(["deck", "cases", "injection attempts", "refused", "accepted, harmless "
                              "(e.g. `\" 0.001\"` read as 0.001)", "injected"], hrows), "",
              f"### Faults: {sum(r[2] for r in frows)} of {sum(r[1] for r in frows)} injected faults survived",
              "", "Survived: the run is marked failed with the reason (result.json `status`, `reason`, "
              "`complete: false`), partial tables are kept and marked incomplete (`tables.complete: false`), every row "
              "they hold equals the undisturbed run's, no engine process or open file is left behind, and a damaged "
              "dump gives a ParseError naming it, never a wrong table.", "",
              markdown_table(["fault", "injected", "survived", "skipped (not possible here)"], frows), "",
              "Bugs these found, all fixed: a scene name with a trailing newline split a deck line (`$` in the "
              "name and word patterns); a damaged VTK version line crashed VTK (segmentation fault) and a blob "
              "without its newline, or a renamed array, gave other numbers; Python's float took `1_0` and Unicode "
              "digits, and str.split a control character in place of a last digit (`0.52` read as 0.5); log rows vanished silently (a damaged step, header or `Loop time` line, NULs, a row run "
              "into a message); ave/time rows turned into comments vanished, and a 20-digit step crashed; "
              "LIGGGHTS stopped by SIGTERM exits 0 and looked completed; SceneErrors quoted line breaks."]
    opts = ("" if args.cases == 2000 else f" --cases {args.cases}") + (" --quick" if args.quick else "")
    write_section("reliability", "\n".join(lines),
                  f"python -m bench.reliability{opts}" if opts or args.seed != 20240611 else COMMAND)
    bad = pbad + sbad + hbad + fbad
    print(f"reliability: {total_parse} parser cases, {scene['cases']} scene cases, "
          f"{hostile['cases'] + (lammps['cases'] if lammps else 0)} hostile cases, "
          f"{sum(r[1] for r in frows)} faults; {bad} problems; {wall:.0f} s")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
