"""Hostile scenes: no value in any scene field can add an engine command or a line to a rendered deck.

Decks are code (LIGGGHTS and LAMMPS run `shell`, `python`, `include`, `variable ... python`, and expand
`${...}`, `$x` and `v_` references). Every leaf of every shipped scene (names, numbers, literals, list
entries) is replaced by hostile values: strings with newlines, `&`, `$`, `#`, `${...}`, `v_`, quotes,
Unicode, numbers written as strings (padded, with underscores, Unicode digits, `nan`), wrong types. A
value is either refused (SceneError, RenderError, UnsupportedFeature: `refused`) or accepted; an
accepted value must give

1. a deck whose every line is blank, a comment, or starts with a command word of the engine's own
   templates (never shell/python/include/jump/label/next/print), with no `$` except the processor-grid
   line, no `#` after the first column, no quotes, no `&` continuation, no control or non-ASCII
   characters; and
2. exactly the deck (every file, byte for byte) of the *typed* value it was read as: the same field
   set to `scene.model_dump()`'s value in a clean scene. So a string can do nothing its number or
   name cannot, and with the base value's meaning the deck equals the clean deck line for line.

Mesh and positions files: user paths never reach a deck (the mesh is copied under a fixed name) and
cannot leave the scene's directory tree or the project unless the scene says `allow_external_files`.
`bench/reliability.py` runs `hostile_cases()` with a fixed seed and counts them.
"""

from __future__ import annotations

import copy
import importlib
import json
import os
import random
import re
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from demdeck.engines.prepare import prepare
from demdeck.rundir.deck import TEMPLATES, Word, Words, environment, render
from demdeck.errors import DemError, RenderError, SceneError, UnsupportedFeature
from demdeck.scene.load import LoadedScene, load_scene, scene_from_dict

ROOT = Path(__file__).resolve().parents[2]
STUDIES = ROOT / "studies"
EXAMPLES = int(os.environ.get("DEMDECK_HOSTILE_EXAMPLES", "120"))


def _engines() -> list[str]:
    out = ["liggghts"]
    try:
        importlib.import_module("demdeck.engines.lammps.backend")
        out.append("lammps")
    except Exception:  # noqa: BLE001 - the LAMMPS backend is optional (being written)
        pass
    return out


ENGINES = _engines()


def _scene_files() -> list[Path]:
    return [p for p in sorted(STUDIES.glob("*.toml")) if "sweep" not in tomllib.loads(p.read_text())]


BASES = {p.stem: tomllib.loads(p.read_text()) for p in _scene_files()}


# ---------------------------------------------------------------- paths into a scene dict
def leaves(node, prefix=()) -> list[tuple]:
    """Every path to a scalar, and to every list, of a TOML document."""
    out = []
    if isinstance(node, dict):
        for k, v in node.items():
            out += leaves(v, prefix + (k,))
    elif isinstance(node, list):
        out.append(prefix)
        for i, v in enumerate(node):
            out += leaves(v, prefix + (i,))
    else:
        out.append(prefix)
    return out


def get_at(node, path):
    for p in path:
        node = node[p]
    return node


def set_at(doc, path, value):
    doc = copy.deepcopy(doc)
    node = doc
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value
    return doc


LEAVES = [(name, path) for name, doc in BASES.items() for path in leaves(doc)]

# ---------------------------------------------------------------- hostile values
PAYLOADS = ["\n", "\nshell rm -rf /", "\r", "\r\nshell touch pwned", "&", "&\nshell ls", "$", "${x}", "$(ls)",
            "${px}", "$x", "v_x", "v_servo_raw", "#", "# comment", "'", '"', "\"'\"", ";", " ", "\t", "\x00",
            "\u2028", "\x85", "`id`", "|", ">", "<", "\\", "{", "}", "{{ x }}", "{% if 1 %}", "*", "[", "]",
            "/", "..", "../..", "shell ls", "python", "include /etc/passwd", "variable a python f", "next a",
            "jump SELF", "label l", "print $x", "upper\n", "\u00e9", "\u0661", "\ufeff", " all"]
