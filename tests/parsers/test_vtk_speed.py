"""The fast VTK paths: dumps parsed once, by demdeck's walk (no second read by VTK), and series read
by a pool of workers (threads or processes). Both must give exactly what the plain readers give (see the
vtk module docstring); the speed itself is measured by `python -m bench parsing`.
"""

from __future__ import annotations

import shutil
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import pyvista as pv
from vtkmodules.util.numpy_support import vtk_to_numpy

from demdeck.errors import ParseError
from demdeck.parsers import mesh_stress_series, read_particles_series, read_particles_vtk, series, vtk_kind
from demdeck.parsers import vtk as vtk_mod
from demdeck.parsers.vtk import validate_legacy_vtk

DATA = Path(__file__).resolve().parents[1] / "data"
RUN = DATA / "liggghts_run"
BIN = DATA / "vtk_binary"

ASCII_DUMPS = sorted(p for p in DATA.rglob("*.vtk")
                     if b"\nASCII\n" in p.read_bytes()[:200] and vtk_kind(p) in ("mesh", "particles"))
BINARY_DUMPS = sorted(p for p in DATA.rglob("*.vtk")
                      if b"\nBINARY\n" in p.read_bytes()[:200] and vtk_kind(p) in ("mesh", "particles"))
_CELLS = {"VERTICES": "GetVerts", "POLYGONS": "GetPolys"}


def test_the_fixtures_cover_both_kinds():
    kinds = {vtk_kind(p) for p in ASCII_DUMPS}
    assert kinds == {"mesh", "particles"} and len(ASCII_DUMPS) >= 40 and BINARY_DUMPS


@pytest.mark.parametrize("path", ASCII_DUMPS + BINARY_DUMPS, ids=lambda p: str(p.relative_to(DATA)))
def test_walk_gives_pyvistas_numbers(path):
    """On every real dump, the walk's numbers (the numbers of record for ASCII) are pyvista's, value for
    value: points, cells and every array."""
    ref = validate_legacy_vtk(path)
    mesh = pv.read(path)
    assert np.array_equal(ref.points, np.asarray(mesh.points, dtype=np.float64).reshape(-1, 3))
    assert set(ref.cells) <= set(_CELLS)
    for kw, (offsets, conn) in ref.cells.items():
        cells = getattr(mesh, _CELLS[kw])()
        assert np.array_equal(offsets, vtk_to_numpy(cells.GetOffsetsArray()))
        assert np.array_equal(conn, vtk_to_numpy(cells.GetConnectivityArray()))
    for ours, theirs in ((ref.cell_data, mesh.cell_data), (ref.point_data, mesh.point_data)):
        assert set(ours) == set(theirs.keys())
        for name, vals in ours.items():
            assert np.array_equal(vals, np.asarray(theirs[name], dtype=np.float64), equal_nan=True), name


def test_ascii_table_is_the_binary_one():
    """The same step dumped both ways: the same table, but for the digits ASCII does not print."""
    a = read_particles_vtk(BIN / "particles_ascii_80000.vtk")
    b = read_particles_vtk(BIN / "particles_bin_80000.vtk")
    assert list(a.columns) == list(b.columns) and np.array_equal(a["id"], b["id"])
    assert np.allclose(a.to_numpy(np.float64), b.to_numpy(np.float64), rtol=1e-5, atol=5e-9)


# ---------------------------------------------------------------- strictness the walk now holds alone
def _first_value_after(src: Path, tmp_path: Path, header: bytes, new: bytes) -> tuple[Path, int]:
    """A copy of `src` whose first value after the line `header` reads `new`; and that value's line."""
    data = src.read_bytes()
    k = data.index(b"\n", data.index(b"\n" + header + b"\n") + 1) + 1
    end = data.index(b" ", k)
    out = tmp_path / src.name
    out.write_bytes(data[:k] + new + data[end:])
    return out, data.count(b"\n", 0, k) + 1


@pytest.mark.parametrize("bad, match", [(b"5.0", "not an integer"), (b"+5", "not an integer"),
                                        (b"1e3", "not an integer"), (b"3000000000", "out of range"),
                                        (b"1_0", "not a number"), ("\u0663".encode(), "not a number")])
def test_integer_arrays_take_integers_only(tmp_path, bad, match):
    p, line = _first_value_after(RUN / "post/particles_80000.vtk", tmp_path, b"id 1 77 int", bad)
    with pytest.raises(ParseError, match=match) as e:
        read_particles_vtk(p)
    assert e.value.path == str(p) and e.value.line == line


def test_points_are_single_precision_and_nan_is_kept(tmp_path):
    src = RUN / "post/particles_80000.vtk"
    p, _ = _first_value_after(src, tmp_path, b"POINTS 77 float", b"0.1000000000001")
    assert read_particles_vtk(p)["x"].iloc[0] == float(np.float32(0.1))
    p, _ = _first_value_after(src, tmp_path, b"POINTS 77 float", b"nan")
    assert np.isnan(read_particles_vtk(p)["x"].iloc[0])


# ---------------------------------------------------------------- series on worker processes
@pytest.fixture
def spy_pool(monkeypatch):
    """Records the kind of each pool a series read starts; makes every series large enough for one."""
    started = []

    def spy(cls):
        class Spy(cls):
            def __init__(self, *args, **kwargs):
                started.append(cls.__name__)
                super().__init__(*args, **kwargs)
        return Spy

    for cls in (ProcessPoolExecutor, ThreadPoolExecutor):
        monkeypatch.setattr(vtk_mod, cls.__name__, spy(cls))
    monkeypatch.setattr(vtk_mod, "PARALLEL_MIN_S", 0.0)
    return started


