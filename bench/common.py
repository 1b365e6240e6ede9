"""Shared benchmark helpers: machine description, paired timing, medians, and BENCHMARKS.md sections.

Machines are noisy: every comparison is measured side by side (A, B, A, B, ...) in one run and quoted as
the median of the per-pair ratios. Each benchmark owns one section of BENCHMARKS.md between
`<!-- NAME:begin -->` and `<!-- NAME:end -->`; writing a section keeps the others.
"""

from __future__ import annotations

import os
import platform
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable

ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS = ROOT / "BENCHMARKS.md"
HEADER = ("# Benchmarks\n\nEach section below was written by the command it names (`make bench` runs them "
          "all). Numbers are medians of paired, side-by-side runs on the machine described in the section.\n")


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, {platform.system()} {platform.release()}"


def timed(fn: Callable[[], object]) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def paired(a: Callable[[], object], b: Callable[[], object], repeats: int) -> tuple[list[float], list[float]]:
    """Alternate a and b `repeats` times; returns their wall times in pairs."""
    ta, tb = [], []
    for _ in range(repeats):
        ta.append(timed(a))
        tb.append(timed(b))
    return ta, tb


def median(xs) -> float:
    return statistics.median(xs)


def ratio_median(num: list[float], den: list[float]) -> float:
    return statistics.median(n / d for n, d in zip(num, den))


def write_section(name: str, body: str, command: str) -> None:
    begin, end = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
    text = BENCHMARKS.read_text() if BENCHMARKS.exists() else HEADER
    block = (f"{begin}\n{body.rstrip()}\n\nCommand: `{command}` · machine: {machine()} · "
             f"{time.strftime('%Y-%m-%d')}\n{end}")
    pattern = re.compile(re.escape(begin) + ".*?" + re.escape(end), re.S)
    text = pattern.sub(lambda _: block, text) if pattern.search(text) else text.rstrip() + "\n\n" + block + "\n"
    BENCHMARKS.write_text(text)


def markdown_table(header: list[str], rows: list[list]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def demdeck(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "demdeck.cli", *args], capture_output=True, text=True,
                          cwd=cwd or ROOT, check=True)
