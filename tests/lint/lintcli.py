"""How the lint tests run the commands. Once `demdeck.lint.add_commands` is wired into the main CLI,
switch COMMAND to `[sys.executable, "-m", "demdeck.cli"]` (one line) and every test runs `demdeck lint`."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

COMMAND = [sys.executable, "-m", "demdeck.cli"]
DATA = Path(__file__).resolve().parents[1] / "data" / "lint"


def demdeck(*args, cwd=None, timeout=300) -> subprocess.CompletedProcess:
    return subprocess.run([*COMMAND, *map(str, args)], capture_output=True, text=True, cwd=cwd,
                          env=dict(os.environ), timeout=timeout, stdin=subprocess.DEVNULL)


def lint_json(deck, *extra, cwd=None) -> tuple[int, dict, str]:
    proc = demdeck("lint", deck, "--json", *extra, cwd=cwd)
    assert "Traceback" not in proc.stderr + proc.stdout, proc.stderr
    return proc.returncode, json.loads(proc.stdout), proc.stderr


def findings_at(report: dict, line: int, severity: str | None = None) -> list[dict]:
    return [f for f in report["findings"] if f["line"] == line and (severity is None or f["severity"] == severity)]
