"""liggghts_styles.json is generated from the engine (gen_styles.py); check it against the binary."""

from __future__ import annotations

import json
import shutil
import subprocess

import pytest

from demdeck.lint import gen_styles, vocab


def test_shipped_data_says_how_it_was_made():
    d = json.loads(vocab.DATA.read_text())
    assert "gen_styles" in d["_generated_by"] and d["_engine"].startswith("Version LIGGGHTS")
    assert {"fix", "pair", "dump", "region", "compute", "commands", "units"} <= set(d)
    assert "neighbor_skin" in d["_rejected_candidates"]   # in the manual's list, unknown to the binary


def test_parse_help_sections():
    text = ("* Fix styles\n\nadapt                 addforce\nnve/sphere\n\n* Dump styles:\n\ncustom   stl\n"
            "* Normal models for pair gran:\n\nhertz hooke\n")
    got = gen_styles.parse_help(text)
    assert got["fix"] == ["adapt", "addforce", "nve/sphere"] and got["dump"] == ["custom", "stl"]
    assert got["gran_normal"] == ["hertz", "hooke"]


@pytest.mark.skipif(shutil.which("liggghts") is None, reason="LIGGGHTS is not installed")
def test_shipped_styles_match_the_installed_binary(tmp_path):
    # in a scratch folder: `liggghts -h` writes a log.liggghts where it runs
    out = subprocess.run(["liggghts", "-h"], capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL,
                         cwd=tmp_path).stdout
    live = gen_styles.parse_help(out)
    d = json.loads(vocab.DATA.read_text())
    for k in ("fix", "pair", "dump", "region", "compute", "atom"):
        assert set(live[k]) == set(d[k]), k


def test_mesh_module_styles_and_did_you_mean():
    v = vocab.liggghts()
    assert v.has("fix", "mesh/surface/stress/servo") and not v.has("fix", "mesh/surface/strss")
    assert vocab.closest("wall/grann", v.styles["fix"]) == "wall/gran"
    assert vocab.closest("zzzzzz", v.styles["fix"]) is None