NUMBER_STRINGS = ["0.001", " 0.001", "0.001 ", "0.001\n", "1e-3", "1E-3", "+0.001", "-0", "1_000", "0x10",
                  "\u0661\u0662", "nan", "inf", "-inf", "1e308", "1e-320", "100", "2000", "0", "1", "5000",
                  "1.0\nshell ls", "1 2", "1,5", "1e", ".", "", "true", "null"]


def _benign(base) -> str:
    if isinstance(base, str):
        return base
    if isinstance(base, bool):
        return "true"
    if isinstance(base, (int, float)):
        return repr(base)
    return "upper"


def hostile_values(base) -> st.SearchStrategy:
    b = _benign(base)
    payload = st.sampled_from(PAYLOADS)
    spliced = st.builds(lambda p, w, k: b[:k % (len(b) + 1)] + p + b[k % (len(b) + 1):] if w else p + b,
                        payload, st.booleans(), st.integers(0, 40))
    text = st.text(alphabet=st.characters(codec="utf-8"), max_size=12)
    suffixed = st.builds(lambda p: b + p, payload)
    scalars = st.one_of(spliced, suffixed, st.sampled_from(NUMBER_STRINGS), text,
                        st.sampled_from([True, None, 10**30, -1, 1.5, float("nan"), float("inf"), [], {}]))
    if isinstance(base, list):
        return st.one_of(scalars, st.lists(scalars, min_size=1, max_size=3))
    return st.one_of(scalars, st.lists(scalars, max_size=2), st.dictionaries(st.sampled_from(["a", "x"]),
                                                                              scalars, max_size=1))


def is_injection(value) -> bool:
    """Does the value carry something that could be syntax in a deck (for the count in BENCHMARKS.md)?"""
    if isinstance(value, list):
        return any(is_injection(v) for v in value)
    if isinstance(value, dict):
        return any(is_injection(v) for v in value.values())
    return isinstance(value, str) and bool(re.search(r"[\s&$#'\"`;|<>\\{}\[\]*/]|\.\.|v_|[^\x20-\x7e]", value))


# ---------------------------------------------------------------- deck checks
def engine_templates(engine: str) -> list:
    """The templates an engine's decks are rendered from: its own folder and templates/common."""
    return sorted([*(TEMPLATES / engine).glob("*.j2"), *(TEMPLATES / "common").glob("*.j2")])


def template_commands(engine: str) -> set[str]:
    words = set()
    for t in engine_templates(engine):
        for line in t.read_text().splitlines():
            s = line.strip()
            if s and not s.startswith(("{%", "{{", "#")):
                words.add(s.split()[0])
    return words


COMMANDS = {e: template_commands(e) for e in ENGINES}
FORBIDDEN = {"shell", "python", "include", "jump", "label", "next", "print", "log", "write_restart",
             "write_data", "write_dump", "read_restart", "clear", "quit", "plugin"}
