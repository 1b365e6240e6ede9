"""Fuzzing the scene loader: random TOML documents and values into load_scene / scene_from_dict.

Whatever the input, the only error is SceneError, in one line, naming a field (or, for a file that is
not TOML, the file). Four generators:

- damaged copies of the shipped scene files (byte flips, cuts, inserted characters and lines) through
  `load_scene`;
- every field of a shipped scene replaced by a random TOML value (any type: strings, huge and
  non-finite numbers, dates, lists, tables) through `scene_from_dict`: the error names that field;
- random `--set KEY=VALUE` overrides through `load_scene(..., overrides)`;
- whole random TOML documents (random keys and nesting).

A scene that validates must also `prepare` (render) or be refused with a DemError: never a Python
error from the physics (division by zero, overflow) on a value the scene model let through.
`bench/reliability.py` runs `fuzz_scene_cases()` with a fixed seed and counts them.
"""

from __future__ import annotations

import copy
import datetime as dt
import math
import os
import random
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from demdeck.engines.prepare import prepare
from demdeck.errors import DemError, SceneError
from demdeck.scene.load import LoadedScene, load_scene, scene_from_dict

ROOT = Path(__file__).resolve().parents[2]
STUDIES = ROOT / "studies"
EXAMPLES = int(os.environ.get("DEMDECK_FUZZ_EXAMPLES", "150"))
SCENES = [p for p in sorted(STUDIES.glob("*.toml")) if "sweep" not in tomllib.loads(p.read_text())]
BASES = {p.stem: tomllib.loads(p.read_text()) for p in SCENES}


# ---------------------------------------------------------------- a small TOML writer (for random documents)
def toml_key(k: str) -> str:
    return k if k and all(c.isascii() and (c.isalnum() or c in "_-") for c in k) else toml_str(k)


def toml_str(s: str) -> str:
    out = []
    for c in s:
        o = ord(c)
        if c in '"\\' or o < 32 or o == 127 or 0xD800 <= o <= 0xDFFF:
            out.append(f"\\u{o:04x}" if not 0xD800 <= o <= 0xDFFF else "\\ufffd")
        else:
            out.append(c)
    return '"' + "".join(out) + '"'


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return toml_str(v)
    if isinstance(v, (dt.datetime, dt.date, dt.time)):
        return v.isoformat()
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{toml_key(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def toml_doc(d: dict) -> str:
    """Top-level scalars first, then one [table] per dict value (inline tables below that)."""
    lines = [f"{toml_key(k)} = {toml_value(v)}" for k, v in d.items() if not isinstance(v, dict)]
    for k, v in d.items():
        if isinstance(v, dict):
            lines.append(f"[{toml_key(k)}]")
            lines += [f"{toml_key(a)} = {toml_value(b)}" for a, b in v.items()]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------- random values
FIELD_WORDS = ["name", "material", "proppant", "particles", "diameters_m", "fractions", "domain", "lo_m",
               "hi_m", "timestep", "dt_s", "walls", "planes", "meshes", "servo", "stages", "steps",
               "insertion", "count", "outputs", "every_steps", "file", "positions_file", "x\ny", "", " ",
               "\u00e9", "allow_external_files", "max_output_bytes"]

scalars = st.one_of(
    st.integers(min_value=-10**20, max_value=10**20), st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(), st.text(max_size=12), st.sampled_from(["silica_sand", "ceramic", "x", "z", "hertz", "1e-3"]),
    st.datetimes(min_value=dt.datetime(1, 1, 1), max_value=dt.datetime(9999, 1, 1)), st.dates(),
    st.sampled_from([0, 1, -1, 0.0, 1e-300, 1e300, 2**63, -2**63 - 1, 10**8, 10**10 + 1, 0.5, 1.0, 100.0]))
toml_values = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=4),
    st.dictionaries(st.sampled_from(FIELD_WORDS) | st.text(max_size=6), inner, max_size=4)), max_leaves=12)


def _rand_scalar(rng: random.Random):
    return rng.choice([
        rng.randint(-10**12, 10**12), rng.uniform(-1e3, 1e3), rng.choice([float("nan"), float("inf"), -0.0, 1e308]),
        rng.choice([True, False]), "".join(chr(rng.randrange(0, 0x3000)) for _ in range(rng.randrange(8))),
        rng.choice(["silica_sand", "x", "z", "1e-3", "upper", "shell ls", "a\nb"]), dt.date(2024, 1, 1),
        rng.choice([0, 1, -1, 2**63, 10**10 + 1, 1e-300]),
    ])


