#!/usr/bin/env bash
# Regenerate tests/data/ (the parser fixtures) by running the real engines on tiny decks.
#
#   scripts/make_parser_fixtures.sh            # needs liggghts (Debian LIGGGHTS 3.8) and .venv/bin/lmp
#
# Every file under tests/data/ except README.md and the two outputs.json manifests (written below by
# hand, to match the decks) is engine output.  Runs take about 5 s in total.  The numbers depend on the
# engine build; after regenerating, run the parser tests and review the diff.
set -euo pipefail

REPO=$(cd "$(dirname "$0")/.." && pwd)
DATA=$REPO/tests/data
LIGGGHTS=${LIGGGHTS:-liggghts}
LMP=${LMP:-$REPO/.venv/bin/lmp}
WORK=$(mktemp -d "${TMPDIR:-/tmp}/demdeck_fixtures.XXXXXX")
trap 'rm -rf "$WORK"' EXIT

# plate NAME Z HALF_WIDTH: a square plate of 8 triangles at height Z, normal +z, ASCII STL
plate() {
    python3 - "$@" <<'PY'
import sys
name, z, h = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
print(f"solid {name}")
for i in range(2):
    for j in range(2):
        x0, x1 = -h + i * h, -h + (i + 1) * h
        y0, y1 = -h + j * h, -h + (j + 1) * h
        for tri in (((x0, y0), (x1, y0), (x1, y1)), ((x0, y0), (x1, y1), (x0, y1))):
            print("facet normal 0 0 1\nouter loop")
            for x, y in tri:
                print(f"vertex {x:g} {y:g} {z:g}")
            print("endloop\nendfacet")
print(f"endsolid {name}")
PY
}

# common LIGGGHTS header: 2 mm x 2 mm cell, hertz/history, glass-like spheres, steel walls
liggghts_header() {
    cat <<'EOF'
atom_style granular
atom_modify map array
boundary m m m
newton off
communicate single vel yes
units si
hard_particles yes
region domain block -0.0011 0.0011 -0.0011 0.0011 -0.0002 0.0030 units box
create_box 2 domain
neighbor 0.00004 bin
neigh_modify delay 0
fix m1 all property/global youngsModulus peratomtype 7.0e10 2.0e11
fix m2 all property/global poissonsRatio peratomtype 0.17 0.30
fix m3 all property/global coefficientRestitution peratomtypepair 2 0.3 0.3 0.3 0.3
fix m4 all property/global coefficientFriction peratomtypepair 2 0.5 0.5 0.5 0.5
pair_style gran model hertz tangential history
pair_coeff * *
timestep 2e-8
fix gravi all gravity 9.81 vector 0 0 -1
fix xlo all wall/gran model hertz tangential history primitive type 2 xplane -0.001
fix xhi all wall/gran model hertz tangential history primitive type 2 xplane 0.001
fix ylo all wall/gran model hertz tangential history primitive type 2 yplane -0.001
fix yhi all wall/gran model hertz tangential history primitive type 2 yplane 0.001
EOF
}

liggghts_insert() {
    cat <<'EOF'
fix pts1 all particletemplate/sphere 15485863 atom_type 1 density constant 2650 radius constant 0.0002
fix pdd1 all particledistribution/discrete 32452843 1 pts1 1.0
region ins block -0.001 0.001 -0.001 0.001 0.0 0.0024 units box
fix ins all insert/pack seed 32452867 distributiontemplate pdd1 maxattempt 200 insert_every once overlapcheck yes all_in yes vel constant 0. 0. 0. region ins volumefraction_region 0.5
fix integr all nve/sphere
EOF
}

run_liggghts() {  # run_liggghts DIR: run in.deck there the way demdeck's runner does (never -screen none)
    (cd "$1" && "$LIGGGHTS" -in in.deck > screen.txt)
}

