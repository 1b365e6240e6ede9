"""`demdeck import`: decks within demdeck's vocabulary become scenes that load; the rest is refused in
one sentence."""

from __future__ import annotations

import tomllib

from lintcli import DATA, demdeck

PACKING = DATA / "tutorials" / "packing" / "in.packing"


def _load(path):
    from demdeck.scene import load_scene

    return load_scene(path).scene


def test_fixed_seed_deck_imports(tmp_path):
    out = tmp_path / "seed.toml"
    proc = demdeck("import", DATA / "seed_proppant_fixed.in", "--out", out)
    assert proc.returncode == 0, proc.stderr
    scene = _load(out)
    assert scene.material.proppant == "ceramic" and scene.material.softening == 1000.0
    assert scene.particles.diameters_m == [1e-5, 1.5e-5] and scene.particles.fractions == [0.3, 0.7]
    assert scene.timestep.dt_s == 1.4e-8
    assert [p.position_m for p in scene.walls.planes] == [-0.00021, 0.00021, -0.00021, 0.00021]
    assert scene.walls.servo.mesh == "cad2" and scene.walls.servo.direction == -1
    assert [s.steps for s in scene.stages] == [1, 340000]
    assert abs(scene.stages[1].closure_stress_pa - 0.5 / (4.2e-4) ** 2) < 1.0
    assert scene.insertion.volume_fraction == 0.3 and scene.gravity_m_s2 == (0.0, 0.0, 0.0)


def test_packing_tutorial_without_its_growth_imports(tmp_path):
    text = PACKING.read_text()
    text = text[:text.index("#calculate grow rate")] + "run 20000\n"
    deck = tmp_path / "in.packing"
    deck.write_text(text)
    (tmp_path / "post").mkdir()
    out = tmp_path / "packing.toml"
    proc = demdeck("import", deck, "--out", out)
    assert proc.returncode == 0, proc.stderr
    scene = _load(out)
    assert scene.material.youngs_modulus_pa == 5e6 and scene.material.poissons_ratio == 0.45
    assert scene.particles.diameters_m == [0.01, 0.016]
    assert scene.insertion.volume_fraction == 0.25 and [s.steps for s in scene.stages] == [1, 20000]
    assert len(scene.walls.planes) == 6
    assert tomllib.loads(out.read_text())["timestep"]["dt_s"] == 1e-5


def test_packing_tutorial_growth_is_refused_in_one_sentence(tmp_path):
    proc = demdeck("import", PACKING, "--out", tmp_path / "p.toml")
    assert proc.returncode == 3
    err = proc.stderr.strip()
    assert len(err.splitlines()) == 1 and "cannot express" in err and "fix adapt" in err
    assert not (tmp_path / "p.toml").exists()


def test_broken_deck_is_refused_until_lint_is_clean(tmp_path):
    proc = demdeck("import", DATA / "seed_proppant.in", "--out", tmp_path / "s.toml")
    assert proc.returncode == 3 and "lint error" in proc.stderr and "Traceback" not in proc.stderr
