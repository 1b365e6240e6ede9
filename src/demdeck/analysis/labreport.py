"""The part of `demdeck report` that leads a lab directory's report: the product's lab values and demdeck's
answers (mean ± sample standard deviation over the replicates) on one figure, the ratio table, and what
the comparison means for its test (lab.compare.Comparison.meaning)."""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

from demdeck.figures import pyplot
from demdeck.lab import compare as lab

#: figure axis label per lab quantity, and whether it is drawn on a log axis
AXES = {"conductivity_md_ft": ("conductivity, md·ft", True), "permeability_darcy": ("permeability, darcy", True),
        "fines_fraction": ("fines, mass fraction", False),
        "conductivity_pore_md_ft": ("conductivity (pore-scale), md·ft", True),
        "permeability_pore_darcy": ("permeability (pore-scale), darcy", True),
        lab.WIDTH_QUANTITY: ("pack width, mm", False)}
#: what a figure's caption adds for a lab value that is derived from the sheet's rows, not one of them
DERIVED = {lab.WIDTH_QUANTITY: "; the lab's width is the sheet's conductivity over its permeability at each stress "
                               "(1 md·ft per darcy = 0.3048 mm), with the rounding of both"}


def lab_sections(lab_dir: Path, fig_dir: Path) -> list[tuple[str, str, object]]:
    """The report sections (report.write_report's ("h2"|"p"|"fig", text, payload) tuples) of a lab
    directory, its comparison rebuilt first."""
    comp = lab.compare(lab_dir)
    df = comp.table
    meta = lab.read_meta(lab_dir)
    name = meta["product"]
    kept = comp.kept_text()   # the stress sensitivity: said under the table, before the details
    sections: list[tuple[str, str, object]] = [
        ("h2", f"Against the lab: {name}, {meta['test']} test ({meta['role']} product)", _cells(df)),
        *([("p", kept[0].upper() + kept[1:] + ".", None)] if kept else []),
        ("p", f"One row per lab value of the product ({lab.COMPARISON}); demdeck: the mean over the replicates "
              f"whose stage settled at that closure stress, ± their sample standard deviation; ratio = "
              f"demdeck / lab; {comp.concentration_text()}. {comp.meaning} Sources and test conditions: `demdeck lab data`.", None)]
    if comp.left_out:   # stages that are no answer: the blank cells and the fewer replicates above
        sections.append(("p", "Left out of the comparison as no answer (lab.compare.stage_answers): "
                              + "; ".join(comp.left_out) + ".", None))
    for quantity, (label, log) in AXES.items():
        part = df[df["quantity"] == quantity]
        if len(part):
            path = fig_dir / f"lab_{quantity}.png"
            _figure(part, label, log, f"{name}\n{meta['test']} test: the lab against demdeck", path)
            sections.append(("fig", f"{label} against closure stress: the lab's values (black) and demdeck's "
                                    f"(mean ± sd over the replicates){DERIVED.get(quantity, '')}", path))
    k = df[df["quantity"] == "k_value_psi"]
    if len(k):
        r = k.iloc[0]
        sections.append(("p", f"K-value: lab {r.lab_value:.0f} psi, demdeck "
                         + (f"{r.demdeck_value:.0f} psi" if math.isfinite(r.demdeck_value) else
                            "not determined (no replicate passed 10 % fines within the staircase)") + ".", None))
    return sections


def _cells(df: pd.DataFrame):
    header = ["quantity", "closure psi", "lab", "demdeck", "± sd", "replicates", "ratio"]
    rows = [[r.quantity, "" if pd.isna(r.closure_stress_psi) else f"{r.closure_stress_psi:.0f}", f"{r.lab_value:.4g}",
             _num(r.demdeck_value), _num(r.demdeck_sd), f"{int(r.n_replicates)}", _num(r.ratio, 3)]
            for r in df.itertuples(index=False)]
    return header, rows


def _num(v, digits: int = 4) -> str:
    return "—" if v is None or not math.isfinite(v) else f"{v:.{digits}g}"


def _figure(part: pd.DataFrame, label: str, log: bool, title: str, path: Path) -> None:
    from matplotlib.ticker import FuncFormatter, LogLocator

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    ax.plot(part["closure_stress_psi"], part["lab_value"], "o", color="black", label="lab (data sheet)")
    ok = part[part["n_replicates"] > 0]
    if len(ok):
        ax.errorbar(ok["closure_stress_psi"], ok["demdeck_value"], yerr=ok["demdeck_sd"].fillna(0.0),
                    fmt="s-", color="tab:blue", capsize=3, label="demdeck (mean ± sd)")
    if log:
        ax.set_yscale("log")
        ax.yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 3.0, 5.0)))
        ax.yaxis.set_minor_locator(LogLocator(subs="auto"))
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.yaxis.set_minor_formatter(FuncFormatter(lambda v, _: ""))
    ax.margins(x=0.06, y=0.1)   # the highest and lowest points whole, not cut by the frame
    ax.set_xlabel("closure stress, psi")
    ax.set_ylabel(label)
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="major", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
