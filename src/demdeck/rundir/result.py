"""The run directory: laid out atomically, its result.json.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import MISSING, asdict, dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING

from demdeck import __version__
from demdeck.errors import EngineFailed, ParseError
from demdeck.fsutil import write_json_atomic
from demdeck.outdir import make_beside, prepare_out, read_marker, swap_in, write_marker
from demdeck.rundir.manifest import manifest_engine
from demdeck.rundir.names import (BREAKAGE_CSV, BREAKAGE_JSON, DECK, FORCED_RESTART, MANIFEST,
                                  RESERVE, RESPONSE_CSV, RESULT, RESUME, RUNNING, SCENE, SCREEN, STRESS_CSV,
                                  STRESS_PARQUET, child_status_name, log_name)

if TYPE_CHECKING:   # a hint only: the tables read a run directory without the scene model, jinja2 and the meshes
    from demdeck.rundir.prepared import Prepared

if TYPE_CHECKING:
    import pandas as pd
    from demdeck.rundir.handle import RunDir


#: What a run directory holds at its top level besides its deck's own files (fnmatch patterns): the layout,
#: the engine's screen, the runner's records, the tables, the response, the crushing driver's
#: segments and the report. `--overwrite` replaces a run directory only if it holds nothing else
#: (demdeck.outdir); tests/run/test_overwrite.py checks the list against real runs of both engines.
RUN_ENTRIES = ("post", "meshes", SCENE, MANIFEST, RESULT, SCREEN, RUNNING, RESUME,
               RESERVE, FORCED_RESTART, "in.resume", STRESS_CSV, STRESS_PARQUET, RESPONSE_CSV, "response.parquet", "breakage",
               BREAKAGE_CSV, BREAKAGE_JSON, "report", "paraview", "case.json")


def _legacy_run_dir(folder: Path) -> bool:
    """A run directory laid out before the marker existed: its deck and its manifest."""
    return (folder / MANIFEST).is_file() and (folder / SCENE).is_file()


def run_dir_entries(folder: Path) -> tuple[str, ...]:
    """The names a run directory at `folder` may hold: RUN_ENTRIES, its engine's log and child status
    (the engine its manifest names) and its deck's files (its marker)."""
    marker = read_marker(folder) or {}
    deck = marker.get("deck_entries") if isinstance(marker.get("deck_entries"), list) else []
    if not deck and _legacy_run_dir(folder):
        deck = [DECK, "*.data"]
    engine = manifest_engine(folder)
    logs = (log_name(engine), child_status_name(engine)) if engine is not None else ()
    return RUN_ENTRIES + logs + tuple(str(d) for d in deck)


