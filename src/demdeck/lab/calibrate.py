"""`demdeck lab calibrate`: at most three scene parameters fitted to calibration products' lab values with
CMA-ES (the `cma` library: Hansen's reference implementation), every evaluation a sweep case.

Tests: "conductivity" (ISO 13503-5, lab.protocols.conductivity_scene) fits its conductivity rows; "crush"
(ISO 13503-2, lab.protocols.crush_scene: a fresh pack per stress) its fines_fraction rows, one case per
candidate and lab stress. A fit may take several products of one proppant class at once (the crush test's
size effect shows only across grades: 20/40 and 40/70 together); each product's evaluations run in a folder
of their own (DIR itself for one product, DIR/product_1, DIR/product_2, ... for several).

Every product must have the role `calibration` in the lab data set, and only its rows of the test are read:
the rows come from lab.data.rows(role="calibration", product=...), so a validation product can never enter
a fit (tests/lab/test_calibrate.py). Each parameter is searched on [0, 1] mapped to its range
(PARAMETERS: linearly, or logarithmically for a modulus), each breakage parameter starting at the
proppant's sourced value (scene/materials.py STRENGTHS, in either test, so the first generation does not
crush every grain), the others from the middle of their range; a generation's candidates are the
`[[cases]]` of one study per product run in FOLDER/study (local pool or Slurm, resumable: a case is keyed by
its scene's hash, so a rerun finds its evaluations done).
The objective is the mean squared log ratio over every product's rows, mean((ln(demdeck / lab))^2); a
candidate with no positive value at a lab stress (a case that failed) scores FAILED_OBJECTIVE, and its
evaluation in calibration.json lists those stresses (`unscored_stresses_psi`, per product). A crush pack that
made no fines at all is scored at its resolution instead (products.response.fines_resolution: one fragment of
a mean grain), the most fines it can have made: a zero says "too strong", and CMA-ES learns that side, where
scored FAILED_OBJECTIVE it read the same as a pack crushed whole (its evaluation lists those stresses,
`floored_stresses_psi`). An answer is what the lab comparison takes (sweep.collect's `answer`, lab.compare.stage_answers):
a candidate with a stage that is no answer (its servo did not settle, or its pack kept compacting at held
stress: its value is that of a pack stopped at its cap; or its grains still crushed in the last crush round
allowed: its fines a lower bound) scores FAILED_OBJECTIVE like a failed case, and its
evaluation names those stages (`unsettled_stages`; "PRODUCT: STAGE" when the fit takes several products).
The crush fit's one exception, the mirror of the zero fines: a crush pack with no answer (stopped by its
--timeout, still crushing at max_rounds, drifting) whose fines so far (products.response.fines_so_far, its last
recorded crush round) already pass the lab's is too weak by at least that much, and is scored with them as its
value. Its objective is then a lower bound (the evaluation lists those stresses, `bounded_stresses_psi`), which
tells CMA-ES the side it failed on; such an evaluation is never the fit's best.

A fit may run on top of shipped calibrated sets (`calibration`, `lab calibrate --calibration`): every
candidate's scene keeps their values, calibration.json records them as `base_calibration`, and a set shipped
from it brings them along (scene/materials.py calibrated_values), as a stress corrosion index fitted on the
crush fit's strength must (breakage.weibull.fatigue_factor).

Writes DIR/calibration.json (the best parameters, every evaluation per generation with its objective and its
value at each lab row, the lab rows used, the budget and seed, whether the grains crushed, the date and
demdeck's version) and DIR/calibration.png (the objective per generation) after every generation, so that a
fit stopped part-way keeps what it found: `complete` is false until the budget is spent, and such a file is
no calibrated set (scene/materials.py refuses it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from demdeck.errors import DemError
from demdeck.figures import pyplot
from demdeck.lab.protocols import CRUSH_STAGE


@dataclass(frozen=True)
class Parameter:
    path: str            # the scene path the value is set at
    lo: float
    hi: float
    log: bool            # searched on a log scale
    why: str             # the range and where it comes from

    def value(self, u: float) -> float:
        u = min(max(u, 0.0), 1.0)
        if self.log:
            return float(math.exp(math.log(self.lo) + u * (math.log(self.hi) - math.log(self.lo))))
        return float(self.lo + u * (self.hi - self.lo))

    def position(self, v: float) -> float:
        """Where `v` lies on the search's [0, 1] (value's inverse; outside [0, 1] beyond the bounds)."""
        if self.log:
            return math.log(v / self.lo) / math.log(self.hi / self.lo)
        return (v - self.lo) / (self.hi - self.lo)


#: the parameters a fit may vary, with the ranges searched: search bounds chosen wide on purpose (a fit, not a
#: prior), not data; a fitted value is sourced by the calibration that found it (calibration.json)
PARAMETERS = {
    "friction": Parameter("material.friction", 0.1, 1.0, False,
                          "grain-grain sliding friction, searched over 0.1-1.0 (bounds chosen, not data)"),
    "restitution": Parameter("material.restitution", 0.1, 0.9, False, "normal coefficient of restitution"),
    "youngs_modulus_pa": Parameter("material.youngs_modulus_pa", 1e9, 4e11, True,
                                   "grain Young's modulus, searched over 1-400 GPa on a log scale (bounds chosen, not data)"),
    "characteristic_strength_pa": Parameter("breakage.characteristic_strength_pa", 1e6, 1e9, True,
                                            "Weibull characteristic grain strength sigma0 (crush test)"),
    "weibull_modulus": Parameter("breakage.weibull_modulus", 1.5, 12.0, False, "Weibull modulus m (crush test)"),
    "size_exponent": Parameter("breakage.size_exponent", 0.0, 3.0, False,
                               "the exponent k of d / d0 in the Weibull hazard, searched over 0 (no size effect) "
                               "to 3 (McDowell & Bolton's volume scaling, the default): a crush fit over several "
                               "grades (bounds chosen, not data)"),
    "coat_retained_fraction": Parameter("breakage.coat_retained_fraction", 0.0, 1.0, False,
                                        "the probability a resin coat holds a sub-sieve fragment of a crushed grain "
                                        "(crush test of a coated product), searched over its admissible 0-1: the "
                                        "fines are most sensitive to it (docs/breakage.md), its default 0.5 is a "
                                        "placeholder"),
    "stress_corrosion_index": Parameter("breakage.stress_corrosion_index", 11.0, 100.0, True,
                                        "the exponent n of slow crack growth, by which grains weaken over the "
                                        "conductivity test's 50-hour holds (static fatigue, conductivity with "
                                        "--crushing), searched over 11-100 on a log scale: the range reviewed by "
                                        "Freiman (J. Geophys. Res. 89(B6):4072, 1984), 11 for some binary "
                                        "glasses to over 100 for some polycrystalline ceramics"),
}
#: breakage parameters that act only over the conductivity test's long holds (the crush test holds the
#: strength's own 2 minutes: breakage.weibull.STRENGTH_HOLD_S)
CONDUCTIVITY_ONLY = ("stress_corrosion_index",)
#: what a crush fit may vary: the breakage parameters that act in the crush test
CRUSH_PARAMETERS = tuple(n for n, p in PARAMETERS.items()
                         if p.path.startswith("breakage.") and n not in CONDUCTIVITY_ONLY)
MAX_PARAMETERS = 3
#: CMA-ES's first step on the parameters' [0, 1] scale (`lab calibrate --step`), and the steps allowed: a third of
#: a range explores it, a tenth refines around a start (--start)
STEP, STEP_RANGE = 0.3, (0.01, 0.5)
#: the objective of a candidate that gives no value at some lab stress (a stage that did not settle)
FAILED_OBJECTIVE = 100.0
CALIBRATION_JSON, FIGURE = "calibration.json", "calibration.png"


def parse_params(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in PARAMETERS]
    if unknown or not 1 <= len(names) <= MAX_PARAMETERS or len(set(names)) != len(names):
        raise DemError(f"--params must name 1 to {MAX_PARAMETERS} different parameters of: "
                       f"{', '.join(PARAMETERS)} (got {text!r})")
    return names


#: the lab quantity each test's fit scores
QUANTITY = {"conductivity": "conductivity_md_ft", "crush": "fines_fraction"}
#: whether each test's candidate is one pack taken through every stress (a staircase: a stage without an
#: answer fails the whole candidate, for every stage after it starts from that pack), or a fresh pack per
#: stress, one case each (a stress without an answer leaves only its own row unscored, objective, or
#: scored on its bound, CaseValues.too_weak)
STAIRCASE = {"conductivity": True, "crush": False}
#: the key of the closure stress a crush case sets, on its stage lab.protocols.CRUSH_STAGE
CRUSH_STRESS_KEY = f"stages[{CRUSH_STAGE}].closure_stress_psi"


def calibration_rows(product: str, test: str) -> pd.DataFrame:
    """The lab rows a fit of `product` reads: its calibration rows of the test's quantities at the stresses
    the protocol reaches (conductivity: up to MAX_CONDUCTIVITY_PSI), and nothing else. One sentence if the
    product is a validation product."""
    from demdeck.lab import data
    from demdeck.lab.compare import MAX_CONDUCTIVITY_PSI, TEST_QUANTITIES

    if test not in QUANTITY:
        raise DemError(f"--test must be one of {', '.join(QUANTITY)} (got {test!r})")
    role = data.rows(product=product)["role"].iloc[0]
    if role != "calibration":
        raise DemError(f"{product} is a {role} product: a fit never reads validation rows; calibrate on a "
                       f"calibration product (`demdeck lab data` lists the roles)")
    rows = data.rows(role="calibration", product=product)
    rows = rows[rows["quantity"].isin(TEST_QUANTITIES[test]) & rows["closure_stress_psi"].notna()]
    if test == "conductivity":   # a stress the staircase does not reach would fail every candidate
        rows = rows[rows["closure_stress_psi"] <= MAX_CONDUCTIVITY_PSI]
    if rows.empty:
        raise DemError(f"{product} has no {test} rows to fit")
    return rows


def fit_rows(products: list[str], test: str) -> pd.DataFrame:
    """The rows of every product a fit reads (calibration_rows of each, in the given order); one sentence for
    a product named twice or products of different proppant classes (a fit calibrates one class)."""
    from demdeck.lab.compare import product as lab_product

    if not products or len(set(products)) != len(products):
        raise DemError(f"--product must name each calibration product once (got {', '.join(products) or 'none'})")
    rows = pd.concat([calibration_rows(p, test) for p in products], ignore_index=True)
    classes = {p: lab_product(p)["material"] for p in products}
    if len(set(classes.values())) > 1:
        raise DemError("--product must name products of one proppant class (a fit calibrates one class; got "
                       + ", ".join(f"{p}: {c}" for p, c in classes.items()) + ")")
    return rows


def unscored_stresses(values: dict[float, float], rows: pd.DataFrame, quantity: str) -> list[float]:
    """The lab stresses of `quantity` at which a candidate has no settled positive value (it then scores
    FAILED_OBJECTIVE): what calibration.json records for each evaluation."""
    stresses = [float(s) for s in rows.loc[rows["quantity"] == quantity, "closure_stress_psi"]]
    return [s for s in stresses if not (values.get(s, math.nan) > 0 and math.isfinite(values[s]))]


def _log_terms(values: dict[float, float], rows: pd.DataFrame, quantity: str) -> list[float] | None:
    """(ln(demdeck / lab))^2 per row of `quantity`; None where a stress has no value (or there is no row)."""
    mine = rows[rows["quantity"] == quantity]
    if not len(mine) or unscored_stresses(values, rows, quantity):
        return None
    return [math.log(values[float(r.closure_stress_psi)] / float(r.value)) ** 2 for r in mine.itertuples(index=False)]


def objective(values: dict[str, dict[float, float]], rows: pd.DataFrame, quantity: str) -> float:
    """mean((ln(demdeck / lab))^2) over the rows of `quantity` of every product in `rows`, `values` one
    candidate's {product: {stress: value}}; FAILED_OBJECTIVE if one product has no value at one of its
    stresses."""
    terms: list[float] = []
    for name, g in rows.groupby("product", sort=False):
        mine = _log_terms(values.get(name, {}), g, quantity)
        if not mine:
            return FAILED_OBJECTIVE
        terms += mine
    return sum(terms) / len(terms) if terms else FAILED_OBJECTIVE


@dataclass(frozen=True)
class CaseValues:
    """One candidate's answers for one product: its value of the fit's quantity per closure stress at its
    answered stages, the stages that are no answer (lab.compare.stage_answers), per stress of a crush
    pack the least fines it can report (products.response.fines_resolution), and per crush stress without an
    answer the fines so far (products.response.fines_so_far: a lower bound)."""
    values: dict[float, float]
    unanswered: list[str]
    resolution: dict[float, float]
    bounds: dict[float, float] = field(default_factory=dict)

    def too_weak(self, lab: dict[float, float]) -> dict[float, float]:
        """The stresses without an answer whose fines so far already pass the lab's `lab` {stress: value},
        with those fines (the objective reads them: too weak by at least that much)."""
        return {s: b for s, b in self.bounds.items() if s not in self.values and s in lab and b > lab[s]}

    def scored(self) -> dict[float, float]:
        """The values the objective reads: a crush pack's zero fines at its resolution (the most it can
        have made), every other value as it is."""
        return {s: self.resolution.get(s, v) if v == 0 else v for s, v in self.values.items()}

    def floored(self) -> list[float]:
        """The stresses scored at their resolution (calibration.json `floored_stresses_psi`)."""
        return [s for s, v in self.values.items() if v == 0 and s in self.resolution]


NO_VALUES = CaseValues({}, [], {})


def _case_values(study_dir: Path, quantity: str, keys: list[str], replicates: int = 1) -> dict[tuple, CaseValues]:
    """Each candidate's CaseValues, keyed by its values of the scene paths `keys`, in that order: at each
    stress the mean over its `replicates` insertion seeds, and a value only where every one of them answered
    (a replicate that failed or is no answer leaves the stress unscored; its stages are the candidate's
    `unanswered`)."""
    from demdeck.lab.compare import stage_answers
    from demdeck.products.response import fines_resolution
    from demdeck.sweep.state import CASES_DIR

    resp, left_out = stage_answers(study_dir)
    out: dict[tuple, CaseValues] = {}
    for key, g in (resp.groupby(keys) if len(resp) else ()):
        key = key if isinstance(key, tuple) else (key,)
        values, resolution = {}, {}
        for s, at in g[g["answer"]].groupby("closure_stress_psi"):
            if at["case_id"].nunique() < replicates:
                continue
            values[float(s)] = float(at[quantity].astype(float).mean())
            if quantity == QUANTITY["crush"]:
                r = [fines_resolution(Path(study_dir) / CASES_DIR / str(cid)) for cid in at["case_id"]]
                if min(r) > 0:
                    resolution[float(s)] = sum(r) / len(r)
        out[tuple(round(float(k), 12) for k in key)] = CaseValues(
            values, [s for cid in dict.fromkeys(g["case_id"]) for s in left_out.get(str(cid), ([], ""))[0]], resolution)
    if quantity == QUANTITY["crush"]:
        done = resp[resp["answer"] & (resp["stage"] == CRUSH_STAGE)] if len(resp) else None
        answered = {} if done is None else dict(zip(done["case_id"].astype(str), done[quantity].astype(float)))
        _add_bounds(out, Path(study_dir), keys, answered, replicates)
    return out


def _add_bounds(out: dict[tuple, CaseValues], study_dir: Path, keys: list[str], answered: dict[str, float],
                replicates: int) -> None:
    """Into `out`, each crush candidate's lower bound on its fines where a stress has no value: the mean over
    its `replicates` cases at that stress (those of the study last run, study.json) of each one's answer
    (`answered`: {case id: fines}) or, for a case with none (failed, e.g. by its --timeout, or no answer),
    its fines so far; keyed by the cases' values of `keys` as _case_values keys them. None where a case has
    neither."""
    from demdeck.products.response import fines_so_far
    from demdeck.sweep.state import CASES_DIR, read_study_dir

    lower: dict[tuple, dict[float, list[float | None]]] = {}
    for case in read_study_dir(study_dir)["cases"]:
        params, cid = case.get("params", {}), str(case["case_id"])
        try:
            key = tuple(round(float(params[k]), 12) for k in keys)
            stress = float(params[CRUSH_STRESS_KEY])
        except (KeyError, TypeError, ValueError):
            continue   # not a crush candidate's case
        if stress in out.get(key, NO_VALUES).values:
            continue
        value = answered[cid] if cid in answered else fines_so_far(Path(study_dir) / CASES_DIR / cid).get(CRUSH_STAGE)
        lower.setdefault(key, {}).setdefault(stress, []).append(value)
    for key, per in lower.items():
        have = out.get(key, NO_VALUES)
        bounds = {s: sum(v) / len(v) for s, v in per.items() if len(v) >= replicates and None not in v}
        if bounds:
            out[key] = CaseValues(have.values, have.unanswered, have.resolution, {**have.bounds, **bounds})


def calibrate(products: list[str], test: str, names: list[str], out: Path, run_generation, *, budget: int,
              lateral_grains: int, engine: str, crushing: bool = False, seed: int = 1, replicates: int = 1,
              calibration: tuple[str, ...] | None = None, refit_base: bool = False, start: str | None = None,
              step: float | None = None, log=print) -> dict:
    """Fit `names` to the calibration rows of `products` (one proppant class) in `test` ("conductivity" or
    "crush"); `run_generation(study_file, study_dir)` runs a study (cli: run_study with the sweep options).
    `crushing`: the conductivity scene's grains crush (lab.protocols.conductivity_scene), which a breakage
    parameter needs (the crush test's grains always crush). `replicates`: insertion seeds per candidate (and
    crush stress), its value the mean over them (_case_values). `calibration`: shipped calibrated sets every
    candidate's scene keeps (`material.calibration`: the fit's base, recorded as `base_calibration`; a set
    shipped from this fit brings them along, scene/materials.py calibrated_values); none of them may fit one
    of `names` unless `refit_base`: then the fit's value replaces the base's (recorded as `refitted_base`, and
    the shipped set's own value wins over its base's). `start`: a shipped calibrated set that gives each of
    `names`, where the search starts (a refit from where an earlier fit stopped; default: _start, each breakage
    parameter at the class's sourced value, any other mid-range); `step`: CMA-ES's first step on the parameters' [0, 1] scale (None:
    STEP). Returns what calibration.json holds."""
    from datetime import datetime, timezone

    import cma

    from demdeck import __version__

    from demdeck.fsutil import write_bytes_atomic, write_json_atomic
    from demdeck.lab.compare import (SCENE_TOML, STUDY_DIR, calibration_size_warnings, check_crush_lateral,
                                     check_replicates, product as lab_product)
    from demdeck.lab.protocols import set_crushes
    from demdeck.outdir import claim_dir

    if test not in QUANTITY:
        raise DemError(f"--test must be one of {', '.join(QUANTITY)} (got {test!r})")
    if crushing and test != "conductivity":
        raise DemError(f"--crushing is a switch of the conductivity test (the {test} test's grains always crush)")
    if not 2 <= budget <= 1000:
        raise DemError(f"--budget must be a whole number of evaluations from 2 to 1000 (got {budget})")
    if test == "crush":
        check_crush_lateral(lateral_grains)
    check_replicates(replicates)
    step = STEP if step is None else step
    if not STEP_RANGE[0] <= step <= STEP_RANGE[1]:
        raise DemError(f"--step must be from {STEP_RANGE[0]:g} to {STEP_RANGE[1]:g} of each parameter's range "
                       f"(got {step:g})")
    base, refitted = _base(calibration, names, refit_base)
    # a base set fitted crushing crushes the conductivity scene as --crushing does (lab.protocols.set_crushes,
    # the rule the protocol and lab run follow), so calibration.json and its set say so too
    crushing = crushing or (test == "conductivity" and set_crushes(base or None))
    inert = [n for n in names if n not in CRUSH_PARAMETERS] if test == "crush" else \
        [n for n in names if PARAMETERS[n].path.startswith("breakage.") and not crushing]
    if inert:
        raise DemError(f"--params {', '.join(inert)} " + (
            f"does not act in the crush test: its fit varies only {', '.join(CRUSH_PARAMETERS)} (a stress "
            "corrosion index acts over the conductivity test's 50-hour holds: --test conductivity --crushing)"
            if test == "crush" else "act only where grains crush: add --crushing"))
    rows = fit_rows(products, test)
    quantity = QUANTITY[test]
    infos = [lab_product(p) for p in products]
    material = infos[0]["material"]
    x0 = _start_at(start, names, material) if start is not None else _start(names, material)
    for w in calibration_size_warnings(base or None, lateral_grains):   # a base set fitted on another width
        log(f"demdeck: warning: {w}")
    for n, name in refitted.items():
        log(f"calibrate: --refit-base: {n} is fitted anew, each candidate's value in place of calibrated set "
            f"{name}'s; the set shipped from this fit keeps that set's other values")
    out = claim_dir(Path(out), "calibration", product=" + ".join(products))
    folders = [out] if len(products) == 1 else [out / f"product_{k + 1}" for k in range(len(products))]
    texts = []
    for info, folder in zip(infos, folders):
        folder.mkdir(exist_ok=True)
        texts.append(_scene_text(test, info, rows[rows["product"] == info["product"]], lateral_grains, crushing,
                                 base or None))
        write_bytes_atomic(folder / SCENE_TOML, texts[-1].encode())
    params = [PARAMETERS[n] for n in names]
    popsize = max(2, min(budget, 4 + int(3 * math.log(len(names)))))
    if len(names) == 1:   # cma needs two dimensions: a silent second one that changes nothing
        x0 = x0 + [0.5]
    es = cma.CMAEvolutionStrategy(x0, step, {"bounds": [0.0, 1.0], "popsize": popsize, "seed": seed,
                                            "maxfevals": budget, "verbose": -9})
    fixed = {"product": products[0]} if len(products) == 1 else {"products": products}
    fixed |= {"proppant": infos[0]["material"], "test": test, "quantity": quantity,
              "objective": "mean((ln(demdeck/lab))^2)",
              "parameters": {n: {"path": PARAMETERS[n].path, "range": [PARAMETERS[n].lo, PARAMETERS[n].hi],
                                 "log": PARAMETERS[n].log, "why": PARAMETERS[n].why} for n in names},
              "rows_used": rows[["product", "quantity", "closure_stress_psi", "value", "role"]].to_dict("records"),
              "budget": budget, "popsize": popsize, "seed": seed, "step": step, "replicates": replicates,
              "lateral_grains": lateral_grains,
              "crushing": crushing or test == "crush", "engine": engine, "demdeck_version": __version__,
              **({"base_calibration": list(base)} if base else {}),
              **({"start_calibration": start} if start is not None else {}),
              **({"refitted_base": refitted} if refitted else {})}
    lab = {name: dict(zip(map(float, g["closure_stress_psi"]), map(float, g["value"])))
           for name, g in rows[rows["quantity"] == quantity].groupby("product")}   # {product: {stress: value}}
    history, done = [], 0
    while done < budget:
        xs = es.ask()[: budget - done]
        candidates = [{p.path: p.value(x[i]) for i, p in enumerate(params)} for x in xs]
        got = [{} for _ in xs]          # per candidate: {product: CaseValues}
        for info, folder, text in zip(infos, folders, texts):
            settings = [_with_step(c, text) for c in candidates]
            study = folder / f"generation_{len(history)}.toml"
            write_bytes_atomic(study, _study_text(settings, engine, _stresses(test, rows, info), replicates).encode())
            run_generation(study, folder / STUDY_DIR)
            # keyed in the order of `params` on both sides (PARAMETERS' order is not --params' order)
            values = _case_values(folder / STUDY_DIR, quantity, [p.path for p in params], replicates)
            for g, c in zip(got, candidates):
                g[info["product"]] = values.get(tuple(round(c[p.path], 12) for p in params), NO_VALUES)
        bad = [[st if len(products) == 1 else f"{name}: {st}" for name, v in g.items() for st in v.unanswered]
               for g in got]   # per candidate: its stages that are no answer
        weak = [{name: v.too_weak(lab.get(name, {})) for name, v in g.items()} for g in got]
        scored = [{name: v.scored() | w[name] for name, v in g.items()} for g, w in zip(got, weak)]
        # an unsettled candidate is no answer: penalised like a failed one, so CMA-ES is never rewarded for it;
        # but a crush pack too weak already (CaseValues.too_weak) is scored on its bound: a stress it leaves
        # without a value still fails it (objective)
        fs = [FAILED_OBJECTIVE if b and STAIRCASE[test] else objective(g, rows, quantity)
              for g, b in zip(scored, bad)]
        done += len(xs)
        history.append({"generation": len(history), "evaluations": [
            {"params": {n: c[PARAMETERS[n].path] for n in names}, "objective": f,
             "unscored_stresses_psi": _unscored(sc, rows, quantity, products),
             "floored_stresses_psi": _per_product({name: v.floored() for name, v in g.items()}, products),
             "bounded_stresses_psi": _per_product({name: sorted(w[name]) for name in g}, products),
             "values": _values({name: v.values for name, v in g.items()}, rows, quantity), "unsettled_stages": b}
            for c, f, g, sc, b, w in zip(candidates, fs, got, scored, bad, weak)]})
        if len(xs) == popsize:
            es.tell(xs, fs)
        unsettled = sum(1 for b, f in zip(bad, fs) if b and f >= FAILED_OBJECTIVE)
        bounded = sum(1 for w in weak if any(w.values()))
        log(f"calibrate: generation {len(history) - 1}: best objective {min(fs):.4g} of {len(fs)} evaluation(s)"
            + (f"; {unsettled} unsettled (a stage did not settle, kept compacting at held stress or still "
               f"crushed in its last crush round), scored "
               f"{FAILED_OBJECTIVE:g} like a failed case" if unsettled else "")
            + (f"; {bounded} too weak already (fines so far above the lab's), scored on that lower bound"
               if bounded else ""))
        # written after every generation, so a fit stopped part-way keeps what it found ("complete": false)
        result = {**fixed, "history": history, "complete": done >= budget,
                  "best": best_evaluation(history),
                  "date": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")}
        write_json_atomic(out / CALIBRATION_JSON, result)
        _figure(history, out / FIGURE, " + ".join(products))
    return result


def best_evaluation(history: list[dict]) -> dict:
    """The evaluation of least objective, of those whose objective is a value, not a lower bound
    (`bounded_stresses_psi`); of all when every one is bounded."""
    every = [e for g in history for e in g["evaluations"]]
    valued = [e for e in every if not e.get("bounded_stresses_psi")]
    return min(valued or every, key=lambda e: e["objective"])


def fit_products(calibration: dict) -> list[str]:
    """The products a calibration.json was fitted on (one: "product", several: "products")."""
    return list(calibration.get("products") or [calibration["product"]])


def _unscored(values: dict, rows: pd.DataFrame, quantity: str, products: list[str]) -> list[float] | dict:
    """What calibration.json records of a candidate's missing values: the stresses (one product) or, per
    product, those of each product that misses one (several)."""
    return _per_product({p: unscored_stresses(values.get(p, {}), rows[rows["product"] == p], quantity)
                         for p in products}, products)


def _per_product(per: dict[str, list[float]], products: list[str]) -> list[float] | dict:
    """calibration.json's form of a list of stresses per product: the list (one product), or the products
    that have one (several)."""
    return per.get(products[0], []) if len(products) == 1 else {p: s for p, s in per.items() if s}


def _values(values: dict, rows: pd.DataFrame, quantity: str) -> list[dict]:
    """A candidate's demdeck value at each lab row it is scored on (None where it has none): what
    calibration.json records beside its objective, so a fit's rows read as demdeck / lab."""
    out = []
    for r in rows[rows["quantity"] == quantity].itertuples(index=False):
        v = values.get(r.product, {}).get(float(r.closure_stress_psi), math.nan)
        out.append({"product": r.product, "closure_stress_psi": float(r.closure_stress_psi), "lab": float(r.value),
                    "demdeck": v if math.isfinite(v) else None})
    return out


