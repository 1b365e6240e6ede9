"""Regenerate liggghts_styles.json: the commands and styles LIGGGHTS itself knows.

    python -m demdeck.lint.gen_styles [--liggghts liggghts] [--doc /usr/share/doc/liggghts/doc]

Sources, all from the engine and its own manual (nothing typed in by hand):

* ``liggghts -h`` prints every style compiled into the binary (atom, pair, fix, compute, region,
  dump, command styles and the pair gran sub-models); parsed section by section.
* The command names are the candidates from the manual's "List of all commands" (liggghts-doc,
  Section_commands.txt), the command styles of ``liggghts -h`` and the names in the library's own
  "Illegal X command" and "X expects ..." messages; each candidate is then run alone through the binary and kept only if
  it does not answer "Unknown command" (the manual lists e.g. ``neighbor_skin``, which 3.8 lacks).
* The mesh modules (``fix mesh/surface/stress/servo`` = mesh/surface + modules stress and servo) are
  the manual's "Mesh modules" list (Section_mesh_modules.txt); ``liggghts -h`` does not print them.
* Unit styles, dump custom attributes and mesh dump identifiers: the manual's syntax blocks
  (units.txt, dump.txt).
"""

from __future__ import annotations

import argparse
import gzip
import json
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

OUT = Path(__file__).with_name("liggghts_styles.json")
SECTION = {
    "Atom styles": "atom", "Integrate styles": "integrate", "Pair styles": "pair",
    "Normal models for pair gran": "gran_normal", "Tangential models for pair gran": "gran_tangential",
    "Cohesion models for pair gran": "gran_cohesion", "Rolling models for pair gran": "gran_rolling",
    "Surface models for pair gran": "gran_surface", "Fix styles": "fix", "Compute styles": "compute",
    "Region styles": "region", "Dump styles": "dump", "Command styles": "command_styles",
}


def parse_help(text: str) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    current = None
    for line in text.splitlines():
        m = re.match(r"^\* (.+?):?\s*$", line)
        if m:
            current = SECTION.get(m.group(1).strip().rstrip(":"))
            if current:
                out[current] = []
            continue
        if current and line.strip():
            out[current].extend(line.split())
    return {k: sorted(set(v)) for k, v in out.items()}


def _read_doc(doc: Path, name: str) -> str:
    for p in (doc / name, doc / (name + ".gz")):
        if p.is_file():
            return gzip.open(p, "rt").read() if p.suffix == ".gz" else p.read_text()
    return ""


def manual_commands(doc: Path) -> list[str]:
    text = _read_doc(doc, "Section_commands.txt")
    start = text.find("List of all commands")
    end = text.find(":tb(", start)
    return sorted(set(re.findall(r'"([a-z_]+)"_', text[start:end])))


def mesh_modules(doc: Path) -> list[str]:
    text = _read_doc(doc, "Section_mesh_modules.txt")
    return sorted(set(re.findall(r'"([a-z_/]+)"_mesh_module', text)))


def manual_extras(doc: Path) -> dict[str, list[str]]:
    """Word lists of the manual's syntax blocks: unit styles (units.txt), dump custom attributes and
    mesh dump identifiers (dump.txt)."""
    out = {}
    units = re.search(r"style = (.*?) :ul", _read_doc(doc, "units.txt"))
    out["units"] = sorted(re.findall(r"\{([a-z]+)\}", units.group(1))) if units else []
    dump = _read_doc(doc, "dump.txt")
    custom = re.search(r"\{custom\} args = list of atom attributes\s+possible attributes = (.*?):pre", dump, re.S)
    out["dump_custom_attributes"] = sorted({w.strip().replace("\\", "") for w in custom.group(1).split(",")}
                                           - {""}) if custom else []
    ident = re.search(r"dump-identifier = (.*)", dump)
    out["mesh_dump_identifiers"] = sorted(re.findall(r"'([a-z]+)'", ident.group(1))) if ident else []
    return out


def library_commands(binary: str) -> list[str]:
    lib = None
    try:
        ldd = subprocess.run(["ldd", shutil.which(binary) or binary], capture_output=True, text=True).stdout
        m = re.search(r"=>\s*(\S*libliggghts\S*)", ldd)
        lib = m and m.group(1)
    except OSError:
        pass
    if not lib or not Path(lib).is_file():
        return []
    data = Path(lib).read_bytes()
    names = re.findall(rb"Illegal ([a-z_]+) command", data) + re.findall(rb"\0([a-z_]+) expects ", data)
    return sorted({m.decode() for m in names})


def probe(binary: str, word: str, tmp: Path) -> bool:
    """True if the binary knows `word` as a command (anything but 'Unknown command')."""
    if word in ("quit", "clear", "shell", "log", "include", "jump", "next", "label", "run"):
        return True  # harmless to keep: these are input.cpp's own; running them bare proves nothing
    deck = tmp / "in.probe"
    deck.write_text(word + "\n")
    proc = subprocess.run([binary, "-in", str(deck), "-log", "none", "-echo", "none"], capture_output=True,
                          text=True, errors="replace", cwd=tmp, timeout=60, stdin=subprocess.DEVNULL)
    return "Unknown command" not in proc.stdout + proc.stderr


def generate(binary: str, doc: Path) -> dict:
    with tempfile.TemporaryDirectory() as t:   # `liggghts -h` writes a log.liggghts where it runs
        help_text = subprocess.run([binary, "-h"], capture_output=True, text=True, timeout=60,
                                   stdin=subprocess.DEVNULL, cwd=t).stdout
        styles = parse_help(help_text)
        version = re.search(r"\((Version[^,)]*)", help_text)
        candidates = set(manual_commands(doc)) | set(styles.get("command_styles", [])) | set(library_commands(binary))
        known = sorted(w for w in candidates if probe(binary, w, Path(t)))
    return {
        "_generated_by": "python -m demdeck.lint.gen_styles (demdeck/lint/gen_styles.py): styles parsed "
                         "from `liggghts -h`; commands = manual list + command styles + the library's "
                         "'Illegal X command' names, each kept only if the binary does not answer "
                         "'Unknown command'; mesh modules, unit styles, dump custom attributes and mesh dump identifiers from the manual's "
                         "syntax blocks (Section_mesh_modules, units, dump)",
        "_engine": version.group(1) if version else "LIGGGHTS",
        "_rejected_candidates": sorted(candidates - set(known)),
        "commands": known,
        "mesh_modules": mesh_modules(doc),
        **manual_extras(doc),
        **{k: v for k, v in styles.items() if k != "command_styles"},
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--liggghts", default="liggghts")
    ap.add_argument("--doc", type=Path, default=Path("/usr/share/doc/liggghts/doc"))
    ap.add_argument("--out", type=Path, default=OUT)
    a = ap.parse_args(argv)
    data = generate(a.liggghts, a.doc)
    a.out.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    print(f"wrote {a.out}: {len(data['commands'])} commands, {len(data.get('fix', []))} fix styles")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
