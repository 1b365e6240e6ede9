"""Issue 13, the same answer in less time, on tiny real decks (seconds each): stages that end when the
servo has settled (a label / if / jump loop in the deck, both engines), their real ends read from the log
by the tables, the plateaus and the response; a capped stage is unsettled and the run says so; dense
starts by radius growth; the refusals that go with them."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from demdeck import physics, runplan
from demdeck.run.status import run_state
from demdeck.scene.load import load_scene
from demdeck.products.tables import plateaus, stress_table
from demdeck.rundir.markers import stage_ends

from conftest import STUDIES, requires_liggghts, run_cli


def _has_lammps() -> bool:
    try:
        from demdeck.engines.lammps.loader import load

        load()
        return True
    except Exception:  # noqa: BLE001
        return False


requires_lammps = pytest.mark.skipif(not _has_lammps(), reason="the lammps wheel is not installed")

SMOKE = STUDIES / "smoke.toml"
pytestmark = [pytest.mark.engine]


def _run(out, *extra, engine="liggghts", check=True):
    return run_cli("run", SMOKE, "--out", out, "--engine", engine, *extra, check=check)


def _result(out) -> dict:
    return json.loads((out / "result.json").read_text())


@pytest.mark.parametrize("engine", [pytest.param("liggghts", marks=requires_liggghts),
                                    pytest.param("lammps", marks=requires_lammps)])
def test_settling_stage_ends_at_its_real_end_and_everything_reads_it(tmp_path, engine):
    out = tmp_path / engine
    _run(out, engine=engine)
    res = _result(out)
    manifest = json.loads((out / "outputs.json").read_text())
    marks = stage_ends(out)
    end = marks.ends["load"]
    # the deck's loop ended the stage before its cap, and said so in the log
    assert res["status"] == "completed" and res["answer"] == "settled" and res["capped_stages"] == []
    assert end < manifest["total_steps"] and res["steps_completed"] == end
    assert "load" in marks.plateau_from and end - marks.plateau_from["load"] == \
        manifest["stages"][-1]["plateau_steps"]
    # tables: the stage ends at the real end; the plateau window is the deck's plateau
    table = stress_table(out)
    assert int(table[table["stage"] == "load"]["step"].max()) == end
    plate = plateaus(table)
    plate = plate[plate["stage"] == "load"].set_index("wall")
    assert plate.loc["upper", "settled_step"] == marks.plateau_from["load"]
    assert abs(plate.loc["upper", "relative_error"]) < 0.01
    # a settled run is completed, its tables complete, not "interrupted" at step X of the cap
    state = run_state(out)
    assert state.state == "completed" and "interrupted" not in state.detail
    assert res["tables"]["complete"] is True
    # the stage-end dumps were written at the real end, and the response reads them there
    resp = pd.read_csv(out / "response.csv")
    assert list(resp["step"]) == [end] and bool(resp["settled"].iloc[0])
    # the whole cell's: the smoke cell has no core box, and its side walls loosen it (LAMMPS: 0.501)
    assert 0.3 < resp["porosity"].iloc[0] < 0.55
    assert 0 < resp["inertial_number"].iloc[0] < physics.INERTIAL_NUMBER_LIMIT


@requires_liggghts
def test_capped_stage_is_unsettled_and_the_run_says_it_hit_its_cap(tmp_path):
    out = tmp_path / "capped"
    proc = _run(out, "--set", "stages[load].steps=8000")   # the platen is still approaching there
    res = _result(out)
    assert res["capped_stages"] == ["load"] and res["answer"] == "unsettled"
    assert res["unsettled_stages"] == ["load"]
    assert "hit its cap" in proc.stderr
    assert not bool(pd.read_csv(out / "response.csv")["settled"].iloc[0])


@requires_liggghts
def test_duration_stage_and_settled_stage_give_the_same_pack(tmp_path):
    """The smaller variant of the shipped-against-reference check: the smoke scene run to its fixed
    length (until = "duration", today's behaviour) and ending when settled give the same pack porosity
    within 0.01 and the same held stress within 1 %, in fewer steps. (The smoke cell is 5 grains across:
    a core box 2 diameters from every wall would be one grain wide, under products/response.py's
    CORE_MIN_DIAMETERS, so it has none; the core porosity is compared on the full proppant scene,
    BENCHMARKS.md "Time to answer".)"""
    a, b = tmp_path / "duration", tmp_path / "settled"
    _run(a, "--set", 'stages[load].until="duration"')
    _run(b)
    ra, rb = pd.read_csv(a / "response.csv").iloc[0], pd.read_csv(b / "response.csv").iloc[0]
    assert abs(ra["porosity"] - rb["porosity"]) < 0.01
    assert abs(ra["held_stress_pa"] / rb["held_stress_pa"] - 1) < 0.01
    assert _result(b)["steps_completed"] < 0.9 * _result(a)["steps_completed"]


@pytest.mark.parametrize("engine", [pytest.param("liggghts", marks=requires_liggghts),
                                    pytest.param("lammps", marks=requires_lammps)])
def test_grown_dense_start_is_unstressed_and_shortens_the_approach(tmp_path, engine):
    out = tmp_path / engine
    _run(out, "--set", 'insertion.method="grow"', "--set", "insertion.volume_fraction=0.25",
         "--set", "insertion.grow_to_fraction=0.48", engine=engine)
    res = _result(out)
    assert res["status"] == "completed" and res["answer"] == "settled"
    growth = res["growth"]
    assert growth["ok"] and growth["fraction"] < 0.10          # residual platen stress after growth
    assert growth["end_step"] == json.loads((out / "outputs.json").read_text())["growth_end_step"]
    parts = pd.read_csv(out / "post/stage_load_particles.txt", sep=r"\s+", skiprows=9, header=None)
    assert parts[5].max() == pytest.approx(0.0002, rel=1e-3)    # grown back to the scene's radius


GROW = ['insertion.method="grow"', "insertion.volume_fraction=0.25", "insertion.grow_to_fraction=0.48"]


@pytest.mark.parametrize("engine", [pytest.param("liggghts", marks=requires_liggghts),
                                    pytest.param("lammps", marks=requires_lammps)])
def test_grains_grown_under_the_servo_held_platen_shorten_the_approach(tmp_path, engine):
    """walls.servo.grow_hold_fraction: the platen comes down onto the growing pack (held at half the
    seating stress), so the first stage reaches its target in fewer steps; the growth leaves no more than
    that hold on the platen, and the strain's origin (the seating) is still in the first loading stage."""
    runs = {}
    for hold in (None, 0.5):
        out = tmp_path / f"{engine}_{hold}"
        sets = [a for o in GROW + ([f"walls.servo.grow_hold_fraction={hold}"] if hold else [])
                for a in ("--set", o)]
        _run(out, *sets, engine=engine)
        res = _result(out)
        assert res["status"] == "completed" and res["answer"] == "settled"
        z = stress_table(out)
        z = z[z["wall"] == "upper"].set_index("step")["wall_position_m"]
        runs[hold] = res, z, pd.read_csv(out / "response.csv").iloc[0]
    (still, z_still, r_still), (held, z_held, r_held) = runs[None], runs[0.5]
    end = held["growth"]["end_step"]
    assert z_still.loc[:end].max() - z_still.loc[:end].min() < 1e-9          # held still while growing, as before
    assert z_held.loc[:end].iloc[-1] < z_still.loc[:end].iloc[-1] - 1e-4   # >= 0.1 mm come down meanwhile
    assert held["growth"]["ok"] and held["growth"]["fraction"] < 0.5 * 0.1 * 1.5   # about the hold: 5 %
    assert held["steps_completed"] < still["steps_completed"] - 1000
    assert r_held["jammed_gap_m"] == pytest.approx(r_still["jammed_gap_m"], rel=0.03)
    assert abs(r_held["porosity"] - r_still["porosity"]) < 0.02


def test_estimate_takes_the_platens_travel_during_growth_off_the_approach():
    base = load_scene(STUDIES / "proppant_compression.toml").scene
    held = load_scene(STUDIES / "proppant_compression.toml", overrides=["walls.servo.grow_hold_fraction=0.5"]).scene
    dt = runplan.timestep(base)[0]
    still, moving = runplan.approach_steps(base, dt), runplan.approach_steps(held, dt)
    # the platen runs at vel_max while the grains grow and relax: those steps come off the approach
    assert 0 < moving < still and moving == pytest.approx(still - runplan.start_steps(held, dt), abs=1)
    assert runplan.grow_hold_force(base, 1.6e-5) is None
    assert runplan.grow_hold_force(held, 1.6e-5) == pytest.approx(-0.5 * held.response.seating_stress_pa * 1.6e-5)


def test_growth_hold_is_refused_without_growth_naming_the_field():
    proc = run_cli("estimate", SMOKE, "--set", "walls.servo.grow_hold_fraction=0.5", check=False)
    assert proc.returncode != 0 and "Traceback" not in proc.stderr
    assert 'walls.servo.grow_hold_fraction needs insertion.method = "grow"' in proc.stderr
    proc = run_cli("estimate", SMOKE, *[a for o in GROW for a in ("--set", o)],
                   "--set", "walls.servo.grow_hold_fraction=1.0", check=False)
    assert proc.returncode != 0 and "grow_hold_fraction" in proc.stderr and "below 1" in proc.stderr


def test_growth_target_at_jamming_is_refused_naming_the_range():
    scene = load_scene(SMOKE, overrides=['insertion.method="grow"', "insertion.volume_fraction=0.3",
                                         "insertion.grow_to_fraction=0.6"]).scene
    msg = " ".join(runplan.stability_problems(scene))
    assert "grow_to_fraction 0.6 overshoots" in msg and "above volume_fraction (0.3) and below 0.53" in msg


def test_estimate_follows_the_insertion_method_and_settling():
    from demdeck import cost

    ref = load_scene(STUDIES / "proppant_compression_reference.toml").scene
    new = load_scene(STUDIES / "proppant_compression.toml").scene
    e_ref, e_new = cost.estimate(ref), cost.estimate(new)
    assert e_new.loose_steps < e_ref.loose_steps / 3        # the grown start: a short approach
    assert e_new.steps < e_ref.steps / 2 and e_new.cap_steps >= e_new.steps
    assert e_ref.steps == e_ref.cap_steps                    # fixed durations: the plan is the run


def test_settle_window_is_a_few_wave_transits_in_whole_output_intervals():
    scene = load_scene(STUDIES / "proppant_compression.toml").scene
    dt, _ = runplan.timestep(scene)
    stage = scene.stages[1]
    transit = runplan.pack_transit_s(scene, stage.target_stress_pa) / dt
    window = runplan.settle_window_steps(scene, stage, dt)
    assert 100 < transit < 300                          # ~5 us across the 3.7 mm cell, ~170 steps
    assert window % scene.outputs.every_steps == 0 and window >= runplan.SETTLE_TRANSITS * transit


def test_density_scaling_lengthens_the_step_and_is_refused_past_the_quasi_static_limit():
    base = load_scene(STUDIES / "proppant_compression.toml").scene
    scaled = load_scene(STUDIES / "proppant_compression.toml", overrides=["material.density_scaling=4"]).scene
    assert runplan.timestep(scaled)[0] == pytest.approx(2 * runplan.timestep(base)[0])
    heavy = load_scene(STUDIES / "proppant_compression.toml", overrides=["material.density_scaling=16"]).scene
    assert any("inertial number" in p for p in runplan.stability_problems(heavy))


def test_the_predicted_inertial_number_follows_the_servo_gain():
    """A higher kp relaxes the servo faster, so the pack deforms faster: measured at density scaling 4 on the
    shipped scene, kp 4 moved the 4000 and 6000 psi stages 2.5-3x faster than kp 1 (docs/timestep.md "The
    servo's gain and the inertial number"). The prediction once capped kp at 1 and let kp 4 through at I
    three to six times below the measured one; the shipped kp 4 is now refused at density scaling 2."""
    def scene(*over):
        return load_scene(STUDIES / "proppant_compression.toml", overrides=list(over)).scene

    def top(s):
        return max(i for _, i in runplan.predicted_inertial_numbers(s, runplan.timestep(s)[0]))

    kp1, kp4 = scene("walls.servo.kp=1"), scene("walls.servo.kp=4")
    assert top(kp4) / top(kp1) == pytest.approx(2.4, rel=0.05)
    refused = runplan.stability_problems(scene("material.density_scaling=2"))
    assert any("inertial number" in p and "walls.servo.kp (4)" in p for p in refused)
    assert not [p for p in runplan.stability_problems(scene("material.density_scaling=2", "walls.servo.kp=1"))
                if "inertial number" in p]


def test_density_scaling_warns_that_the_strain_origin_moves(tmp_path):
    """Measured at three seeds (docs/tradeoff.md): density scaling 2 raises the jammed gap, the strain's
    origin, by 15 um; render and estimate say so, for a servo-loaded scene only, and still write the deck.
    At the reference servo gain kp 1: the shipped kp 4 is refused at density scaling 2 (the test above)."""
    assert runplan.density_scaling_warnings(load_scene(STUDIES / "proppant_compression.toml").scene) == []
    unloaded = load_scene(SMOKE, overrides=["material.density_scaling=2", 'stages=[{name="fill", steps=100}]']).scene
    assert runplan.density_scaling_warnings(unloaded) == []
    kp1 = ("--set", "walls.servo.kp=1")
    ren = run_cli("render", STUDIES / "proppant_compression.toml", "--set", "material.density_scaling=2", *kp1,
                  "--out", tmp_path / "r", check=True)
    assert "warning: material.density_scaling = 2: " in ren.stderr and "compare strains only" in ren.stderr
    assert (tmp_path / "r" / "in.deck").is_file()
    est = run_cli("estimate", STUDIES / "proppant_compression.toml", "--set", "material.density_scaling=2", *kp1,
                  check=True)
    assert est.stderr.count("warning: material.density_scaling") == 1
    dry = run_cli("sweep", STUDIES / "proppant_sweep.toml", "--out", tmp_path / "s", "--dry-run", "--set",
                  "material.density_scaling=2", *kp1, check=True)   # a sweep: once, with the cases it concerns
    assert dry.stderr.count("warning: material.density_scaling = 2: ") == 1 and "(9 of 9 case(s), the first" in dry.stderr


def test_progress_reads_against_the_predicted_steps_not_the_caps(tmp_path):
    """Settling stages end long before their caps (the proppant scene: ~42k of 215k steps), so the progress
    line counts against the estimate's prediction, and past it shows the step without a time left."""
    from demdeck.engines import runner_for
    from demdeck.engines.prepare import prepare
    from demdeck.run.process import _Progress, begin
    from demdeck.rundir.result import write_run_dir

    prepared = prepare(load_scene(STUDIES / "proppant_compression.toml"), "liggghts")
    run_dir = write_run_dir(prepared, tmp_path / "run")
    _, total, _, prog = begin(runner_for("liggghts"), run_dir, prepared, 1, False)
    expect = prog.against.expect
    assert expect == prepared.estimate.steps < total == prepared.estimate.cap_steps == prog.against.total
    prog.step = expect // 2
    line = prog.line(prog.t0 + 10.0)
    assert f"/~{expect} ( 50.0 %) 10 s, 10 s left" in line
    prog.step = expect + 5
    assert prog.line(prog.t0 + 30.0) == (f"step {expect + 5}, past the ~{expect} predicted "
                                         f"(caps {total}), 30 s")
    # a resumed run's Prepared has no estimate: the one its run directory was laid out with (scene.json)
    from dataclasses import replace

    _, _, _, again = begin(runner_for("liggghts"), run_dir, replace(prepared, estimate=None), 1, False)
    assert again.against == prog.against
    fixed = _Progress(1000, False)                       # fixed-length stages: the total is the answer's
    fixed.step = 250
    assert fixed.line(fixed.t0 + 5.0).startswith("step  250/1000 ( 25.0 %) 5 s, 15 s left")
    fixed.step = 1001
    assert fixed.line(fixed.t0 + 5.0) == "step 1001, past the 1000 planned, 5 s"
    resumed = _Progress(1000, False)                     # resumed at its checkpoint: the rate of this part
    resumed.update(600)
    resumed.update(800)
    assert resumed.line(resumed.t0 + 10.0).startswith("step  800/1000 ( 80.0 %) 10 s, 10 s left")


# ---------------------------------------------------------------- a time step per phase (issue 25 item 3)
PER_PHASE = "timestep.per_phase=true"
ONE_STEP = "timestep.per_phase=false"


def test_a_time_step_per_phase_keeps_each_phase_as_far_below_its_own_stable_step():
    """Each phase at the top stage's margin below its own stress's stable step: the loose phases at the
    seating stress, each loading stage at its closure stress, the top stage at the scene's dt; without
    per_phase, one step for all."""
    one_step = load_scene(STUDIES / "proppant_compression.toml", overrides=[ONE_STEP]).scene
    scene = load_scene(STUDIES / "proppant_compression.toml", overrides=[PER_PHASE]).scene
    dt, tr = runplan.timestep(scene)
    one = runplan.phase_timesteps(one_step, dt)
    assert not one.varies and one.loose == dt and set(one.stages) == {dt} and one.by_phase(["x"]) == {}
    ph = runplan.phase_timesteps(scene, dt)
    top = runplan.loaded_step_limit(scene)["dt_s"]
    margin = dt / top
    seat = scene.response.seating_stress_pa
    assert ph.loose == pytest.approx(margin * runplan.stable_step_at(scene, seat)["dt_s"])
    stages = {s.name: (s.target_stress_pa, d) for s, d in zip(scene.stages, ph.stages)}
    for name, (stress, d) in stages.items():
        if stress is not None:
            assert d == pytest.approx(margin * runplan.stable_step_at(scene, stress)["dt_s"])
    assert stages["fill"][1] == ph.loose                              # before the first closure stress
    assert stages["load_6000psi"][1] == dt                            # the top stage: the scene's step
    # about sigma^(-1/6): 1.76x at the 200 psi seat of a 6000 psi top, 1.20x at 2000 psi
    assert ph.loose / dt == pytest.approx((6000 / 200) ** (1 / 6), rel=0.02)
    assert stages["load_2000psi"][1] / dt == pytest.approx(3 ** (1 / 6), rel=0.02)
    assert ph.seat_fraction == pytest.approx(200 / 2000)
    # the same simulated growth in fewer steps; fewer steps predicted to the answer
    assert runplan.start_steps(scene, dt) < runplan.start_steps(one_step, dt) / 1.6
    assert sum(n for _, n in runplan.predicted_stage_steps(scene, dt)) < \
        sum(n for _, n in runplan.predicted_stage_steps(one_step, dt))
    assert runplan.stability_problems(scene) == []
    shown = run_cli("estimate", STUDIES / "proppant_compression.toml", "--set", PER_PHASE).stdout
    assert "loose 1.76 dt, fill 1.76 dt, load_2000psi 1.2 dt, load_4000psi 1.07 dt, load_6000psi 1 dt" in shown
    assert "time step per phase" not in run_cli("estimate", STUDIES / "proppant_compression.toml", "--set",
                                                ONE_STEP).stdout


def test_a_phase_step_never_passes_the_rules_the_scenes_own_step_is_held_to():
    """A long scene step scaled up for the loose phases stops at the dense-pack bound (half the Rayleigh
    time), not above it."""
    scene = load_scene(STUDIES / "proppant_compression.toml",
                       overrides=[PER_PHASE, "timestep.rayleigh_fraction=0.4"]).scene
    dt, tr = runplan.timestep(scene)
    ph = runplan.phase_timesteps(scene, dt)
    assert ph.loose == pytest.approx(physics.DENSE_PACK_MAX_FRACTION * tr)
    assert all(dt <= d <= physics.DENSE_PACK_MAX_FRACTION * tr for d in ph.stages)


def test_a_crushing_scene_keeps_one_time_step_and_says_so():
    """A scene that crushes runs at its one step whatever timestep.per_phase says, and is told why."""
    sets = ["breakage.enabled=true", "breakage.fines_below_m=0.0002"]
    scene = load_scene(SMOKE, overrides=[*sets, PER_PHASE]).scene
    dt = runplan.timestep(scene)[0]
    assert not runplan.phase_timesteps(scene, dt).varies
    assert runplan.per_phase_warnings(load_scene(SMOKE, overrides=sets).scene) == []
    proc = run_cli("estimate", SMOKE, *[a for o in [*sets, PER_PHASE] for a in ("--set", o)], check=False)
    assert proc.returncode == 0 and "time step per phase" not in proc.stdout
    assert "timestep.per_phase is set, but a scene with breakage.enabled runs the whole deck at its one" in proc.stderr


@pytest.mark.parametrize("engine", [pytest.param("liggghts", marks=requires_liggghts),
                                    pytest.param("lammps", marks=requires_lammps)])
def test_a_time_step_per_phase_runs_fewer_steps_to_the_same_pack_and_times_them_right(tmp_path, engine):
    """The grown smoke scene with and without timestep.per_phase: the deck says each change of step where
    it makes it (growth and approach on the loose step, the stage's own after the approach), the tables'
    time_s follows those changes, and the pack ends where the one-step run's does in fewer steps."""
    runs = {}
    for per_phase in (False, True):
        out = tmp_path / f"{engine}_{per_phase}"
        sets = GROW + ([PER_PHASE] if per_phase else [])
        _run(out, *[a for o in sets for a in ("--set", o)], engine=engine)
        res = _result(out)
        assert res["status"] == "completed" and res["answer"] == "settled"
        runs[per_phase] = out, res, pd.read_csv(out / "response.csv").iloc[0]
    (one, r_one, a_one), (out, res, a) = runs[False], runs[True]
    manifest = json.loads((out / "outputs.json").read_text())
    phases = manifest["phase_dt_s"]
    assert json.loads((one / "outputs.json").read_text())["phase_dt_s"] == {}
    assert phases["load"] == manifest["dt_s"] < phases["fill"] == phases["loose"]
    marks = stage_ends(out)
    approach = next(int(ln.rsplit(" ", 1)[1]) for ln in (out / f"log.{engine}").read_text().splitlines()
                    if ln.startswith("demdeck stage load approach ends at step"))
    assert marks.timesteps == ((0, pytest.approx(phases["loose"], rel=1e-9)),
                               (approach, pytest.approx(phases["load"], rel=1e-9)))
    assert marks.growth_end < approach < marks.ends["load"]
    # simulated time: the loose step up to the switch, the stage's after it
    table = stress_table(out)
    last = table[table["step"] == marks.ends["load"]]["time_s"].iloc[0]
    assert last == pytest.approx(approach * phases["loose"] + (marks.ends["load"] - approach) * phases["load"],
                                 rel=1e-9)
    assert res["steps_completed"] < 0.95 * r_one["steps_completed"]
    assert abs(a["porosity"] - a_one["porosity"]) < 0.01
    assert abs(a["held_stress_pa"] / a_one["held_stress_pa"] - 1) < 0.01