def _rand_value(rng: random.Random, depth: int = 0):
    r = rng.random()
    if depth < 2 and r < 0.15:
        return [_rand_value(rng, depth + 1) for _ in range(rng.randrange(4))]
    if depth < 2 and r < 0.25:
        return {rng.choice(FIELD_WORDS): _rand_value(rng, depth + 1) for _ in range(rng.randrange(3))}
    return _rand_scalar(rng)


# ---------------------------------------------------------------- the oracle
def leaves(node, prefix=()):
    out = []
    if isinstance(node, dict):
        for k, v in node.items():
            out.append(prefix + (k,))
            out += leaves(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out.append(prefix + (i,))
            out += leaves(v, prefix + (i,))
    return out


LEAVES = [(name, path) for name, doc in BASES.items() for path in leaves(doc)]


def set_at(doc, path, value):
    doc = copy.deepcopy(doc)
    node = doc
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value
    return doc


def check_one_line(e: SceneError) -> str:
    msg = str(e)
    assert msg and "\n" not in msg and "\r" not in msg, f"SceneError is not one line: {msg!r}"
    assert len(msg) < 2000, f"SceneError is {len(msg)} characters long"
    return msg


def names_field(msg: str, path: tuple) -> bool:
    """Does the message name the field (any key on its path), or the scene-level rule it broke?"""
    keys = [p for p in path if isinstance(p, str)]
    return any(k in msg for k in keys) or "scene" in msg


def validate_and_prepare(doc) -> str:
    """'refused' (SceneError), 'accepted' (prepared a deck), or 'unrenderable' (another DemError)."""
    try:
        scene = scene_from_dict(doc)
    except SceneError as e:
        check_one_line(e)
        return "refused"
    try:
        prepare(LoadedScene(scene=scene, base_dir=STUDIES), "liggghts")
    except DemError:  # UnsupportedFeature, RenderError, a refused estimate: demdeck's own errors
        return "unrenderable"
    return "accepted"


def check_field_value(base: str, path: tuple, value) -> str:
    doc = set_at(BASES[base], path, value)
    try:
        scene_from_dict(doc)
    except SceneError as e:
        msg = check_one_line(e)
        assert names_field(msg, path), f"{'.'.join(map(str, path))} = {value!r}: {msg!r} names no field"
    except Exception as e:  # noqa: BLE001
        raise AssertionError(f"{'.'.join(map(str, path))} = {value!r}: {type(e).__name__}: {e}") from e
    try:
        return validate_and_prepare(doc)
    except AssertionError:
        raise
    except Exception as e:  # noqa: BLE001
        raise AssertionError(f"{'.'.join(map(str, path))} = {value!r}: prepare raised "
                             f"{type(e).__name__}: {e}") from e


def check_scene_bytes(data: bytes, tmp: Path, overrides=()) -> str:
    p = tmp / "scene.toml"
    p.write_bytes(data)
    try:
        loaded = load_scene(p, list(overrides))
    except SceneError as e:
        check_one_line(e)
        return "refused"
    except Exception as e:  # noqa: BLE001
        raise AssertionError(f"load_scene raised {type(e).__name__}: {e} on {data[:200]!r}") from e
    try:
        prepare(loaded, "liggghts")
    except DemError:
        return "unrenderable"
    except Exception as e:  # noqa: BLE001
        raise AssertionError(f"prepare raised {type(e).__name__}: {e} on {data[:200]!r}") from e
    return "accepted"


def mutate_text(rng: random.Random, data: bytes) -> bytes:
    k = rng.randrange(len(data) + 1)
    r = rng.random()
    if r < 0.2:
        return data[:k]
    if r < 0.4:
        return data[:k] + bytes([rng.randrange(256)]) + data[k + 1:]
    if r < 0.6:
        return data[:k] + rng.choice([b"\n", b"=", b"[", b"]", b'"', b"#", b"\x00", b"\xff", b".", b"-", b"1",
                                      b"\nshell = 1\n", b"\n[[stages]]\n", b"e9", b"nan", b",", b"\\"]) + data[k:]
    if r < 0.8:
        s = data.rfind(b"\n", 0, k) + 1
        e = data.find(b"\n", k)
        e = len(data) if e < 0 else e + 1
        return data[:s] + data[e:] if rng.random() < 0.5 else data[:e] + data[s:e] + data[e:]
    return data[:k] + data[k + 1 + rng.randrange(4):]


def fuzz_scene_cases(n: int, seed: int, tmp: Path) -> dict:
    """`n` seeded cases of each generator; counts (for bench/reliability.py)."""
    rng = random.Random(seed)
    counts = dict(cases=0, refused=0, accepted=0, unrenderable=0, violations=0, first_violation=None)
    tmp.mkdir(parents=True, exist_ok=True)
    for k in range(n):
        kind = k % 4
        try:
            if kind == 0:
                src = rng.choice(SCENES)
                out = check_scene_bytes(mutate_text(rng, src.read_bytes()), tmp)
            elif kind == 1:
                base, path = rng.choice(LEAVES)
                out = check_field_value(base, path, _rand_value(rng))
            elif kind == 2:
                key = rng.choice(["material.proppant", "name", "particles.diameters_m", "outputs.every_steps",
                                  "walls.servo.kp", "x", "a.b.c", "stages", "stages.0.name", "..", "domain",
                                  "outputs.max_output_bytes", "allow_external_files", "insertion.count"])
                val = rng.choice(["1", "-1", "nan", "inf", "[1,2", '"a\\nb"', "ceramic", "{a=1}", "[]", "1e999",
                                  "true", '""', "[0.0004]", "x y", "0", "2024-01-01"])
                out = check_scene_bytes(SCENES[0].read_bytes(), tmp, [f"{key}={val}"])
            else:
                doc = {rng.choice(FIELD_WORDS): _rand_value(rng) for _ in range(rng.randrange(1, 6))}
                out = check_scene_bytes(toml_doc(doc).encode(), tmp)
        except AssertionError as v:
            counts["violations"] += 1
            counts["first_violation"] = counts["first_violation"] or str(v)[:500]
            continue
        finally:
            counts["cases"] += 1
        counts[out] += 1
    return counts


# ---------------------------------------------------------------- tests
FUZZ = settings(max_examples=EXAMPLES, deadline=None, database=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


@FUZZ
@given(data=st.data())
def test_every_field_with_any_toml_value(data):
    base, path = data.draw(st.sampled_from(LEAVES), label="field")
    check_field_value(base, path, data.draw(toml_values, label="value"))


@FUZZ
@given(seed=st.integers(0, 2**32 - 1))
def test_damaged_scene_files(tmp_path, seed):
    rng = random.Random(seed)
    src = rng.choice(SCENES)
    check_scene_bytes(mutate_text(rng, src.read_bytes()), tmp_path)


@FUZZ
@given(doc=st.dictionaries(st.sampled_from(FIELD_WORDS) | st.text(max_size=8), toml_values, max_size=6))
def test_random_toml_documents(tmp_path, doc):
    check_scene_bytes(toml_doc(doc).encode(), tmp_path)


@FUZZ
@given(key=st.sampled_from(["material.proppant", "name", "particles.diameters_m", "walls.servo.kp",
                            "outputs.max_output_bytes", "x", "a.b", "stages"]) | st.text(max_size=12),
       value=st.text(max_size=12))
def test_random_overrides(tmp_path, key, value):
    check_scene_bytes(SCENES[0].read_bytes(), tmp_path, [f"{key}={value}"])


def test_scene_file_that_is_not_text_or_not_there(tmp_path):
    for data in (b"\xff\xfe\x00", b"\x00" * 10, b"", b"name = \"smoke\"\n" * 2):
        assert check_scene_bytes(data, tmp_path) == "refused"
    for p in (tmp_path / "missing.toml", tmp_path):
        with pytest.raises(SceneError) as e:
            load_scene(p)
        check_one_line(e.value)


def test_errors_name_the_field_they_are_about():
    cases = {("walls", "planes", 0, "name"): "x\ny", ("outputs", "every_steps"): "often",
             ("insertion", "seed"): 2**40, ("gravity_m_s2",): [0, 0], ("stages", 0, "steps"): float("nan")}
    for path, value in cases.items():
        doc = set_at(BASES["smoke"] if path[0] != "gravity_m_s2" else {**BASES["smoke"], "gravity_m_s2": []},
                     path, value)
        with pytest.raises(SceneError) as e:
            scene_from_dict(doc)
        msg = check_one_line(e.value)
        assert names_field(msg, path) and "'" in msg, msg