def write_run_dir(prepared: Prepared, out: Path, *, overwrite: bool = False) -> Path:
    """Deck, meshes, scene.json and outputs.json into `out`, all or nothing. An existing non-empty `out` is
    replaced only with `overwrite` and only if demdeck wrote all of it (demdeck.outdir); the new run is laid
    out beside it and swapped in, so a crash leaves the old one whole."""
    out = Path(out)
    prepare_out(out, "run", run_dir_entries(out), overwrite=overwrite, legacy=_legacy_run_dir)
    tmp = make_beside(out)
    try:
        prepared.deck.write(tmp)
        (tmp / "post").mkdir(exist_ok=True)
        scene = prepared.scene.model_dump(mode="json")
        write_json_atomic(tmp / SCENE, {"scene_id": prepared.scene_id, "engine": prepared.engine,
                                               "demdeck": __version__, "scene": scene,
                                               "estimate": prepared.estimate.as_dict()})
        write_json_atomic(tmp / MANIFEST, prepared.deck.manifest.as_json())
        write_marker(tmp, "run", scene_id=prepared.scene_id, engine=prepared.engine,
                     deck_entries=sorted({Path(name).parts[0] for name in prepared.deck.files}))
        swap_in(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


# ---------------------------------------------------------------- result
#: result.json's layout: 1 added `version` (a result.json without one is version 0, read the same way);
#: a reader refuses a newer one (read_result)
RESULT_VERSION = 1

# result.json has four sections, each written by one function called from one module only (the owner;
# tests/rundir/test_result_sections.py checks it), so that no two steps of a run write the same keys:
#
# | section   | keys                                                     | writer              | owner              |
# |-----------|----------------------------------------------------------|---------------------|--------------------|
# | run       | RunResult's fields, `complete`                           | write_run           | run/process.py     |
# | tables    | `tables` (TablesNote)                                    | record_tables       | products/pipeline.py |
# | insertion | `insertion` (InsertionNote)                              | write_insertion     | products/response.py |
# | response  | ResponseNote's fields, `k_value_psi`                     | write_response_note | products/response.py |
#
# The run section writes the file afresh (a run's end); the others replace their own keys in it and keep
# the rest as it is. On disk (keys sorted) the keys are those of the sections, at the top level for run
# and response, nested for tables and insertion; `version` is the run section's.


@dataclass
class RunResult:
    """result.json's run section: how the engine's run ended (written by write_run)."""

    status: str                       # "completed" | "failed" | "timeout" | "interrupted"
    engine: str
    engine_version: str | None
    scene_id: str
    wall_s: float
    steps_completed: int
    total_steps: int
    np: int
    particles: int
    command: list[str]
    reason: str | None = None
    log_tail: list[str] = field(default_factory=list)
    demdeck: str = __version__
    #: engine leftovers handled after the run (LIGGGHTS' restart_forced_*.data: removed, listed here)
    leftovers: list[dict] = field(default_factory=list)
    #: damaged last dumps of a run that did not complete, set aside so the tables keep what is intact
    salvaged: list[dict] = field(default_factory=list)
    version: int = RESULT_VERSION     # result.json's layout (read_result)


def write_run(run_dir: Path, run: RunResult) -> None:
    """result.json afresh with its run section only, the run having just ended (owner: run/process.py
    `finish`, for every runner)."""
    # "complete": the one flag a reader needs (partial tables of a failed run say complete: false)
    write_json_atomic(Path(run_dir) / RESULT, asdict(run) | {"complete": run.status == "completed"})


@dataclass(frozen=True)
class TablesNote:
    """result.json `tables`: what the stress tables hold (record_tables)."""

    written: bool
    rows: int
    last_step: int | None
    expected_last_step: int | None
    complete: bool
    error: str | None


@dataclass(frozen=True)
class InsertionNote:
    """result.json `insertion`: grains asked for and inserted (products/response.py record_insertion)."""

    requested: int
    inserted: int
    shortfall: float


@dataclass(frozen=True)
class ResponseNote:
    """result.json's response section (products/response.py write_response): the run's `answer`
    ("settled" | "unsettled" | "none" when no stage was dumped) and what it rests on. `growth` only for
    radius growth, `creep` and `unstable_stages` only where the cell could be read, `k_value` (with
    `k_value_psi` beside it) and `crush_unfinished_stages` only with breakage and a response."""

    answer: str | None
    unsettled_stages: list[str] = field(default_factory=list)
    capped_stages: list[str] = field(default_factory=list)
    stage_ends: dict[str, int] = field(default_factory=dict)
    growth: dict | None = None
    creep: dict[str, dict] | None = None
    unstable_stages: list[str] | None = None
    k_value: dict | None = None
    crush_unfinished_stages: list[str] | None = None

    def answers(self, table: pd.DataFrame) -> pd.Series:
        """Which rows of the run's response `table` are answers, the one rule of the sweep's statistics, the
        report, the lab comparison and the K-value: the servo settled and the stage is not among the drifting
        `unstable_stages`."""
        drifting = [str(s) for s in (self.unstable_stages or [])]
        return table["settled"].astype(bool) & ~table["stage"].astype(str).isin(drifting)

    def as_json(self) -> dict:
        out = {"answer": self.answer, "unsettled_stages": self.unsettled_stages,
               "capped_stages": self.capped_stages, "stage_ends": self.stage_ends}
        if self.growth is not None:
            out["growth"] = self.growth
        if self.creep is not None:
            out["creep"] = self.creep
            out["unstable_stages"] = self.unstable_stages or []
        if self.k_value is not None:
            out["k_value_psi"], out["k_value"] = self.k_value.get("k_value_psi"), self.k_value
        if self.crush_unfinished_stages is not None:
            out["crush_unfinished_stages"] = self.crush_unfinished_stages
        return out


_RESPONSE_KEYS = ("answer", "unsettled_stages", "capped_stages", "stage_ends", "growth", "creep",
                  "unstable_stages", "k_value", "crush_unfinished_stages")


def _default(f):
    """A dataclass field's default, None for a field without one."""
    if f.default is not MISSING:
        return f.default
    return f.default_factory() if f.default_factory is not MISSING else None


def _note(cls, data):
    """A nested section of result.json as `cls`, None where it is absent or not an object (an older or
    damaged file: its missing fields None)."""
    if not isinstance(data, dict):
        return None
    return cls(**{f.name: data.get(f.name) for f in fields(cls)})


@dataclass(frozen=True)
class ResultFile:
    """result.json, read (read_result): its `version` and its sections, typed. `data` is the file as
    written, which the section writers update in place of their own keys."""

    version: int
    data: dict

    @property
    def run(self) -> RunResult:
        """The run section; a field an older or partial file lacks is None."""
        return RunResult(**{f.name: self.data[f.name] if f.name in self.data else _default(f)
                            for f in fields(RunResult) if f.name != "version"}, version=self.version)

    @property
    def complete(self) -> bool:
        return bool(self.data.get("complete", self.data.get("status") == "completed"))

    @property
    def tables(self) -> TablesNote | None:
        return _note(TablesNote, self.data.get("tables"))

    @property
    def insertion(self) -> InsertionNote | None:
        return _note(InsertionNote, self.data.get("insertion"))

    @property
    def response(self) -> ResponseNote | None:
        """The response section, None before write_response has run."""
        if "answer" not in self.data:
            return None
        k = self.data.get("k_value")
        if not isinstance(k, dict) and "k_value_psi" in self.data:   # written before `k_value` existed
            k = {"k_value_psi": self.data["k_value_psi"]}
        return ResponseNote(**{key: self.data.get(key) for key in _RESPONSE_KEYS if key != "k_value"},
                            k_value=k if isinstance(k, dict) else None)


def read_result(run_dir: str | Path) -> ResultFile | None:
    """A run directory's result.json, typed (its `version`: 0 for one written before the field existed),
    None when there is none or it cannot be read as a JSON object (an interrupted run); ParseError, in one
    sentence, for one newer than this demdeck reads."""
    path = Path(run_dir) / RESULT
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict):
        return None
    version = data.get("version", 0)
    if not isinstance(version, int) or isinstance(version, bool) or not 0 <= version <= RESULT_VERSION:
        raise ParseError(path, f"result.json version {version!r} is not one this demdeck reads (0 to "
                               f"{RESULT_VERSION}): the run was written by a newer demdeck; read it with that "
                               f"version or run the scene again")
    return ResultFile(version, data)