def _base(calibration: tuple[str, ...] | None, names: list[str], refit: bool = False
          ) -> tuple[tuple[str, ...], dict[str, str]]:
    """The fit's base sets (--calibration), checked: shipped names, none fitting a parameter of the fit unless
    `refit` (--refit-base); and {parameter: the base set whose value of it the fit replaces}."""
    from demdeck.lab.protocols import check_calibration
    from demdeck.scene.materials import fitted_by

    sets = check_calibration(calibration or None, "--calibration", DemError)
    refitted: dict[str, str] = {}
    for name in sets:
        both = {n: by for n in names if (by := fitted_by(name, PARAMETERS[n].path))}
        if both and not refit:
            raise DemError(f"--params {', '.join(both)} is fitted by --calibration {name} already: fit it without "
                           f"that set, leave it out of --params, or fit it anew on that set with --refit-base")
        refitted |= both
    return sets, refitted


def _scene_text(test: str, info: dict, rows: pd.DataFrame, lateral_grains: int, crushing: bool,
                calibration: tuple[str, ...] | None = None) -> str:
    """The base scene of a product's evaluations: the conductivity scene, or one crush sample at the
    product's top lab stress (its time step the one that stress allows; each case sets its own stress),
    with the fit's base sets (`calibration`)."""
    from demdeck.lab.compare import protocol_text
    from demdeck.lab.protocols import crush_scene

    if test == "conductivity":
        return protocol_text(test, info, lateral_grains, crushing=crushing, calibration=calibration)
    return crush_scene(info["material"], info["grade"], float(rows["closure_stress_psi"].max()), lateral_grains,
                       calibration=calibration).toml