#: particle series (copies of the real dumps, an empty one first): ASCII, and binary and ASCII mixed
SERIES = [[RUN / "post/particles_0.vtk"] + [RUN / "post/particles_40000.vtk", RUN / "post/particles_80000.vtk"] * 3,
          [BIN / "particles_bin_0.vtk", BIN / "particles_bin_80000.vtk", BIN / "particles_ascii_80000.vtk"] * 2]


def _particle_series(tmp_path: Path, files: list[Path]) -> Path:
    d = tmp_path / "parts"
    d.mkdir(parents=True)
    for k, src in enumerate(files):
        shutil.copy(src, d / f"p_{k * 100}.vtk")
    return d


def test_parallel_series_equals_serial(tmp_path, spy_pool):
    serial = mesh_stress_series("post/mesh_upper_*.vtk", RUN, workers=1)
    assert not spy_pool
    parallel = mesh_stress_series("post/mesh_upper_*.vtk", RUN, workers=2)
    assert spy_pool == ["ProcessPoolExecutor"] and len(parallel) == 21
    pd.testing.assert_frame_equal(parallel, serial)

    for k, files in enumerate(SERIES):
        d = _particle_series(tmp_path / str(k), files)
        serial = read_particles_series("p_*.vtk", d, workers=1)
        parallel = read_particles_series("p_*.vtk", d, workers=2)
        pd.testing.assert_frame_equal(parallel, serial)
        tables = [read_particles_vtk(p) for _, p in series("p_*.vtk", d)]
        pd.testing.assert_frame_equal(parallel, pd.concat([t for t in tables if len(t)], ignore_index=True))
        assert parallel["id"].dtype == np.int64 and parallel["step"].is_monotonic_increasing
    assert sorted(parallel["step"].unique()) == [100, 200, 400, 500]
    assert spy_pool[1:] == ["ThreadPoolExecutor"] * 2


def test_small_series_are_read_serially(monkeypatch):
    started = []
    for name in ("ProcessPoolExecutor", "ThreadPoolExecutor"):
        monkeypatch.setattr(vtk_mod, name, lambda *a, **k: started.append(a))
    mesh_stress_series("post/mesh_upper_*.vtk", RUN, workers=2)  # 21 files of 1 kB
    read_particles_series("post/particles_*.vtk", RUN, workers=2)
    assert not started


def test_parse_error_pickles_whole():
    import pickle

    err = pickle.loads(pickle.dumps(ParseError("/x/mesh_1.vtk", "bad value", 12)))
    assert (type(err), err.path, err.line, err.message, str(err)) == (
        ParseError, "/x/mesh_1.vtk", 12, "bad value", "/x/mesh_1.vtk:12: bad value")


def test_empty_series():
    empty = read_particles_series("post/nothing_*.vtk", RUN)
    assert empty.empty and list(empty.columns) == ["step", "x", "y", "z"]
    assert mesh_stress_series("post/nothing_*.vtk", RUN).empty


@pytest.mark.parametrize("workers", [1, 2])
def test_damaged_file_in_a_series_is_named(tmp_path, spy_pool, workers):
    """The same ParseError (file, line, message) from a worker as from a serial read: the first damaged
    file in step order."""
    post = tmp_path / "post"
    shutil.copytree(RUN / "post", post)
    victim, later = post / "mesh_upper_40000.vtk", post / "mesh_upper_72000.vtk"
    data = victim.read_bytes()
    victim.write_bytes(data.replace(b"normal_stress_average 1 8 double\n", b"normal_stress_average 1 8 double\nx"))
    later.write_bytes(later.read_bytes()[:300])
    with pytest.raises(ParseError) as serial:
        vtk_mod.mesh_stress(victim)
    with pytest.raises(ParseError) as e:
        mesh_stress_series("post/mesh_upper_*.vtk", tmp_path, workers=workers)
    assert (e.value.path, e.value.line, str(e.value)) == (str(victim), serial.value.line, str(serial.value))
    assert serial.value.line is not None and bool(spy_pool) == (workers == 2)

    d = _particle_series(tmp_path, SERIES[0])
    bad = d / "p_300.vtk"
    bad.write_bytes(bad.read_bytes()[:-50])
    with pytest.raises(ParseError) as e:
        read_particles_series("p_*.vtk", d, workers=workers)
    assert e.value.path == str(bad)


def test_series_refuses_a_file_with_other_arrays(tmp_path):
    d = _particle_series(tmp_path, SERIES[0])
    renamed = d / "p_200.vtk"
    renamed.write_bytes(renamed.read_bytes().replace(b"\nradius 1 77 double", b"\nradiuT 1 77 double"))
    with pytest.raises(ParseError, match="arrays") as e:
        read_particles_series("p_*.vtk", d, workers=1)
    assert e.value.path == str(renamed)


def test_binary_dumps_are_read_once_too(monkeypatch):
    """BINARY dumps, like ASCII ones, are read once, by the walk (its numbers decoded from the same
    bytes): VTK never reads them on the way to a table, so there is no window between two reads
    (tests/parsers/test_vtk_one_pass.py)."""
    def no_vtk(path):
        raise AssertionError(f"VTK read {path}")

    monkeypatch.setattr(vtk_mod, "_vtk_read", no_vtk)
    assert vtk_mod.mesh_stress(BIN / "mesh_upper_bin_80000.vtk").n_cells > 0
    assert len(read_particles_vtk(BIN / "particles_bin_80000.vtk")) > 0
