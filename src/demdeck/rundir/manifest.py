"""The Manifest: the one contract between compile and parse (`outputs.json` in every run directory).

A backend's `compile` builds one `Manifest` (what the deck will write, where, at which steps, for which
wall); `write_run_dir` writes it; every reader (tables, salvage, progress, positions, report, the runners)
loads it through `load_manifest`, which validates it and names the file and the field in one sentence
when it is wrong. `version` grows when the format changes: a run directory written by an older demdeck
(version 1 had no `version` field and the same fields) is read; one from a newer demdeck is refused.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, StringConstraints, ValidationError, model_validator

from demdeck.errors import ParseError
from demdeck.rundir.names import MANIFEST

#: 1: the unversioned outputs.json of demdeck 0.1 (same fields); 2: versioned; 3: settling stages (their
#: windows are caps; `until`, `plateau_steps` per stage) and `growth_end_step`; 4: `breakage`
VERSION = 4


def _positive(v: float) -> float:
    if isinstance(v, bool) or not math.isfinite(v) or v <= 0:
        raise ValueError(f"must be a positive number (got {v!r})")
    return v


def _one_star(v: str | None) -> str | None:
    if v is not None and v.count("*") != 1:
        raise ValueError(f"must be null or a pattern with one '*' (got {v!r})")
    return v


Positive = Annotated[float, AfterValidator(_positive)]
Pattern = Annotated[str | None, AfterValidator(_one_star)]


class _Part(BaseModel):
    model_config = ConfigDict(extra="allow", frozen=True)


class WallOutput(_Part):
    name: str
    kind: Literal["servo", "mesh", "plane"] = "mesh"
    area_m2: Positive
    inward_normal: tuple[float, float, float]
    vtk_pattern: Pattern = None
    stl_pattern: Pattern = None

    @model_validator(mode="after")
    def _checks(self):
        if not self.name:
            raise ValueError("name must be a non-empty string")
        if not all(math.isfinite(x) for x in self.inward_normal) or not any(self.inward_normal):
            raise ValueError(f"inward_normal must be 3 numbers, not all zero (got {list(self.inward_normal)})")
        return self


class Averages(_Part):
    file: str
    columns: list[str]

    @model_validator(mode="after")
    def _checks(self):
        if not self.columns:
            raise ValueError("columns must be a non-empty list of strings")
        return self


class StageWindow(_Part):
    name: str
    first_step: int
    last_step: int
    target_stress_pa: float | None = None

    @model_validator(mode="after")
    def _checks(self):
        if not 0 <= self.first_step <= self.last_step:
            raise ValueError("needs integer first_step <= last_step")
        return self


class FileSeries(_Part):
    """A dump the deck writes: a file (`file`) or a series of files (`pattern`), every `every` steps."""

    file: str | None = None
    pattern: Pattern = None
    every: int | None = None


class StageDump(_Part):
    """The particles and contacts a deck dumps at the last step of a loading stage (text `dump custom`
    and `dump local`, one snapshot each), read by products/response.py."""

    stage: str
    step: int
    #: `dump custom`: id type x y z radius contacts (the engine's per-grain grain-grain contact count)
    particles: str
    #: `dump local`: one row per neighbour pair, the two ids then the normal force (see `contact_columns`)
    contacts: str
    #: the columns of the contact file, in order: id1 id2, then fnx fny fnz (LIGGGHTS) or fn (LAMMPS)
    contact_columns: list[str] = []


class Checkpoints(_Part):
    """The deck's checkpoints (`restart every files[0] files[1]`: written in turn) and the deck that
    continues the run from one of them (run/resume.py)."""

    every: int
    files: list[str]
    resume_deck: str | None = None
    #: state a restart file does not hold (LAMMPS: the servo's internal variables), one row per checkpoint
    #: written by the same deck at the same step: the step, then the values of `state_vars` in order (the
    #: resume deck starts each NAME at its -var NAME_at)
    state_file: str | None = None
    state_vars: list[str] = []


class StaticWall(_Part):
    axis: int
    position_m: float


class BreakageOutput(_Part):
    """What the crush loop (breakage/driver.py) needs of a deck with breakage: its files, the walls a grain
    can touch, and the scene's crushing statistics."""

    #: writes post/breakage/${crush_tag}_particles.txt and _contacts.txt and sets `crush_servo`
    check_deck: str
    #: per settling stage, the settle loop that runs again after a round that crushed
    settle_decks: dict[str, str] = {}
    contact_columns: list[str]
    grain_type: int
    #: platens and side planes that do not move; the servo platen's position comes from `crush_servo`
    walls: list[StaticWall] = []
    servo_axis: int | None = None
    e_star_wall_pa: Positive
    periodic_spans: dict[str, float] = {}
    skin_m: Positive
    dt_s: Positive
    growth_speed_m_s: Positive
    characteristic_strength_pa: Positive
    reference_diameter_m: Positive
    weibull_modulus: Positive
    #: k of the hazard (d / d0)^k (sigma / sigma0)^m; 3 (McDowell & Bolton) in a manifest written before it
    size_exponent: float = 3.0
    fragments: int
    #: breakage.fragments.layout; the defaults are those of the runs written before they were recorded
    fragment_model: Literal["equal", "apollonian"] = "equal"
    generations: int = 1
    fines: Literal["kept", "lumped"] = "kept"
    coat_retained_fraction: float = 0.0
    fines_below_m: Positive
    min_break_diameter_m: Positive
    max_rounds: int
    seed: int