def _stresses(test: str, rows: pd.DataFrame, info: dict) -> list[float]:
    """The closure stresses a crush candidate runs at, one fresh pack each (the product's rows'); none for
    conductivity (one case runs the whole staircase)."""
    if STAIRCASE[test]:
        return []
    return sorted({float(s) for s in rows.loc[rows["product"] == info["product"], "closure_stress_psi"]})


def _start(names: list[str], proppant: str) -> list[float]:
    """The search's start on [0, 1]: each sourced breakage parameter at the proppant's value
    (scene/materials.py STRENGTHS; the size exponent at its default 3), kept inside [0.1, 0.9]; every other
    parameter (a contact's, the stress corrosion index) mid-range. In the conductivity test too: mid-range is
    32 MPa, and 44 MPa crushed a 4-across bauxite 20/40 pack of 160 grains to 695 bodies at 2000 psi."""
    from demdeck.breakage.weibull import COAT_RETAINED
    from demdeck.scene.materials import STRENGTHS

    st = STRENGTHS[proppant]
    sourced = {"characteristic_strength_pa": st.characteristic_strength_pa, "weibull_modulus": st.weibull_modulus,
               "size_exponent": st.size_exponent, "coat_retained_fraction": COAT_RETAINED[proppant]}
    return [min(max(PARAMETERS[n].position(sourced[n]), 0.1), 0.9) if n in sourced else 0.5 for n in names]


