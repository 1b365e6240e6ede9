"""Parsers on real LIGGGHTS 3.8 / LAMMPS outputs (tests/data, made by scripts/make_parser_fixtures.sh).

Damaged inputs are made at test time from the real fixtures (cut or edited copies in tmp_path).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from demdeck.errors import ParseError
from demdeck.parsers import (first_nan, group_series, lost_atoms, mesh_stress, mesh_stress_series,
                             read_avetime, read_log, read_mesh_vtk, read_particles_vtk, read_stl,
                             read_thermo, series, step_from_name, vtk_kind, wall_position_series)
from demdeck.parsers.stl import unit_axis
from demdeck.parsers.vtk import validate_legacy_vtk

DATA = Path(__file__).resolve().parents[1] / "data"
RUN = DATA / "liggghts_run"
HAND = DATA / "hand_deck"
LOGS = DATA / "logs"
BIN = DATA / "vtk_binary"


def cut(src: Path, tmp_path: Path, n: int, name: str | None = None) -> Path:
    """A copy of ``src`` cut to its first ``n`` bytes (negative: drop the last -n bytes)."""
    data = src.read_bytes()
    out = tmp_path / (name or src.name)
    out.write_bytes(data[:n])
    return out


def edited(src: Path, tmp_path: Path, old: str, new: str, count: int = 1) -> Path:
    text = src.read_bytes().decode("latin-1")
    assert old in text, old
    out = tmp_path / src.name
    out.write_bytes(text.replace(old, new, count).encode("latin-1"))
    return out


def thermo_at(step: int, column: str) -> float:
    """The thermo value printed at ``step`` (the last run's row where a step repeats)."""
    t = read_thermo(RUN / "log.liggghts").drop_duplicates("step", keep="last").set_index("step")
    return float(t.loc[step, column])


def assert_names(exc: pytest.ExceptionInfo, path: Path, line: int | None = None) -> None:
    assert exc.value.path == str(path)
    assert str(path) in str(exc.value)
    if line is not None:
        assert exc.value.line == line


# ---------------------------------------------------------------- file names and series
def test_step_from_name_and_numeric_sort(tmp_path):
    assert step_from_name("post/mesh_lower_2000.vtk") == 2000
    assert step_from_name("dump400.stl") == 400
    with pytest.raises(ParseError):
        step_from_name("post/mesh.vtk")
    items = series("post/mesh_lower_*.vtk", RUN)
    steps = [s for s, _ in items]
    assert steps == sorted(steps) and steps[:4] == [0, 4000, 8000, 12000] and steps[-1] == 80000
    assert len(items) == 21
    by_text = sorted(p.name for _, p in items)
    assert by_text[:3] == ["mesh_lower_0.vtk", "mesh_lower_12000.vtk", "mesh_lower_16000.vtk"]  # why we sort on numbers
    # the '*' stands for digits only, and the same step twice is an error
    for n in ("mesh_400.vtk", "mesh_2000.vtk", "mesh_upper_400.vtk"):
        shutil.copy(RUN / "post/mesh_upper_4000.vtk", tmp_path / n)
    assert [s for s, _ in series("mesh_*.vtk", tmp_path)] == [400, 2000]
    assert series("nothing_*.vtk", tmp_path) == []
    shutil.copy(RUN / "post/mesh_upper_4000.vtk", tmp_path / "mesh_0400.vtk")
    with pytest.raises(ParseError, match="two files for step 400"):
        series("mesh_*.vtk", tmp_path)


def test_group_series_by_prefix():
    vtk = group_series(HAND / "post", "vtk")
    assert set(vtk) == {"mesh", "particles", "particles_boundingBox"}
    assert [s for s, _ in vtk["mesh"]][:3] == [0, 8000, 16000]
    assert set(group_series(HAND / "post", "stl")) == {"upper"}
    assert set(group_series(RUN / "post", "vtk")) == {"mesh_lower", "mesh_upper", "particles",
                                                       "particles_boundingBox"}


# ---------------------------------------------------------------- logs
def test_liggghts_log():
    log = read_log(RUN / "log.liggghts")
    assert (log.engine, log.version) == ("liggghts", "3.8.0")
    t = log.thermo
    # names from the echoed thermo_style, not the 8-character header ("mesh_upp" twice)
    assert list(t.columns) == ["run", "step", "atoms", "ke", "f_mesh_lower[3]", "f_mesh_upper[3]",
                               "f_mesh_upper[12]"]
    assert log.runs[0].header[-2:] == ("mesh_upp", "mesh_upp")
    assert t["step"].dtype == np.int64
    assert len(log.runs) == 2 and all(r.complete for r in log.runs)
    assert (log.runs[0].first_step, log.runs[0].last_step) == (0, 4000)
    assert (log.runs[1].first_step, log.runs[1].last_step) == (4000, 80000)
    # INFO / insertion / WARNING lines inside the first block are skipped, the warning collected
    assert t[t["run"] == 0]["step"].tolist() == [0, 4000]
    assert any("Less insertions than requested" in w.text for w in log.warnings)
    # the first row of run 1 repeats the last of run 0
    assert t.iloc[1, 1:].equals(t.iloc[2, 1:])
    last = t.iloc[-1]
    assert last["step"] == 80000 and last["f_mesh_upper[3]"] == pytest.approx(3.9999963)
    assert last["f_mesh_upper[12]"] == pytest.approx(0.0014247914)
    assert log.dt_s == 2e-8 and log.timesteps[0].step == 0
    assert log.finished and not log.errors and not log.truncated
    assert lost_atoms(log) is None and first_nan(log) is None


def test_screen_capture_uses_header_names():
    t = read_thermo(RUN / "screen.txt")  # no echoed commands: header words, repeats numbered
    assert list(t.columns) == ["run", "step", "Atoms", "KinEng", "mesh_low", "mesh_upp", "mesh_upp.1"]
    ref = read_thermo(RUN / "log.liggghts")
    assert np.array_equal(t.to_numpy(), ref.to_numpy())
    assert read_log(RUN / "screen.txt").timesteps == ()


def test_hand_deck_log_one_step_run():
    log = read_log(HAND / "log.liggghts")
    assert [(r.first_step, r.last_step) for r in log.runs] == [(0, 1), (1, 80000)]
    assert list(log.thermo.columns)[-3:] == ["f_fav[1]", "f_fav[2]", "f_fav[3]"]
    assert log.dt_s == 2e-8


def test_lammps_log():
    log = read_log(DATA / "lammps_run/log.lammps")
    assert (log.engine, log.version) == ("lammps", "22 Jul 2025 - Update 4")
    assert list(log.thermo.columns) == ["run", "step", "atoms", "ke", "v_lfz", "v_ufz", "v_uz"]
    assert log.thermo["step"].iloc[-1] == 40000 and log.dt_s == 2e-8 and log.finished
    assert log.thermo["v_uz"].iloc[-1] == pytest.approx(0.0025 - 0.5 * 40000 * 2e-8)


def test_lost_atoms_error_message():
    log = read_log(LOGS / "liggghts_lost_error.log")
    assert not log.finished and len(log.errors) == 1
    lost = lost_atoms(log)
    assert lost.source == "message" and lost.step == 100 and lost.line == log.errors[0].line
    assert (lost.original, lost.current) == (3, 3)  # LIGGGHTS 3.8 prints wrong counts (5 atoms, 2 left)
    assert log.runs[-1].complete is False


def test_lost_atoms_from_thermo_drop():
    log = read_log(LOGS / "liggghts_lost_warn.log")
    lost = lost_atoms(log)
    assert (lost.source, lost.step, lost.original, lost.current) == ("thermo", 200, 5, 3)


def test_nan_in_thermo():
    log = read_log(LOGS / "liggghts_nan.log")
    nan = first_nan(log)
    assert nan.step == 0 and nan.columns == ("v_bad",)
    assert np.isnan(log.thermo["v_bad"]).all()


def test_aborted_run_logs():
    empty = read_log(LOGS / "liggghts_abort.log")  # error->one: the log buffer was never flushed
    assert empty.empty and not empty.finished and empty.thermo.empty
    screen = read_log(LOGS / "liggghts_abort_screen.txt")  # captured with stdbuf -oL
    assert screen.engine == "liggghts" and len(screen.errors) == 1
    msg = screen.errors[0].text
    assert msg.startswith("ERROR on proc 0: Cannot open mesh file") and "\ufffd" in msg  # invalid bytes
    unknown = read_log(LOGS / "liggghts_unknown_command.log")
    assert unknown.errors[0].text.startswith('ERROR: Invalid fix style: "no/such/style"')
    assert unknown.runs == () and not unknown.finished


def test_truncated_log(tmp_path):
    src = RUN / "log.liggghts"
    text = src.read_bytes()
    k = text.index(b"   80000       77")
    p = cut(src, tmp_path, k + 30)  # in the middle of the last thermo row
    with pytest.raises(ParseError, match="truncated") as e:
        read_log(p)
    assert_names(e, p, text[:k].count(b"\n") + 1)
    log = read_log(p, allow_truncated=True)
    assert log.truncated and not log.finished and log.thermo["step"].iloc[-1] == 76000
    assert log.runs[-1].complete is False
    # a cut in the echoed input is harmless for the data but flagged
    q = cut(src, tmp_path, text.index(b"pair_style") + 4, "log2.liggghts")
    assert read_log(q).truncated


def test_corrupted_log_rows(tmp_path):
    src = RUN / "log.liggghts"
    lines = src.read_text().split("\n")
    lineno = next(i for i, l in enumerate(lines, 1) if l.startswith("   56000"))
    p = edited(src, tmp_path, "3.6752381e-06", "3.67x2381e-06")
    with pytest.raises(ParseError, match="not a number") as e:
        read_log(p)
    assert_names(e, p, lineno)
    p = edited(src, tmp_path, "   0.0014996448 \n", "\n")  # a row missing a field
    with pytest.raises(ParseError, match="5 fields, the header") as e:
        read_log(p)
    assert_names(e, p, lineno)


def test_log_missing_file(tmp_path):
    with pytest.raises(ParseError, match="cannot read") as e:
        read_log(tmp_path / "log.liggghts")
    assert_names(e, tmp_path / "log.liggghts")


# ---------------------------------------------------------------- mesh VTK
def _hand_parse_vtk(path: Path):
    """The legacy ASCII file parsed with plain numpy, independently of the module under test."""
    toks = path.read_text().split()
    i = toks.index("POINTS")
    n = int(toks[i + 1])
    pts = np.array(toks[i + 3:i + 3 + 3 * n], dtype=float).reshape(n, 3)
    j = toks.index("POLYGONS")
    nconn = int(toks[j + 2])
    k = toks.index("CONNECTIVITY")
    conn = np.array(toks[k + 2:k + 2 + nconn], dtype=int).reshape(-1, 3)
    arrays = {}
    for name in ("normal_stress_average", "shear_stress_average"):
        a = toks.index(name)
        m = int(toks[a + 2])
        arrays[name] = np.array(toks[a + 4:a + 4 + m], dtype=float)
    tri = pts[conn]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    return area, arrays


@pytest.mark.parametrize("name", ["mesh_upper_56000.vtk", "mesh_upper_80000.vtk", "mesh_lower_80000.vtk"])
def test_area_weighted_stress_equals_hand_computation(name):
    path = RUN / "post" / name
    area, arr = _hand_parse_vtk(path)
    ms = mesh_stress(path)
    assert ms.n_cells == 8 and ms.step == int(name.split("_")[-1].split(".")[0])
    assert ms.area_m2 == pytest.approx(area.sum(), rel=1e-6) and ms.area_m2 == pytest.approx(4e-6, rel=1e-6)
    assert not ms.area_from_file and ms.force_n is None
    sn = (arr["normal_stress_average"] * area).sum() / area.sum()
    st = (arr["shear_stress_average"] * area).sum() / area.sum()
    assert sn > 0 and ms.normal_stress_pa == pytest.approx(sn, rel=1e-6)
    assert ms.shear_stress_pa == pytest.approx(st, rel=1e-6)


def test_normal_stress_average_is_instantaneous():
    """sum(sigma_n*A) at a dump step equals the wall force printed by thermo at that same step, and not
    the fix ave/time mean over the interval ending there: LIGGGHTS' 'average' is over area, not time."""
    thermo = read_thermo(RUN / "log.liggghts").drop_duplicates("step", keep="last").set_index("step")
    avg = read_avetime(RUN / "post/wall_forces.txt").set_index("step")
    for step in (56000, 64000, 80000):
        for wall in ("lower", "upper"):
            ms = mesh_stress(RUN / f"post/mesh_{wall}_{step}.vtk")
            fz = thermo.loc[step, f"f_mesh_{wall}[3]"]
            assert ms.normal_stress_pa * ms.area_m2 == pytest.approx(abs(fz), rel=2e-6)
    ms = mesh_stress(RUN / "post/mesh_upper_56000.vtk")
    assert abs(ms.normal_stress_pa * ms.area_m2 - avg.loc[56000, "f_mesh_upper[3]"]) > 0.1


def test_mesh_series():
    df = mesh_stress_series("post/mesh_upper_*.vtk", RUN)
    assert list(df.columns) == ["step", "normal_stress_pa", "shear_stress_pa", "area_m2", "n_cells"]
    assert df["step"].is_monotonic_increasing and len(df) == 21
    assert df["normal_stress_pa"].iloc[0] == 0 and df["normal_stress_pa"].iloc[-1] == pytest.approx(1e6, rel=1e-3)


def test_binary_vtk_reads_to_the_same_numbers():
    for step in (40000, 80000):
        a = read_mesh_vtk(BIN / f"mesh_upper_bin_{step}.vtk")
        b = read_mesh_vtk(BIN / f"mesh_upper_ascii_{step}.vtk")
        assert set(a.cell_data) == {"normal_stress_average", "shear_stress_average", "stress", "area"}
        for k in a.cell_data:
            assert np.allclose(a.cell_data[k], b.cell_data[k], rtol=1e-10, atol=1e-6)
        assert np.allclose(a.points, b.points, rtol=0, atol=5e-9)  # ASCII prints floats with 6 digits
        sa, sb = mesh_stress(BIN / f"mesh_upper_bin_{step}.vtk"), mesh_stress(BIN / f"mesh_upper_ascii_{step}.vtk")
        assert sa.area_from_file and sa.area_m2 == pytest.approx(4e-6, rel=1e-12)
        assert sa.normal_stress_pa == pytest.approx(sb.normal_stress_pa, rel=1e-10)
        # the conventional dump of the same step (no 'area' array) agrees
        sc = mesh_stress(RUN / f"post/mesh_upper_{step}.vtk")
        assert sc.normal_stress_pa == pytest.approx(sa.normal_stress_pa, rel=1e-6)
        # 'stresscomponents' gives the signed net force: equal to thermo's f_mesh_upper[1..3] here
        assert sa.force_n[2] > 0
    assert mesh_stress(BIN / "mesh_upper_bin_80000.vtk").force_n[2] == pytest.approx(
        thermo_at(80000, "f_mesh_upper[3]"), rel=1e-6)


def test_vtk_kind():
    assert vtk_kind(RUN / "post/mesh_lower_0.vtk") == "mesh"
    assert vtk_kind(BIN / "mesh_upper_bin_0.vtk") == "mesh"
    assert vtk_kind(RUN / "post/particles_80000.vtk") == "particles"
    assert vtk_kind(RUN / "post/particles_0.vtk") == "particles"  # no points yet
    assert vtk_kind(BIN / "particles_bin_80000.vtk") == "particles"
    assert vtk_kind(RUN / "post/particles_boundingBox_0.vtk") == "other"


def test_mesh_reader_refuses_other_dumps():
    with pytest.raises(ParseError, match="not a mesh dump"):
        read_mesh_vtk(RUN / "post/particles_80000.vtk")
    with pytest.raises(ParseError, match="RECTILINEAR_GRID"):
        read_mesh_vtk(RUN / "post/particles_boundingBox_0.vtk")
    with pytest.raises(ParseError, match="POLYDATA"):
        read_particles_vtk(RUN / "post/particles_boundingBox_0.vtk")
    with pytest.raises(ParseError, match="mesh dump, not a particle dump"):
        read_particles_vtk(RUN / "post/mesh_upper_80000.vtk")


@pytest.mark.parametrize("src", [RUN / "post/mesh_upper_80000.vtk", BIN / "mesh_upper_bin_80000.vtk",
                                 BIN / "mesh_upper_ascii_80000.vtk"])
def test_truncated_mesh_vtk_raises(tmp_path, src):
    size = src.stat().st_size
    for n in (0, 40, 120, size // 3, size // 2, size - 60, size - 8, size - 1):
        p = cut(src, tmp_path, n)
        with pytest.raises(ParseError) as e:
            mesh_stress(p)
        assert_names(e, p)


def test_truncated_particle_vtk_raises(tmp_path):
    for src in (RUN / "post/particles_80000.vtk", BIN / "particles_bin_80000.vtk"):
        data = src.read_bytes()
        cuts = [data.index(b"POINT_DATA"), data.index(b"POINT_DATA") + 14, len(data) // 2, len(data) - 1]
        for n in cuts:
            p = cut(src, tmp_path, n)
            with pytest.raises(ParseError) as e:
                read_particles_vtk(p)
            assert_names(e, p)


def test_corrupted_mesh_vtk_raises(tmp_path):
    src = RUN / "post/mesh_upper_80000.vtk"
    lines = src.read_text().split("\n")
    bad_line = next(i for i, l in enumerate(lines, 1) if "1504907.2774" in l)
    p = edited(src, tmp_path, "1504907.2774", "15049x7.2774")
    with pytest.raises(ParseError, match="not a number") as e:
        mesh_stress(p)
    assert_names(e, p, bad_line)
    p = edited(src, tmp_path, "CELL_DATA 8", "CELL_DATA 9")
    with pytest.raises(ParseError, match="CELL_DATA 9") as e:
        mesh_stress(p)
    assert_names(e, p)
    p = edited(src, tmp_path, "POINTS 24 float", "POINTS 25 float")
    with pytest.raises(ParseError) as e:
        mesh_stress(p)
    assert_names(e, p)
    p = edited(src, tmp_path, "shear_stress_average", "shear_stress_averagX")
    with pytest.raises(ParseError, match="shear_stress_average") as e:
        mesh_stress(p)
    # binary: a flipped declared size no longer matches the bytes
    b = BIN / "mesh_upper_bin_80000.vtk"
    p = tmp_path / "bin_80000.vtk"
    p.write_bytes(b.read_bytes().replace(b"area 1 8 double", b"area 1 9 double"))
    with pytest.raises(ParseError) as e:
        mesh_stress(p)
    assert_names(e, p)


def test_validate_reports_structure():
    v = validate_legacy_vtk(BIN / "mesh_upper_bin_80000.vtk")
    assert v.binary and v.version == "5.1" and v.points_dtype == "f4" and v.n_points == 24
    assert v.cell_data["stress"].shape == (8, 3)
    assert len(v.cells["POLYGONS"][0]) == 9


# ---------------------------------------------------------------- particle VTK
def test_particles_vtk():
    df = read_particles_vtk(RUN / "post/particles_80000.vtk")
    assert len(df) == 77 and (df["step"] == 80000).all()
    assert list(df.columns) == ["step", "x", "y", "z", "id", "type", "vx", "vy", "vz", "fx", "fy", "fz",
                                "radius", "omegax", "omegay", "omegaz"]
    assert df["id"].dtype == np.int64 and df["id"].is_unique and (df["type"] == 1).all()
    assert np.allclose(df["radius"], 2e-4)
    assert df["z"].max() < 0.0014248 - 1.9e-4  # all below the upper plate
    empty = read_particles_vtk(RUN / "post/particles_0.vtk")
    assert empty.empty and list(empty.columns) == ["step", "x", "y", "z"]
    a = read_particles_vtk(BIN / "particles_bin_80000.vtk")
    b = read_particles_vtk(BIN / "particles_ascii_80000.vtk")
    assert np.array_equal(a["id"], b["id"]) and np.allclose(a[["x", "y", "z"]], b[["x", "y", "z"]], atol=5e-9)
    # the binary dump (full single precision) and the ASCII one of the same step (6 digits) agree
    assert np.allclose(a.set_index("id")["x"].sort_index(), df.set_index("id")["x"].sort_index(), atol=5e-9)


# ---------------------------------------------------------------- STL
def test_stl_wall_position():
    w = read_stl(RUN / "post/wall_upper_80000.stl")
    assert w.n_facets == 8 and w.step == 80000
    assert w.area_m2 == pytest.approx(4e-6) and w.normal_coherence == pytest.approx(1.0)
    assert np.allclose(np.abs(w.normal), [0, 0, 1])
    assert w.centroid_m[2] == pytest.approx(thermo_at(80000, "f_mesh_upper[12]"), abs=1e-8)
    assert w.centroid_m[0] == pytest.approx(0, abs=1e-12)
    df = wall_position_series("post/wall_upper_*.stl", RUN, axis=[0, 0, -1])
    assert df["step"].is_monotonic_increasing and len(df) == 21
    assert df["position_m"].iloc[0] == pytest.approx(0.0025) and (df["position_m"].diff().dropna() <= 1e-12).all()
    assert list(unit_axis([0, 0, -2])) == [0, 0, 1]


def test_truncated_and_corrupted_stl_raise(tmp_path):
    src = RUN / "post/wall_upper_80000.stl"
    size = src.stat().st_size
    for n in (0, 10, size // 2, size - 30, size - 1):
        p = cut(src, tmp_path, n)
        with pytest.raises(ParseError) as e:
            read_stl(p)
        assert_names(e, p)
    text = src.read_text().split("\n")
    line = next(i for i, l in enumerate(text, 1) if "vertex" in l)
    p = edited(src, tmp_path, "vertex -0.001 -0.001", "vertex -0.0x1 -0.001")
    with pytest.raises(ParseError, match="not a number") as e:
        read_stl(p)
    assert_names(e, p, line)
    p = edited(src, tmp_path, "    endloop\n  endfacet\n", "    endloop\n", 1)
    with pytest.raises(ParseError, match="endfacet") as e:
        read_stl(p)
    assert_names(e, p)


# ---------------------------------------------------------------- ave/time
def test_avetime_with_manifest_names():
    cols = ["lower.fx", "lower.fy", "lower.fz", "upper.fx", "upper.fy", "upper.fz", "upper.x", "upper.y", "upper.z"]
    df = read_avetime(RUN / "post/wall_forces.txt", cols)
    assert list(df.columns) == ["step"] + cols and df["step"].dtype == np.int64
    assert df["step"].tolist() == list(range(4000, 80001, 4000))
    last = df.iloc[-1]
    assert (last["lower.fz"], last["upper.fz"], last["upper.z"]) == (-3.92522, 3.99891, 0.0014248)
    raw = read_avetime(RUN / "post/wall_forces.txt")
    assert list(raw.columns)[1:4] == ["f_mesh_lower[1]", "f_mesh_lower[2]", "f_mesh_lower[3]"]
    lmp = read_avetime(DATA / "lammps_run/post/wall_forces.txt")
    assert list(lmp.columns)[-1] == "v_uz" and lmp["v_uz"].iloc[0] == pytest.approx(0.00248999)
    with pytest.raises(ParseError, match="9 values, 2 column names"):
        read_avetime(RUN / "post/wall_forces.txt", ["a", "b"])


def test_truncated_and_corrupted_avetime_raise(tmp_path):
    src = RUN / "post/wall_forces.txt"
    p = cut(src, tmp_path, -3)  # the last row lost its end: "0.00142" of "0.0014248"
    with pytest.raises(ParseError, match="truncated") as e:
        read_avetime(p)
    assert_names(e, p, 22)
    p = cut(src, tmp_path, 0)
    with pytest.raises(ParseError, match="empty") as e:
        read_avetime(p)
    assert_names(e, p)
    p = edited(src, tmp_path, "3.99891 0 0", "3.99891 0")
    with pytest.raises(ParseError, match="8 values, expected 9") as e:
        read_avetime(p)
    assert_names(e, p, 22)
    p = edited(src, tmp_path, "-3.92522", "-3.9z522")
    with pytest.raises(ParseError, match="not a number") as e:
        read_avetime(p)
    assert_names(e, p, 22)
    p = edited(src, tmp_path, "\n80000 ", "\n76000 ")
    with pytest.raises(ParseError, match="steps must increase") as e:
        read_avetime(p)
    assert_names(e, p, 22)


def test_signal_message_between_two_values_of_a_thermo_row(tmp_path):
    """LIGGGHTS' "SIGINT/SIGTERM caught" line can cut a screen row after a value's trailing spaces (seen in
    a real screen capture): the row is rejoined; a complete row before the message is left alone."""
    from demdeck.parsers import read_log

    head = "Step Atoms KinEng CPU \n   24000      132  3.1805425e-06     0.86251598 \n"
    msg = "SIGINT/SIGTERM caught - Writing restart on next occasion and quitting after that.\n"
    cut = tmp_path / "cut.txt"
    cut.write_text(head + "   24500      132   3.279128e-06     \n" + msg + "0.88366223 \n"
                   "   25000      132  3.2676561e-06     0.90753054 \n")
    t = read_log(cut).thermo
    assert t["step"].tolist() == [24000, 24500, 25000] and t["CPU"].iloc[1] == pytest.approx(0.88366223)
    whole = tmp_path / "whole.txt"
    whole.write_text(head + msg + "   25000      132  3.2676561e-06     0.90753054 \n")
    assert read_log(whole).thermo["step"].tolist() == [24000, 25000]