# ---------------------------------------------------------------- 1. demdeck-style LIGGGHTS run dir
R=$WORK/liggghts_run
mkdir -p "$R/meshes" "$R/post" "$R/vtk_binary"
plate lower 0.0 0.001 > "$R/meshes/lower.stl"
plate upper 0.0025 0.001 > "$R/meshes/upper.stl"
{
    echo "# demdeck-style fixture: 77 spheres, pack (servo stopped) then servo compression to 4 N (1 MPa)"
    liggghts_header
    cat <<'EOF'
fix mesh_lower all mesh/surface/stress file meshes/lower.stl type 2 stress on
fix mesh_upper all mesh/surface/stress/servo file meshes/upper.stl type 2 stress on com 0. 0. 0.0025 ctrlPV force axis 0. 0. 1. target_val -4.0 vel_max 1.0 kp 1.0 ki 0.0 kd 0.0
fix meshwalls all wall/gran model hertz tangential history mesh n_meshes 2 meshes mesh_lower mesh_upper
EOF
    liggghts_insert
    cat <<'EOF'
fix wf all ave/time 1 4000 4000 f_mesh_lower[1] f_mesh_lower[2] f_mesh_lower[3] f_mesh_upper[1] f_mesh_upper[2] f_mesh_upper[3] f_mesh_upper[10] f_mesh_upper[11] f_mesh_upper[12] file post/wall_forces.txt
thermo_style custom step atoms ke f_mesh_lower[3] f_mesh_upper[3] f_mesh_upper[12]
thermo 4000
thermo_modify norm no
dump vtk_lower all mesh/gran/VTK 4000 post/mesh_lower_*.vtk stress mesh_lower
dump vtk_upper all mesh/gran/VTK 4000 post/mesh_upper_*.vtk stress mesh_upper
dump stl_upper all stl 4000 post/wall_upper_*.stl mesh_upper
dump particles all custom/vtk 40000 post/particles_*.vtk id type x y z vx vy vz fx fy fz omegax omegay omegaz radius
# extra dumps for the binary-VTK check (not part of demdeck's convention)
dump bin_upper all mesh/gran/VTK 40000 vtk_binary/mesh_upper_bin_*.vtk stress stresscomponents area mesh_upper
dump_modify bin_upper binary yes
dump asc_upper all mesh/gran/VTK 40000 vtk_binary/mesh_upper_ascii_*.vtk stress stresscomponents area mesh_upper
dump bin_particles all custom/vtk 80000 vtk_binary/particles_bin_*.vtk id type x y z radius
dump_modify bin_particles binary yes
dump asc_particles all custom/vtk 80000 vtk_binary/particles_ascii_*.vtk id type x y z radius
# stage pack: 4000 steps
fix_modify mesh_upper servo/integrate stop
run 4000
# stage compress: 76000 steps, servo target 4.0 N
fix_modify mesh_upper servo/target_val -4.0
fix_modify mesh_upper servo/integrate start
run 76000
EOF
} > "$R/in.deck"
run_liggghts "$R"
cat > "$R/outputs.json" <<'EOF'
{
  "engine": "liggghts",
  "dt_s": 2e-08,
  "output_every": 4000,
  "total_steps": 80000,
  "walls": [
    {"name": "lower", "kind": "mesh", "area_m2": 4e-06, "inward_normal": [0, 0, 1],
     "vtk_pattern": "post/mesh_lower_*.vtk", "stl_pattern": null},
    {"name": "upper", "kind": "servo", "area_m2": 4e-06, "inward_normal": [0, 0, -1],
     "vtk_pattern": "post/mesh_upper_*.vtk", "stl_pattern": "post/wall_upper_*.stl"}
  ],
  "averages": {"file": "post/wall_forces.txt",
    "columns": ["lower.fx", "lower.fy", "lower.fz", "upper.fx", "upper.fy", "upper.fz",
                "upper.x", "upper.y", "upper.z"]},
  "stages": [
    {"name": "pack", "first_step": 0, "last_step": 4000, "target_stress_pa": null},
    {"name": "compress", "first_step": 4000, "last_step": 80000, "target_stress_pa": 1000000.0}
  ]
}
EOF

# ---------------------------------------------------------------- 2. hand-written deck (no manifest)
# Same physics, written the way a user writes it: one VTK series for both meshes (prefix "mesh"),
# an STL series "upper", a particle series, a 1-step first run, thermo of an ave/time fix.
H=$WORK/hand_deck
mkdir -p "$H/meshes" "$H/post"
cp "$R/meshes/"*.stl "$H/meshes/"
{
    liggghts_header
    cat <<'EOF'
fix lower all mesh/surface/stress file meshes/lower.stl type 2 stress on
fix upper all mesh/surface/stress/servo file meshes/upper.stl type 2 com 0. 0. 0.0025 ctrlPV force axis 0. 0. 1. target_val -4.0 vel_max 1.0 kp 1.0
fix meshwalls all wall/gran model hertz tangential history mesh n_meshes 2 meshes lower upper
EOF
    liggghts_insert
    cat <<'EOF'
fix fav all ave/time 1 8000 8000 f_lower[3] f_upper[3] f_upper[12]
thermo_style custom step atoms ke f_fav[1] f_fav[2] f_fav[3]
thermo 8000
thermo_modify lost ignore norm no
dump mesh all mesh/gran/VTK 8000 post/mesh_*.vtk stress lower upper
dump parts all custom/vtk 80000 post/particles_*.vtk id type x y z radius
run 1
dump dstl all stl 8000 post/upper_*.stl upper
run 79999
EOF
} > "$H/in.deck"
run_liggghts "$H"