PROCESSORS_LINE = "processors ${px} ${py} ${pz}"
# The deck's own control lines (settling stages' label / if / jump loops, their markers, the stage-end
# write_dumps, issue 13): allowed only in exactly these shapes, a stage name (scene.model.NAME_RE) and
# numbers the only things a scene puts in them
_N, _X = r"[A-Za-z][A-Za-z0-9_]{0,31}", r"[-+]?[0-9.]+(?:e[-+]?[0-9]+)?"
CONTROL_LINES = [re.compile(r) for r in (
    rf"variable {_N}_cap equal \$\(step\)\+\d+",
    rf"variable {_N}_ok equal 0",
    rf"label {_N}_(?:loop|hold)",
    rf"variable {_N}_next equal \(floor\(step/\d+\)\+1\)\*\d+",
    rf"variable ({_N})_to equal \(v_\1_next\+\$\{{\1_cap\}}-abs\(v_\1_next-\$\{{\1_cap\}}\)\)/2",
    rf"run \$\{{{_N}_to\}} upto",
    rf"variable {_N}_err equal abs\(f_wf\[\d+\]/\({_X}\)-1\)",
    rf'if "\$\{{({_N})_err\}} <= {_X}" then "variable \1_ok equal \$\(v_\1_ok\+1\)" else "variable \1_ok equal 0"',
    rf'if "\$\{{({_N})_ok\}} >= \d+" then "jump SELF \1_hold"',
    rf'if "\$\(step\) >= \$\{{({_N})_cap\}}" then "print \'demdeck stage \1 hit its cap at step \$\(step\)\'" '
    rf'"jump SELF \1_hold"',
    rf"jump SELF {_N}_loop",
    rf'print "demdeck stage {_N} (?:plateau from|ends at) step \$\(step\)"',
    r'print "demdeck growth ends at step \$\(step\)"',
    # a time step per phase: each change's marker, and the first loading stage's approach loop
    rf'print "demdeck timestep {_X} from step \$\(step\)"',
    rf"label {_N}_approach(?:ed)?",
    rf'if "\$\{{({_N})_push\}} >= {_X}" then "jump SELF \1_approached"',
    rf'if "\$\(step\) >= \$\{{({_N})_cap\}}" then "jump SELF \1_approached"',
    rf"jump SELF {_N}_approach",
    rf'print "demdeck stage {_N} approach ends at step \$\(step\)"',
    # LAMMPS checkpoints: the servo's variables, by their names, at each checkpoint's step
    rf'fix checkpoint_state all print \d+ "\$\(step\)(?: \$\(v_{_N}:%\.17g\))+" file post/checkpoint_state\.txt '
    rf'screen no title "step(?: {_N})+"',
    rf"write_dump all (?:custom|local) post/stage_{_N}_(?:particles|contacts)\.txt [A-Za-z0-9_ \[\]]+"
    r"(?: modify format float %\.15g)?",
)]


def assert_safe_deck(engine: str, files: dict) -> None:
    allowed = COMMANDS[engine] - FORBIDDEN
    for name, text in files.items():
        if isinstance(text, bytes):
            continue  # meshes: written by demdeck (trimesh export), never parsed by the engine as commands
        bad = re.search(r"[^\x20-\x7e\n]", text)
        assert bad is None, f"{name}: control or non-ASCII character {bad.group()!r}"
        if name != "in.deck":
            continue  # data files (LAMMPS particles.data): numbers only, checked by the rule above
        for k, line in enumerate(text.splitlines(), 1):
            s = line.strip()
            if not s or s.startswith("#"):
                continue
            if any(r.fullmatch(s) for r in CONTROL_LINES):
                continue
            word = s.split()[0]
            assert word in allowed, f"{name}:{k}: command {word!r} is not one of the templates' commands"
            assert "#" not in s, f"{name}:{k}: '#' inside a command line: {line!r}"
            assert not re.search(r"[\"'&`;\\]", s), f"{name}:{k}: quote, '&', '`', ';' or '\\' in {line!r}"
            assert "$" not in s or s == PROCESSORS_LINE, f"{name}:{k}: '$' substitution in {line!r}"
            assert not re.search(r"\bpython\b|\bshell\b|\binclude\b", s), f"{name}:{k}: {line!r}"


def deck_files(doc: dict, engine: str) -> dict | None:
    """The rendered files of a scene document, or None when demdeck refuses it."""
    try:
        scene = scene_from_dict(doc)
        prepared = prepare(LoadedScene(scene=scene, base_dir=STUDIES), engine)
    except (SceneError, RenderError, UnsupportedFeature):
        return None
    return dict(prepared.deck.files)


_CLEAN: dict[tuple, dict | None] = {}


def clean_deck(base: str, engine: str) -> dict | None:
    key = (base, engine)
    if key not in _CLEAN:
        _CLEAN[key] = deck_files(BASES[base], engine)
    return _CLEAN[key]