def _start_at(name: str, names: list[str], proppant: str) -> list[float]:
    """The search's start on [0, 1] at the values the shipped calibrated set `name` gives (`--start`; its own
    fitted values and those it brings from its base sets, materials.calibrated_values): a set of the products'
    class that gives each of `names`; DemError naming --start otherwise."""
    from demdeck.lab.protocols import check_calibration
    from demdeck.scene.materials import calibrated_values

    fitted_on, values = calibrated_values(check_calibration(name, "--start", DemError)[0])
    if fitted_on != proppant:
        raise DemError(f"--start {name} was fitted on {fitted_on}, not the products' {proppant}")
    gives = [n for n, p in PARAMETERS.items() if p.path in values]
    missing = [n for n in names if n not in gives]
    if missing:
        raise DemError(f"--start {name} does not give {', '.join(missing)}: a fit starts from a set that gives "
                       f"each of --params (it gives {', '.join(gives)})")
    return [min(max(PARAMETERS[n].position(float(values[PARAMETERS[n].path])), 0.0), 1.0) for n in names]


def _with_step(setting: dict, scene_text: str) -> dict:
    """A candidate's case: its parameters and the time-step fraction the protocol gives the scene with them
    (lab.protocols.step_fraction: a softer or lighter grain moves the loaded pack's stable step, and the
    sweep refuses a case past it)."""
    from demdeck.lab.protocols import settings_step_fraction
    from demdeck.scene.overrides import split_key

    settings = [(split_key(key), value) for key, value in setting.items()]
    return setting | {"timestep.rayleigh_fraction": settings_step_fraction(scene_text, settings=settings)}


