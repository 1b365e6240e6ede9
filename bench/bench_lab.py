"""Against the lab: `demdeck lab run` for every product of the lab data set, the ratios written into
BENCHMARKS.md ("Against the lab").

Conductivity (ISO 13503-5 as lab/protocols.py builds it) for every product with conductivity rows; crush
(ISO 13503-2, a fresh pack per stress) for every product with crush rows. Sizes: BENCH_LAB_LATERAL Sauter
diameters across for conductivity (default 6), BENCH_LAB_CRUSH_LATERAL for crush (default 4, each stress is
a run of its own), BENCH_LAB_REPLICATES seeds (default 1); BENCH_LAB_CRUSH_STRESSES "sheet" runs the crush
test at each product's own crush stresses only (`lab run crush --stresses`: every lab value, the K-value then
only bounded), a comma list at those, empty (default) the 1000 psi staircase; BENCH_LAB_TESTS picks the tests
(default conductivity,crush), BENCH_LAB_PRODUCTS (a regular expression searched in each product's name) the
products. Each test writes its own section: conductivity "lab", crush "lab_crush"; a run limited by
BENCH_LAB_PRODUCTS writes "lab_<test>_<its slug>" and leaves the full tables alone. What it does not
reproduce is said in docs/lab.md. `python -m bench lab`; runs go to runs/bench_lab/ (resumable: a rerun
compares what is done).
"""

from __future__ import annotations

import math
import os
import re
import sys

import pandas as pd

from bench.common import ROOT, markdown_table, write_section
from demdeck.lab.compare import KEPT_FROM_PSI, KEPT_TO_PSI, kept_fraction

OUT = ROOT / "runs" / "bench_lab"
LATERAL = int(os.environ.get("BENCH_LAB_LATERAL", "6"))
CRUSH_LATERAL = int(os.environ.get("BENCH_LAB_CRUSH_LATERAL", "4"))
REPLICATES = int(os.environ.get("BENCH_LAB_REPLICATES", "1"))
JOBS = os.environ.get("BENCH_LAB_JOBS", "2")
TESTS = os.environ.get("BENCH_LAB_TESTS", "conductivity,crush").split(",")
PRODUCTS = os.environ.get("BENCH_LAB_PRODUCTS", "")
CRUSH_STRESSES = os.environ.get("BENCH_LAB_CRUSH_STRESSES", "")


def _slug(name: str) -> str:
    return re.sub(r"[^a-z0-9]+", "_", name.lower()).strip("_")


def _crush_stresses(product: str) -> list[float] | None:
    """BENCH_LAB_CRUSH_STRESSES for this product: None (the staircase), the sheet's own or the listed ones."""
    from demdeck.lab import data

    if not CRUSH_STRESSES:
        return None
    if CRUSH_STRESSES == "sheet":
        return sorted(set(data.rows(product=product, quantity="fines_fraction")["closure_stress_psi"]))
    return [float(v) for v in CRUSH_STRESSES.split(",")]


def _out(test: str, product: str):
    """The product's lab directory (a crush run at chosen stresses shares it: its cases are the staircase's)."""
    return OUT / f"{_slug(product)}_{test}"


def _run(test: str, product: str, lateral: int) -> pd.DataFrame | None:
    import subprocess

    out = _out(test, product)
    cmd = [sys.executable, "-m", "demdeck.cli", "lab", "run", test, "--product", product, "--out", str(out),
           "--lateral-grains", str(lateral), "--replicates", str(REPLICATES), "--jobs", JOBS, "--no-progress"]
    stresses = _crush_stresses(product) if test == "crush" else None
    if stresses:
        cmd += ["--stresses", ",".join(f"{v:g}" for v in stresses)]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if proc.returncode != 0:
        print(f"{product} {test}: {proc.stderr.strip().splitlines()[-1:]}", flush=True)
    path = out / "lab_comparison.csv"
    return pd.read_csv(path) if path.is_file() else None


def _f(v, digits=3) -> str:
    return "—" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{digits}g}"


def _k_text(out) -> str:
    """demdeck's K-value (ISO 13503-2's rule, breakage.iso.k_value) per replicate from the crush study's
    fresh packs: the value, "≥ value" where no step passed 10 % fines, "< first stress" where the first did."""
    from demdeck.breakage.iso import k_value
    from demdeck.sweep.collect import collect

    response = collect(out / "study").response
    settled = response[response["settled"].astype(bool)]
    texts = []
    for _, g in settled.groupby("replicate") if "replicate" in settled else [(0, settled)]:
        k = k_value(g["closure_stress_psi"], g["fines_fraction"])
        if k["k_value_psi"] is not None:
            texts.append(("" if k["bound"] == "exact" else "≥ ") + f"{k['k_value_psi']:.0f}")
        elif k.get("first_stress_psi") is not None:
            texts.append(f"< {k['first_stress_psi']:.0f}")
    return ", ".join(texts) or "—"