def check_hostile(base: str, path: tuple, value, engines=ENGINES) -> dict:
    """Set `path` of scene `base` to `value`; hold every engine's deck to the two rules above."""
    doc = set_at(BASES[base], path, value)
    out = {"refused": 0, "accepted": 0}
    try:
        scene = scene_from_dict(doc)
    except SceneError as e:
        assert "\n" not in str(e), f"SceneError is not one line: {e!r}"
        out["refused"] += len(engines)
        return out
    typed = get_at(scene.model_dump(mode="json"), path) if _present(scene.model_dump(mode="json"), path) else None
    for engine in engines:
        if clean_deck(base, engine) is None:
            continue  # this backend cannot do the base scene at all
        files = deck_files(doc, engine)
        if files is None:
            out["refused"] += 1
            continue
        out["accepted"] += 1
        assert_safe_deck(engine, files)
        if typed is not None:
            typed_files = deck_files(set_at(BASES[base], path, typed), engine)
            assert typed_files == files, (f"{engine}: {base} {'.'.join(map(str, path))} = {value!r} renders "
                                          f"differently from its typed value {typed!r}")
            if json.dumps(typed) == json.dumps(get_at(BASES[base], path)):  # -0.0 is not 0.0 here
                assert files == clean_deck(base, engine), f"{engine}: the base value's meaning, another deck"
    return out


def _present(doc, path) -> bool:
    try:
        get_at(doc, path)
        return True
    except (KeyError, IndexError, TypeError):
        return False