# ---------------------------------------------------------------- 3. failing LIGGGHTS runs (logs only)
L=$WORK/logs
mkdir -p "$L"
small_header() {
    cat <<'EOF'
atom_style granular
atom_modify map array
boundary f f f
newton off
communicate single vel yes
units si
region domain block -0.001 0.001 -0.001 0.001 0.0 0.002 units box
create_box 1 domain
neighbor 0.00004 bin
neigh_modify delay 0
fix m1 all property/global youngsModulus peratomtype 5.0e6
fix m2 all property/global poissonsRatio peratomtype 0.3
fix m3 all property/global coefficientRestitution peratomtypepair 1 0.5
fix m4 all property/global coefficientFriction peratomtypepair 1 0.5
pair_style gran model hertz tangential history
pair_coeff * *
timestep 1e-6
EOF
}
falling() {  # 5 spheres shot downward through an open (f) boundary
    cat <<'EOF'
fix pts1 all particletemplate/sphere 15485863 atom_type 1 density constant 2650 radius constant 0.0001
fix pdd1 all particledistribution/discrete 32452843 1 pts1 1.0
region ins block -0.0008 0.0008 -0.0008 0.0008 0.0002 0.0018 units box
fix ins all insert/pack seed 32452867 distributiontemplate pdd1 insert_every once overlapcheck yes all_in yes vel constant 0. 0. -5. region ins particles_in_region 5
fix integr all nve/sphere
EOF
}
# 3a. lost atoms with `thermo_modify lost error`: ERROR line, run stops
mkdir -p "$L/lost_error"
{ small_header; falling; printf 'thermo_style custom step atoms ke\nthermo 100\nthermo_modify lost error norm no\nrun 1000\n'; } > "$L/lost_error/in.deck"
(cd "$L/lost_error" && "$LIGGGHTS" -in in.deck > screen.txt || true)
cp "$L/lost_error/log.liggghts" "$L/liggghts_lost_error.log"
# 3b. lost atoms with `thermo_modify lost warn`: WARNING line, the Atoms column drops
mkdir -p "$L/lost_warn"
{ small_header; falling; printf 'thermo_style custom step atoms ke\nthermo 100\nthermo_modify lost warn norm no\nrun 1000\n'; } > "$L/lost_warn/in.deck"
(cd "$L/lost_warn" && "$LIGGGHTS" -in in.deck > screen.txt)
cp "$L/lost_warn/log.liggghts" "$L/liggghts_lost_warn.log"
# 3c. a NaN in thermo output (a variable taking the square root of a negative number)
mkdir -p "$L/nan"
{ small_header; falling; printf 'compute vz all reduce ave vz\nvariable bad equal (c_vz-1.0)^0.5\nthermo_style custom step atoms ke c_vz v_bad\nthermo 100\nthermo_modify lost ignore norm no\nrun 500\n'; } > "$L/nan/in.deck"
(cd "$L/nan" && "$LIGGGHTS" -in in.deck > screen.txt)
cp "$L/nan/log.liggghts" "$L/liggghts_nan.log"
# 3d. an error that aborts (error->one): the log stays empty, the screen keeps the ERROR line only if
#     stdout is line-buffered; the file name carries invalid UTF-8 bytes on purpose
mkdir -p "$L/abort"
{ small_header; printf 'fix cad all mesh/surface file meshes/missing_\xff\xfe.stl type 1\n'; } > "$L/abort/in.deck"
(cd "$L/abort" && stdbuf -oL "$LIGGGHTS" -in in.deck > screen.txt 2> /dev/null || true)
cp "$L/abort/screen.txt" "$L/liggghts_abort_screen.txt"
cp "$L/abort/log.liggghts" "$L/liggghts_abort.log"
# 3e. an unknown command (error->all): ERROR line in the log, clean exit code 1
mkdir -p "$L/unknown"
{ small_header; printf 'fix bad all no/such/style\n'; } > "$L/unknown/in.deck"
(cd "$L/unknown" && "$LIGGGHTS" -in in.deck > screen.txt || true)
cp "$L/unknown/log.liggghts" "$L/liggghts_unknown_command.log"