def _intro(test: str) -> str:
    common = (f"{REPLICATES} replicate seed(s); today's physics (the sourced material class of each product, "
              f"docs/materials.md")
    if test == "crush":
        where = (f"at the sheet's own crush stresses only (BENCH_LAB_CRUSH_STRESSES={CRUSH_STRESSES})"
                 if CRUSH_STRESSES else "in 1000 psi steps up to the sheet's top stress plus the sheet's own stresses")
        return ("### Crush (ISO 13503-2)\n\n"
                f"Every product with crush rows run through the crush protocol (`demdeck lab run crush`): a fresh "
                f"pack per stress at 4 lb/ft² between steel platens in a periodic cell {CRUSH_LATERAL} Sauter "
                f"diameters across, {where}, {common}; grains crush by the breakage model; fines are the mass "
                f"below the grade's lower sieve). Ratio = demdeck / lab fines fraction. demdeck K: ISO 13503-2's "
                f"rule on demdeck's fines (≥: no step passed 10 % fines; <: the lowest stress run passed it).\n\n")
    return (f"Every product of the lab data set (`demdeck lab data`; sources in docs/lab.md) run through its lab "
            f"protocol (`demdeck lab run`): conductivity in a periodic cell {LATERAL} Sauter diameters across at "
            f"2 lb/ft², crush at 4 lb/ft² {CRUSH_LATERAL} across, {common}; Ohio sandstone platens with the "
            f"grains' elastic embedment subtracted from the width; Kozeny–Carman on the whole gap between the "
            f"platens, the layers along them included, as the lab's flow passes them (`flow_basis` pack, docs/lab.md "
            f"\"The flow basis\"); no crushing, no creep, no fluid; "
            f"issue 23 is where this gap is to be closed). Ratio = demdeck / lab. Kept = conductivity at {KEPT_TO_PSI:.0f} psi over "
            f"{KEPT_FROM_PSI:.0f} psi.\n\n")


def main() -> None:
    from demdeck.lab import data

    OUT.mkdir(parents=True, exist_ok=True)
    load_start = os.getloadavg()
    products = [p for p in data.products().itertuples(index=False) if re.search(PRODUCTS, p.product)]
    for test, quantities, lateral in (("conductivity", {"conductivity_md_ft", "permeability_darcy"}, LATERAL),
                                      ("crush", {"fines_fraction", "k_value_psi"}, CRUSH_LATERAL)):
        if test not in TESTS:
            continue
        rows, summary = [], []
        for p in products:
            if not set(data.rows(product=p.product)["quantity"]) & quantities:
                continue
            print(f"{p.product}: {test}", flush=True)
            df = _run(test, p.product, lateral)
            if df is None:
                summary.append([p.product, p.role, "no answer (see the bench's output)", "—", "—"])
                continue
            for r in df.itertuples(index=False):
                rows.append([p.product, p.role, test, r.quantity, _f(r.closure_stress_psi, 6), _f(r.lab_value, 4),
                             _f(r.demdeck_value, 4), _f(r.demdeck_sd, 2), int(r.n_replicates), _f(r.ratio)])
            sheet_rows = df["quantity"].isin(quantities)   # not the derived width
            ratios = df.loc[sheet_rows, "ratio"].dropna()
            span = f"{ratios.min():.2f}-{ratios.max():.2f}" if len(ratios) else "—"
            if test == "crush":
                summary.append([p.product, p.role, span, _k_text(_out(test, p.product)), len(df)])
            else:
                summary.append([p.product, p.role, test, span, _f(kept_fraction(df, "lab_value"), 2),
                                _f(kept_fraction(df, "demdeck_value"), 2), int(sheet_rows.sum())])
        head = (["product", "role", "fines ratio range", "demdeck K (psi)", "lab values"] if test == "crush"
                else ["product", "role", "test", "ratio range", "lab kept", "demdeck kept", "lab values"])
        body = ("" if test == "crush" or PRODUCTS else "## Against the lab\n\n") + _intro(test)
        if PRODUCTS:
            body = f"Products matching `{PRODUCTS}` only.\n\n" + body
        load = "/".join(f"{v:.1f}" for v in load_start) + " at its start, " + "/".join(f"{v:.1f}" for v in os.getloadavg())
        body += (markdown_table(head, summary) + "\n\nEvery lab value:\n\n"
                 + markdown_table(["product", "role", "test", "quantity", "psi", "lab", "demdeck", "sd", "replicates",
                                   "ratio"], rows)
                 + f"\n\nLoad average (1/5/15 min) of the machine during this bench run: {load} at its end (cases "
                   f"found done by an earlier run are not timed here).")
        section = "lab" if test == "conductivity" else f"lab_{test}"
        if PRODUCTS:
            section = f"lab_{test}_{_slug(PRODUCTS)[:40]}"
        knobs = " ".join(f"{k}={v}" for k, v in sorted(os.environ.items()) if k.startswith("BENCH_LAB_")
                         and k != "BENCH_LAB_TESTS")
        write_section(section, body, f"BENCH_LAB_TESTS={test} {knobs + ' ' if knobs else ''}python -m bench lab")


if __name__ == "__main__":
    main()