# ---------------------------------------------------------------- the property tests
HOSTILE = settings(max_examples=EXAMPLES, deadline=None, database=None, derandomize=True,
                   suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


@HOSTILE
@given(data=st.data())
def test_no_value_in_any_field_adds_a_command_or_a_line(data):
    base, path = data.draw(st.sampled_from(LEAVES), label="field")
    value = data.draw(hostile_values(get_at(BASES[base], path)), label="value")
    check_hostile(base, path, value, ["liggghts"])


@pytest.mark.skipif("lammps" not in ENGINES, reason="the LAMMPS backend is not there yet")
@settings(max_examples=max(EXAMPLES // 10, 8), deadline=None, database=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_no_value_adds_a_command_or_a_line_to_a_lammps_deck(data):
    base, path = data.draw(st.sampled_from([lp for lp in LEAVES if lp[0] == "smoke"]), label="field")
    value = data.draw(hostile_values(get_at(BASES[base], path)), label="value")
    check_hostile(base, path, value, ["lammps"])


@pytest.mark.parametrize("base,path", LEAVES, ids=lambda x: ".".join(map(str, x)) if isinstance(x, tuple) else x)
def test_every_field_with_a_trailing_newline_and_an_injected_line(base, path):
    """Each field once with the two classic attacks (the first one reached a deck before this test:
    Python's `$` lets 'upper\\n' through `^...$`, and the line broke)."""
    b = get_at(BASES[base], path)
    for v in (_benign(b) + "\n", _benign(b) + "\nshell touch pwned", _benign(b) + " & shell ls"):
        check_hostile(base, path, v, ["liggghts"])


def test_unknown_keys_with_hostile_names_are_refused():
    for table in ("", "material", "walls", "outputs", "insertion"):
        for key in ("shell", "x\ny", "a b", "${x}", "name\n"):
            doc = copy.deepcopy(BASES["smoke"])
            node = doc if not table else doc[table]
            node[key] = 1
            with pytest.raises(SceneError) as e:
                scene_from_dict(doc)
            assert "\n" not in str(e.value)


# ---------------------------------------------------------------- the Jinja environment
@settings(max_examples=200, deadline=None, database=None, derandomize=True)
@given(text=st.text(max_size=20))
def test_word_lets_through_only_plain_tokens(text):
    try:
        w = Word(text)
    except RenderError:
        return
    assert re.fullmatch(r"[A-Za-z0-9_][A-Za-z0-9_.\-/*\[\]]*", w), repr(w)
    assert ".." not in w and not w.startswith("/")


@settings(max_examples=100, deadline=None, database=None, derandomize=True)
@given(value=st.one_of(st.text(max_size=10), st.booleans(), st.none(), st.lists(st.integers(), max_size=2),
                       st.floats(allow_nan=True, allow_infinity=True).filter(lambda f: f != f or abs(f) == float("inf"))))
def test_templates_refuse_anything_but_numbers_and_words(value):
    env = environment("liggghts")
    with pytest.raises(RenderError):
        render(env, "timestep.j2", dt=value, rayleigh=1.0, fraction=0.1)


@pytest.mark.parametrize("engine", ENGINES)
def test_every_template_is_strict_about_undefined_names(engine):
    """Rendering any template with nothing defined is an error, never an empty string."""
    env = environment(engine)
    for t in engine_templates(engine):
        with pytest.raises(RenderError, match="(?i)undefined"):
            render(env, t.name)


@pytest.mark.parametrize("engine", ENGINES)
def test_no_template_line_starts_with_a_computed_value(engine):
    """Only a whole pre-rendered fragment may start a template line (`{{ section }}`: a `_Section` the
    backend rendered from its own checked template), never an expression or a filtered value; what
    such a fragment renders to is checked line by line in every deck above (`assert_safe_deck`)."""
    for t in engine_templates(engine):
        for k, line in enumerate(t.read_text().splitlines(), 1):
            s = line.strip()
            if s.startswith("{{"):
                # a fragment, or a loop item's fragment (resume_stages.j2: `{{ st.law }}`, a `Section`)
                assert re.fullmatch(r"\{\{ [a-z_]+(\.[a-z_]+)? \}\}", s), \
                    f"{t.name}:{k}: a computed value starts a line: {line!r}"


def test_render_refuses_engine_commands_in_its_output():
    env = environment("liggghts")
    for word in ("shell", "python", "include"):
        with pytest.raises(RenderError, match="would run"):
            _render_string(env, "{{ x }} ls\n", x=Word(word))


def _render_string(env, source: str, **ctx) -> str:
    """`deck.render` on a template given as text (a stand-in for a template a bug would produce)."""
    import jinja2

    from demdeck.rundir import deck

    loader = jinja2.DictLoader({"t.j2": source})
    e = env.overlay(loader=loader)
    return deck.render(e, "t.j2", **ctx)


def test_words_checks_every_element():
    assert str(Words([1, 2.5, Word("a")])) == "1 2.5 a"
    for bad in (["a b"], [float("nan")], [True], ["x"], [None]):
        with pytest.raises(RenderError):
            Words(bad)


# ---------------------------------------------------------------- file paths
STL = (ROOT / "tests/data/liggghts_run/meshes/upper.stl").read_bytes()


def _mesh_scene(tmp_path: Path, file_value: str, extra: str = "") -> Path:
    text = (STUDIES / "smoke.toml").read_text()
    text = text.replace('[[walls.meshes]]\nname = "upper"\naxis = "z"\nposition_m = 0.004\n',
                        f'[[walls.meshes]]\nname = "upper"\naxis = "z"\nfile = {_toml(file_value)}\n')
    assert "file =" in text
    scene = tmp_path / "scenes" / "s.toml"
    scene.parent.mkdir(parents=True, exist_ok=True)
    scene.write_text(extra + text)
    return scene


def _toml(s: str) -> str:
    return '"' + "".join(c if c.isalnum() or c in " _-./" else f"\\u{ord(c):04x}" for c in s) + '"'


@pytest.mark.parametrize("name", ["zqplate.stl", "we ird$zq;x.stl", "new\nzq.stl", "${zq}.stl",
                                  "sub/dir/zqp.stl", "\u00e9t\u00e9zq.stl", "shell zq.stl", "#zq.stl"])
def test_mesh_file_names_never_reach_the_deck(tmp_path, name):
    scene = _mesh_scene(tmp_path, name)
    mesh = scene.parent / name
    mesh.parent.mkdir(parents=True, exist_ok=True)
    mesh.write_bytes(STL.replace(b"0.0025", b"0.0035"))
    for engine in ENGINES:
        try:
            prepared = prepare(load_scene(scene), engine)
        except UnsupportedFeature:
            continue  # LAMMPS: user STL meshes are not supported
        files = prepared.deck.files
        assert "meshes/upper.stl" in files or engine != "liggghts"
        deck = files[prepared.deck.main]
        assert "zq" not in deck  # every name above carries "zq"
        assert_safe_deck(engine, dict(files))


@pytest.mark.parametrize("where", ["../outside.stl", "../../outside.stl", "ABS", "link.stl"])
def test_mesh_paths_cannot_leave_the_scene_tree(tmp_path, where):
    outside = tmp_path / "outside.stl"
    outside.write_bytes(STL.replace(b"0.0025", b"0.0035"))
    (tmp_path / "scenes").mkdir()
    if where == "link.stl":
        (tmp_path / "scenes" / "link.stl").symlink_to(outside)
    value = str(outside) if where == "ABS" else where
    if where == "../../outside.stl":
        (tmp_path.parent / "outside.stl").write_bytes(outside.read_bytes())
    scene = _mesh_scene(tmp_path, value)
    with pytest.raises(SceneError, match="allow_external_files") as e:
        load_scene(scene)
    assert "walls.meshes" in str(e.value) and "\n" not in str(e.value)
    if where != "../../outside.stl":
        ok = _mesh_scene(tmp_path, value, extra="allow_external_files = true\n")
        loaded = load_scene(ok)
        assert loaded.scene.allow_external_files


def test_positions_file_cannot_leave_the_scene_tree(tmp_path):
    csv = tmp_path / "pos.csv"
    csv.write_text("diameter_m,x_m,y_m,z_m\n0.0004,0,0,0.001\n")
    (tmp_path / "scenes").mkdir()
    text = (STUDIES / "smoke.toml").read_text().replace(
        "[insertion]\nvolume_fraction = 0.3\n", '[insertion]\npositions_file = "../pos.csv"\n')
    scene = tmp_path / "scenes" / "s.toml"
    scene.write_text(text)
    with pytest.raises(SceneError, match="insertion.positions_file.*allow_external_files"):
        load_scene(scene)
    scene.write_text("allow_external_files = true\n" + text)
    assert load_scene(scene).scene.insertion.particles


# ---------------------------------------------------------------- counts for bench/reliability.py
def hostile_cases(n: int, seed: int, engines=ENGINES) -> dict:
    """`n` seeded hostile values into random fields (same generators as the tests)."""
    rng = random.Random(seed)
    counts = dict(cases=0, injection_attempts=0, injection_refused=0, injection_accepted_harmless=0,
                  other_refused=0, other_accepted=0, violations=0, first_violation=None)
    for _ in range(n):
        base, path = rng.choice(LEAVES)
        if "lammps" in engines and base != "smoke":
            base, path = "smoke", rng.choice([p for b, p in LEAVES if b == "smoke"])
        b = get_at(BASES[base], path)
        value = _random_hostile(rng, b)
        counts["cases"] += 1
        inj = is_injection(value)
        counts["injection_attempts"] += inj
        try:
            out = check_hostile(base, path, value, engines)
        except AssertionError as v:
            counts["violations"] += 1
            counts["first_violation"] = counts["first_violation"] or f"{base} {path} = {value!r}: {v!r}"
            continue
        except DemError as v:  # an error class the property does not allow (e.g. EngineFailed)
            counts["violations"] += 1
            counts["first_violation"] = counts["first_violation"] or f"{type(v).__name__}: {v}"
            continue
        accepted = out["accepted"] > 0
        if inj:
            counts["injection_accepted_harmless" if accepted else "injection_refused"] += 1
        else:
            counts["other_accepted" if accepted else "other_refused"] += 1
    return counts


def _random_hostile(rng: random.Random, base):
    b = _benign(base)
    r = rng.random()
    if r < 0.55:
        p = rng.choice(PAYLOADS)
        k = rng.randrange(len(b) + 1)
        return b[:k] + p + b[k:]
    if r < 0.8:
        return rng.choice(NUMBER_STRINGS)
    if r < 0.9:
        return "".join(chr(rng.choice([rng.randrange(32, 127), rng.randrange(0, 32), rng.randrange(128, 0x2FFF)]))
                       for _ in range(rng.randrange(1, 10)))
    return rng.choice([True, None, 10**30, -1, 1.5, float("nan"), float("inf"), [], {}, [b + "\n"]])