def _write_section(rd: RunDir, section: dict, drop: tuple[str, ...] = (), *, full_disk_fallback: bool = False) -> None:
    """Replace one section's keys in result.json (those in `drop` removed first) and keep the handle's copy;
    nothing is written without a result.json (the run section comes first). A disk too full even in
    place leaves result.json as it was."""
    if rd.result is None:
        return
    data = {k: v for k, v in rd.result.data.items() if k not in drop} | section
    try:
        write_json_atomic(rd.path / RESULT, data, full_disk_fallback=full_disk_fallback)
    except OSError:
        return
    rd.result = ResultFile(rd.result.version, data)


def write_insertion(rd: RunDir, note: InsertionNote) -> None:
    """result.json `insertion` (owner: products/response.py record_insertion)."""
    _write_section(rd, {"insertion": asdict(note)})


def write_response_note(rd: RunDir, note: ResponseNote) -> None:
    """result.json's response section (owner: products/response.py write_response)."""
    _write_section(rd, note.as_json(), ("k_value_psi", *_RESPONSE_KEYS))


def record_tables(rd: RunDir, table=None, error: str | None = None) -> TablesNote | None:
    """Note in result.json what the stress tables hold (owner: products/pipeline.py): `tables.complete` is
    true only for a completed run whose table reaches the last output step the deck asks for (a
    well-formed but cut averages file cannot say so itself). Returns the note, None without a result.json
    or a manifest."""
    try:
        result = rd.result
        manifest = rd.manifest
    except (OSError, ValueError, ParseError):
        return None
    if result is None:
        return None
    from demdeck.rundir.markers import final_step

    every = manifest.output_every
    total = final_step(rd.path, manifest.total_steps, manifest.stages[-1].name if manifest.stages else None,
                       marks=rd.marks)
    expected = total // every * every if every else total
    rows = 0 if table is None else len(table)
    last = None if table is None or not rows else int(table["step"].max())
    note = TablesNote(written=table is not None, rows=rows, last_step=last, expected_last_step=expected,
                      complete=bool(result.run.status == "completed" and table is not None and last is not None
                                    and last >= expected),
                      error=error)
    _write_section(rd, {"tables": asdict(note)}, full_disk_fallback=True)
    return note


def raise_for(result: RunResult) -> None:
    if result.status != "completed":
        tail = "\n".join(result.log_tail[-8:])
        raise EngineFailed(f"{result.engine} run {result.status}: {result.reason}" + (f"\n{tail}" if tail else ""))