#: an engine's name as the registry spells it (a word: its log is log.<name>, its templates templates/<name>/)
EngineName = Annotated[str, StringConstraints(pattern=r"^[a-z][a-z0-9_]*$")]


class Manifest(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    version: int = VERSION
    engine: EngineName        # a name of the registry (demdeck.engines.ENGINES): its backend writes it
    dt_s: Positive | None = None
    #: timestep.per_phase: {"loose": dt, stage: dt} (dt_s is the top stage's); the deck prints each change
    #: (`demdeck timestep DT from step N`, rundir/markers.py), which the tables' time_s follows. Empty: one dt_s.
    phase_dt_s: dict[str, Positive] = {}
    output_every: int = 0
    total_steps: int = 0
    walls: list[WallOutput]
    averages: Averages | None = None
    stages: list[StageWindow] = []
    trajectory: FileSeries | None = None
    #: particle dumps (LAMMPS: text `dump custom`); LIGGGHTS' particle VTK is post/particles_*.vtk
    particle_dumps: FileSeries | None = None
    #: outputs the scene asks for that this engine cannot write (LAMMPS: VTK and STL dumps)
    not_written: list[str] = []
    #: per loading stage, the particle and contact dumps of its last step (absent in older run dirs)
    stage_dumps: list[StageDump] = []
    #: periodic axes of the deck's box (`boundary p p f`); empty = bounded
    periodic: list[str] = []
    #: method "grow": the step at which growth and relaxation end (the first stage starts there)
    growth_end_step: int | None = None
    #: checkpoints for `demdeck run --resume` (absent: the deck writes none)
    checkpoints: Checkpoints | None = None
    #: grains that crush (absent: they do not)
    breakage: BreakageOutput | None = None

    @model_validator(mode="after")
    def _checks(self):
        names = [w.name for w in self.walls]
        dup = next((n for n in names if names.count(n) > 1), None)
        if dup is not None:
            raise ValueError(f"wall name {dup!r} appears twice")
        return self

    def wall(self, name: str) -> WallOutput | None:
        return next((w for w in self.walls if w.name == name), None)

    def as_json(self) -> dict:
        """What outputs.json holds: every field, less those that are absent (null)."""
        return self.model_dump(mode="json", exclude_none=True)


def manifest_engine(folder: str | Path) -> str | None:
    """The engine a run directory's manifest names (only that field, read as plain JSON: no validation),
    None without a readable one."""
    try:
        engine = json.loads((Path(folder) / MANIFEST).read_text(encoding="utf-8")).get("engine")
    except (OSError, ValueError, AttributeError):
        return None
    return engine if isinstance(engine, str) else None


def load_manifest(path: str | Path) -> Manifest:
    """The manifest at `path` (a run directory or its outputs.json), validated; `ParseError` naming the
    file and, in one sentence, what is wrong with it."""
    path = Path(path)
    if path.is_dir():
        path = path / MANIFEST
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise ParseError(path, f"cannot read file: {e.strerror or e}") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ParseError(path, f"not valid JSON: {e}", getattr(e, "lineno", None)) from None
    if not isinstance(data, dict):
        raise ParseError(path, "manifest must be a JSON object")
    version = data.get("version", 1)
    if not isinstance(version, int) or isinstance(version, bool) or not 1 <= version <= VERSION:
        raise ParseError(path, f"manifest version {version!r} is not one this demdeck reads (1 to {VERSION}): "
                               f"the run was written by another demdeck version; read it with that version "
                               f"or render and run the scene again")
    data = {**data, "version": version}
    try:
        return Manifest.model_validate(data)
    except ValidationError as exc:
        err = exc.errors(include_url=False)[0]
        loc = "".join(f"[{p}]" if isinstance(p, int) else (f".{p}" if i else str(p))
                      for i, p in enumerate(err.get("loc", ())))
        msg = err.get("msg", "is invalid").removeprefix("Value error, ")
        if err.get("type") == "missing":
            msg = "is required but missing"
        elif err.get("type") == "extra_forbidden":
            msg = "is not a field of the manifest"
        raise ParseError(path, f"{loc} {msg}" if loc else msg) from None
