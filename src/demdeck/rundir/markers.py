"""What a run's own markers say: the lines a deck prints when a stage ends, hits its cap or settles
(`demdeck stage NAME ends at step N`) and when it changes its time step (`demdeck timestep DT from step N`),
read from its log and screen and from a resumed run's earlier parts (resume.json); the stage windows as the
run really ran them."""

from __future__ import annotations

import json
import os
import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from demdeck.rundir.manifest import manifest_engine
from demdeck.rundir.names import RESUME, SCREEN, log_name


def find_log(folder: Path, engines: Iterable[str] | None = None) -> Path | None:
    """The engine log of `folder` (or of the folder above it, for a post/ folder): the log of one of
    `engines` (names, in order of preference), by default of the engine its manifest names. A folder
    without a manifest (a hand-written deck's) is asked with the registry's engines (demdeck.engines)."""
    folder = Path(folder)
    for d in (folder, folder.parent):
        names = list(engines) if engines is not None else [e for e in [manifest_engine(d)] if e]
        for n in map(log_name, names):
            if (d / n).is_file():
                return d / n
    return None


_MARK = re.compile(r"^demdeck (?:stage (\w+) (ends at|hit its cap at|plateau from)|(growth) ends at"
                   r"|timestep (\d+(?:\.\d+)?(?:[eE][-+]?\d+)?) from) step (\d+)\s*$", re.M)


@dataclass(frozen=True)
class StageMarks:
    """What the deck's own markers say about how its stages really ran: the step each stage ended at
    (`ends`), where a settling stage's plateau began (`plateau_from`), the stages that hit their cap
    unsettled (`capped`), each {stage: step}, the step the growth of the grains ended (None: no
    growth, or not there yet), and the deck's changes of time step in the order it made them, each
    (step, dt) from which it holds (timestep.per_phase; empty for a deck of one step)."""

    ends: dict[str, int] = field(default_factory=dict)
    plateau_from: dict[str, int] = field(default_factory=dict)
    capped: dict[str, int] = field(default_factory=dict)
    growth_end: int | None = None
    timesteps: tuple[tuple[int, float], ...] = ()

    @property
    def settled_plateaus(self) -> dict[str, int]:
        """{stage: first step of its plateau} of the stages that settled (not capped)."""
        return {k: v for k, v in self.plateau_from.items() if k not in self.capped}

    def before(self, step: int) -> StageMarks:
        """The marks printed up to `step` (what a run stopped there had said)."""
        def upto(d: dict[str, int]) -> dict[str, int]:
            return {n: s for n, s in d.items() if s <= step}
        return StageMarks(upto(self.ends), upto(self.plateau_from), upto(self.capped), self.growth_end,
                          tuple(t for t in self.timesteps if t[0] <= step))


def stage_ends(run_dir: str | os.PathLike) -> StageMarks:
    """The markers of a run, from its log and screen (and a resumed run's earlier parts). A settling stage
    (until = "settled") ends before its cap (the manifest's planned window) once the servo has settled;
    the deck prints `demdeck stage NAME ends at step N`. (`RunDir.marks` is the same from a handle.)"""
    run_dir = Path(run_dir)
    log = find_log(run_dir)
    return marks_in_texts(run_dir, [_text(f) for f in ([log] if log is not None else []) + [run_dir / SCREEN]],
                          resume_parts(run_dir))


def marks_in_texts(run_dir: Path, texts: list[str], parts: list[dict]) -> StageMarks:
    """The markers in the texts of the current log and screen, after those of a resumed run's earlier
    `parts` (resume.json, read from `run_dir`), each part's up to the checkpoint the next one started from."""
    ends, capped, plateau_from, growth_end, timesteps = {}, {}, {}, None, {}
    found = [(m, None) for text in texts for m in _MARK.finditer(text)]
    for m, until in _part_marks(run_dir, parts) + found:
        name, what, growth, dt, step = m.group(1), m.group(2), m.group(3), m.group(4), int(m.group(5))
        if until is not None and step > until:
            continue
        if growth:
            growth_end = step
        elif dt is not None:
            timesteps[step] = float(dt)   # the log and the screen print each change: once per step
        else:
            {"ends at": ends, "hit its cap at": capped, "plateau from": plateau_from}[what][name] = step
    return StageMarks(ends, plateau_from, capped, growth_end, tuple(sorted(timesteps.items())))


#: a resumed run's parts (run/resume.py): {"parts": [{"part": n, "until_step": Z, "log", "screen",
#: "averages": the files of the part that stopped, set aside; "resumed_from": {"file", "step"}}]}
def resume_parts(run_dir: str | os.PathLike) -> list[dict]:
    """The earlier parts of a resumed run, oldest first (empty for a run never resumed)."""
    try:
        data = json.loads((Path(run_dir) / RESUME).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return []
    parts = data.get("parts") if isinstance(data, dict) else None
    return [p for p in parts if isinstance(p, dict) and isinstance(p.get("until_step"), int)] if parts else []


def _text(path: Path) -> str:
    """A log's or screen's text, read from both: of a killed LIGGGHTS run the log may lack what the screen
    has (its last prints still in the engine's buffer), and a marker is the same line in either; empty
    when it cannot be read."""
    try:
        return path.read_bytes().decode("utf-8", errors="replace")
    except OSError:
        return ""


def _part_marks(run_dir: Path, parts: list[dict]) -> list:
    return [(m, p["until_step"]) for p in parts for k in ("log", "screen") if isinstance(p.get(k), str)
            for m in _MARK.finditer(_text(Path(run_dir) / p[k]))]


def final_step(run_dir: str | os.PathLike, total_steps: int, last_stage: str | None = None, *,
               marks: StageMarks | None = None) -> int:
    """The step a completed run ends at: its last stage's real end (the log's marker) when the deck
    printed one, else the manifest's total_steps (the sum of the planned windows: caps of settling stages).
    `marks`: the run's markers when read already (`RunDir.marks`)."""
    ends = (marks or stage_ends(run_dir)).ends
    if last_stage is not None and last_stage in ends:
        return int(ends[last_stage])
    return int(total_steps)


def real_stages(planned: list[dict], marks: StageMarks) -> list[dict]:
    """Stage windows as the run really ran them: each stage starts where the one before it ended (the
    log's markers, :func:`stage_ends`) and ends at its own marker; a stage without a marker (the run has
    not got there, or an older deck) keeps its planned length from its real start."""
    out, shift = [], 0
    for k, s in enumerate(planned):
        first = s["first_step"] + shift if k else s["first_step"]
        if k and out:
            first = out[-1]["last_step"]
        end = marks.ends.get(s["name"])
        last = end if end is not None and end >= first else first + (s["last_step"] - s["first_step"])
        out.append({**s, "first_step": first, "last_step": last, "planned_last_step": s["last_step"],
                    "capped": s["name"] in marks.capped})
    return out