def _study_text(settings: list[dict], engine: str, stresses: list[float] = (), replicates: int = 1) -> str:
    """One generation's study: a case per candidate, or per candidate and crush stress, at `replicates`
    insertion seeds each (one: the scene's own, so a fit's cases keep their ids)."""
    from demdeck.lab.compare import SCENE_TOML

    cases = [s | {CRUSH_STRESS_KEY: v} for s in settings for v in stresses] if stresses else settings
    cases = "".join("\n[[cases]]\n" + "".join(f'"{k}" = {v!r}\n' for k, v in s.items()) for s in cases)
    return (f'# demdeck lab calibrate: one generation of candidates\nname = "calibration"\nbase = "{SCENE_TOML}"\n'
            f'engine = "{engine}"\n' + (f"replicates = {replicates}\n" if replicates > 1 else "") + "\n[sweep]\n" + cases)


def _figure(history: list[dict], path: Path, product: str) -> None:
    """The objective of every evaluation per generation (whole generations on the x axis, a generation's
    evaluations spread about it in their order): scored ones as
    dots, those scored at a crush pack's resolution (no fines) as open circles, those scored on their fines so
    far (too weak: a lower bound) as triangles, failed or unsettled ones as crosses at FAILED_OBJECTIVE; the
    best so far as a line. The products go on lines of their own."""
    from matplotlib.ticker import MaxNLocator

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    scored, floored, bounded, failed = ("scored", "no fines: at the pack's resolution",
                                        "too weak: fines so far (a lower bound)",
                                        f"failed or no answer (scored {FAILED_OBJECTIVE:g})")
    kinds = {scored: dict(marker="o", color="tab:gray", alpha=0.7, linestyle="none"),
             floored: dict(marker="o", markerfacecolor="none", color="tab:orange", linestyle="none"),
             bounded: dict(marker="^", markerfacecolor="none", color="tab:purple", linestyle="none"),
             failed: dict(marker="x", color="tab:red", linestyle="none")}
    points: dict[str, tuple[list, list]] = {k: ([], []) for k in kinds}
    for g in history:
        n = len(g["evaluations"])
        for i, e in enumerate(g["evaluations"]):
            kind = (failed if e["objective"] >= FAILED_OBJECTIVE else bounded if e.get("bounded_stresses_psi") else
                    floored if e.get("floored_stresses_psi") else scored)
            # spread a generation's evaluations a little along x, so that equal objectives stay countable
            points[kind][0].append(g["generation"] + 0.25 * (i - (n - 1) / 2) / max(n - 1, 1))
            points[kind][1].append(e["objective"])
    for kind, (x, y) in points.items():
        if x:
            ax.plot(x, y, label=kind, **kinds[kind])
    best = [best_evaluation(history[: k + 1])["objective"] for k in range(len(history))]
    ax.plot(range(len(best)), best, "-", color="tab:blue", label="best so far")
    ax.set_yscale("log")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("generation")
    ax.set_ylabel("mean (ln(demdeck / lab))²")
    ax.set_title("CMA-ES calibration on\n" + product.replace(" + ", "\n"), fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