# ---------------------------------------------------------------- 4. demdeck-style LAMMPS run dir
M=$WORK/lammps_run
mkdir -p "$M/post"
cat > "$M/in.deck" <<'EOF'
# demdeck-style LAMMPS fixture: 40 spheres, a floor, a plate region moving down at 0.5 m/s
units si
atom_style sphere
atom_modify map array
boundary f f f
newton off
comm_modify vel yes
region domain block -0.001 0.001 -0.001 0.001 -0.0002 0.003 units box
create_box 1 domain
region ins block -0.0008 0.0008 -0.0008 0.0008 0.0002 0.0022 units box
create_atoms 1 random 40 12345 ins overlap 0.0004 maxtry 200
set type 1 diameter 0.0004
set type 1 density 2650
pair_style granular
pair_coeff * * hertz/material 7.0e10 0.3 0.17 tangential mindlin NULL 0.9524 0.5 damping coeff_restitution
timestep 2e-8
fix gravi all gravity 9.81 vector 0 0 -1
fix wallx all wall/gran granular hertz/material 2.0e11 0.3 0.3 tangential mindlin NULL 0.9524 0.5 damping coeff_restitution xplane -0.001 0.001
fix wally all wall/gran granular hertz/material 2.0e11 0.3 0.3 tangential mindlin NULL 0.9524 0.5 damping coeff_restitution yplane -0.001 0.001
region bot plane 0 0 0.0 0 0 1 side in
fix wlow all wall/gran/region granular hertz/material 2.0e11 0.3 0.3 tangential mindlin NULL 0.9524 0.5 damping coeff_restitution region bot contacts
variable dz equal -0.5*time
region top plane 0 0 0.0025 0 0 -1 side in move NULL NULL v_dz
fix wtop all wall/gran/region granular hertz/material 2.0e11 0.3 0.3 tangential mindlin NULL 0.9524 0.5 damping coeff_restitution region top contacts
compute flo all reduce sum f_wlow[2] f_wlow[3] f_wlow[4]
compute fup all reduce sum f_wtop[2] f_wtop[3] f_wtop[4]
# forces the particles exert on the walls (the contacts arrays hold the force on the particles)
variable lfx equal -c_flo[1]
variable lfy equal -c_flo[2]
variable lfz equal -c_flo[3]
variable ufx equal -c_fup[1]
variable ufy equal -c_fup[2]
variable ufz equal -c_fup[3]
variable ux equal 0.0
variable uy equal 0.0
variable uz equal 0.0025+v_dz
fix integr all nve/sphere
fix wf all ave/time 1 2000 2000 v_lfx v_lfy v_lfz v_ufx v_ufy v_ufz v_ux v_uy v_uz file post/wall_forces.txt
thermo_style custom step atoms ke v_lfz v_ufz v_uz
thermo 2000
run 2000
run 38000
EOF
(cd "$M" && "$LMP" -in in.deck > screen.txt 2>&1)
cat > "$M/outputs.json" <<'EOF'
{
  "engine": "lammps",
  "dt_s": 2e-08,
  "output_every": 2000,
  "total_steps": 40000,
  "walls": [
    {"name": "lower", "kind": "plane", "area_m2": 4e-06, "inward_normal": [0, 0, 1],
     "vtk_pattern": null, "stl_pattern": null},
    {"name": "upper", "kind": "plane", "area_m2": 4e-06, "inward_normal": [0, 0, -1]}
  ],
  "averages": {"file": "post/wall_forces.txt",
    "columns": ["lower.fx", "lower.fy", "lower.fz", "upper.fx", "upper.fy", "upper.fz",
                "upper.x", "upper.y", "upper.z"]},
  "stages": [
    {"name": "settle", "first_step": 0, "last_step": 2000, "target_stress_pa": null},
    {"name": "press", "first_step": 2000, "last_step": 40000, "target_stress_pa": null}
  ]
}
EOF

# ---------------------------------------------------------------- copy into tests/data
rm -rf "$DATA/liggghts_run" "$DATA/hand_deck" "$DATA/vtk_binary" "$DATA/logs" "$DATA/lammps_run"
mkdir -p "$DATA/logs"
mv "$R/vtk_binary" "$DATA/vtk_binary"
cp -r "$R" "$DATA/liggghts_run"
cp -r "$H" "$DATA/hand_deck"
cp "$L"/*.log "$L"/*.txt "$DATA/logs/"
cp -r "$M" "$DATA/lammps_run"
rm -f "$DATA"/*/restart_forced_liggghts_*.data
du -sh "$DATA"
