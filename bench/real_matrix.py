"""real_matrix.py — every shipped print graph on every real case in ../shared/data.

Cases (inputs written under ``--work``, never into the project):
- ``fi_<id>``: the six Fracture-Insights tibial PCL avulsion STLs, host + fragments as shells;
- ``lhdl_<bone>``: the LHDL femur, tibia + fibula, one hip bone, patella and talus, each cut by a
  rough oblique surface and mis-reduced (tilted 2°, pushed 0.6 mm in, slid 0.5 mm:
  ``bench_detect.fractured_bone_pair`` at the bone's own resolution);
- ``sunk_<id>``: avulsions 104375 and 136682 with the (largest) fragment pushed a third of its
  volume into the host (``bench_remove.sunk_fragment_pair``: deeper than the fragment is thick);
- ``lhdl_femur_r_shallow``: the femur mis-reduced less (0.5° tilt, 0.3 mm push): an overlap
  shallower than 1 mm, where the deviation goals (RMS ≤ 0.15 mm, max ≤ 1.0 mm) apply;
- ``fsn_<case>_<bone>``: the FracSegNet pelvic label maps with two or more fragment labels, also
  reduced without landmarks (``graphs/variants/labels_to_print_auto.json``: the fragments sit near
  their fractured positions, so a right reduction moves them little);
- ``fsn_002_LI_mirror``: FracSegNet 002's left hip bone fragments reduced onto its intact right one
  (``graphs/reduce_mirror.json``; 004's other side is fractured too, no template), and the same
  from the label map to printable parts (``fsn_002_LI_mirror_print``,
  ``graphs/variants/labels_to_print_mirror.json``);
- ``dicom_<series>``: both DICOM series, through ``graphs/ct_to_fragments.json`` (intact bone:
  no fracture to fix, the meshes are what the CT holds) and ``graphs/ct_to_print_auto.json``
  (separate intact bones: every match should be refused, every piece left where it is).

For the graphs that reduce without landmarks, each row also lists the matches (``matches``: per
fragment its score, whether it was applied and what the match would move it by, mm RMS / deg) and
the count of fragments left at their input pose.

Graphs: ``stl_fix`` (mesh cases) and ``labels_to_print`` (label maps), each with its default
projection removal and with the Boolean and the Laplacian swapped in by a variant file that
``extends`` it; the ``tibial_pcl_avulsion`` variant on the avulsion cases. Every run is the
CLI, the way a user runs it, with one cache per case.

Measured from the exported files and the removal node's input (read from the run's cache):
finished or the error line, seconds, residual overlap of each fragment pair (mm³, manifold3d
intersection of the exported STLs), the least vertex-to-surface clearance (mm), the thinnest
wall before / after (mm, ``wall_thickness.thinnest_wall``, as io.export_print counts it),
the area newly thinner than 0.8 mm (mm², ``wall_thickness.thin_regions`` against the removal's input),
the deviation of the input vertices from the output surface away from pin holes (RMS, max mm),
the far-field movement (input vertices of no face that comes within 3 mm of another fragment, nor
one edge ring around those, and away from every pin: a face is judged by its corners, edge midpoints
and centroid, since on a coarse host, 3–5 mm edges, the corners of a face that passes within the
clearance lie 7 mm away and must move with it), the deepest overlap before removal (mm, metrics.json),
the largest volume loss (%), pins placed / skipped and the widest angle between two pins of one
interface; whether PrusaSlicer sliced every plate (``slices``, where it is installed); the
assembly plan (``assembly.json``: whether it assembles, fragments drafted and the mm³ cut, the
plan's seconds) and the verdicts of the two independent checks the prints are judged
by, ``../shared/tools/assembly_check.py`` (the parts slide apart along the plan, pins parallel to
it) and ``print_check.py`` (PrusaSlicer and lib3mf read and slice the files), when they are there.
Writes bench/results/real_matrix.json and prints a Markdown table.

Run: ``.venv/bin/python bench/real_matrix.py [--only fi_ lhdl_femur] [--work out/real_matrix]``
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"
JUDGES = ROOT.parent / "shared" / "tools"  # the independent assembly and print checks, where present
RESULTS = ROOT / "bench" / "results"
GRAPHS = ROOT / "graphs"
LHDL_BONES = {"femur_r": None, "tibia_r": None, "pelvis_no_sacrum": 0, "patella_r": None, "talus_r": None}  # shell cut
FRACSEGNET = (("002", "LI"), ("004", "LI"), ("004", "RI"), ("004", "SA"))
REMOVALS = ("project", "boolean", "laplacian")
FAR_MM = 3.0          # far field: farther than this (and one edge ring) from every other fragment and every pin
PIN_MARGIN_MM = 1.5   # deviation "away from pin holes": input vertices this far from every pin
MIN_WALL_MM = 0.8     # io.export_print's default: walls thinner than this are thin
RUN_TIMEOUT_S = 1800


@dataclass(frozen=True)
class Case:
    name: str
    graphs: tuple[str, ...]                      # graph file names under the work dir's graphs/
    inputs: dict[str, Path]
    sets: tuple[str, ...] = field(default=())


def write_variants(work: Path) -> None:
    """One graph file per (print graph, removal variant), each ``extends`` the shipped graph."""
    folder = work / "graphs"
    folder.mkdir(parents=True, exist_ok=True)
    for base in ("stl_fix", "labels_to_print"):
        for removal in REMOVALS:
            document = {
                "bonegraph": 1,
                "extends": str(GRAPHS / f"{base}.json"),
                "name": f"{base}+{removal}",
                "nodes": {"remove": {"type": f"overlap.remove.{removal}"}},
            }
            (folder / f"{base}+{removal}.json").write_text(json.dumps(document, indent=1) + "\n")
    avulsion = {"bonegraph": 1, "extends": str(GRAPHS / "variants" / "tibial_pcl_avulsion.json"),
                "name": "tibial_pcl_avulsion"}
    (folder / "tibial_pcl_avulsion.json").write_text(json.dumps(avulsion, indent=1) + "\n")
    for name, path in (("ct_to_fragments", GRAPHS / "ct_to_fragments.json"),
                       ("reduce_mirror", GRAPHS / "reduce_mirror.json"),
                       ("labels_to_print_mirror", GRAPHS / "variants" / "labels_to_print_mirror.json"),
                       ("ct_to_print_auto", GRAPHS / "ct_to_print_auto.json"),
                       ("labels_to_print_auto", GRAPHS / "variants" / "labels_to_print_auto.json")):
        document = {"bonegraph": 1, "extends": str(path), "name": name}
        (folder / f"{name}.json").write_text(json.dumps(document, indent=1) + "\n")


def _lhdl_case(work: Path, bone: str, push_mm: float = 0.6, tilt_deg: float = 2.0, tag: str = "") -> Path:
    """Folder with the bone's two cut, mis-reduced parts as binary STL."""
    sys.path.insert(0, str(ROOT / "bench"))
    from bench_detect import fractured_bone_pair

    from bonegraph.artifacts.stl import write_binary_stl

    folder = work / "inputs" / f"lhdl_{bone}{tag}"
    if not folder.is_dir():
        path = DATA / "staple_lhdl_ct_bones" / f"{bone}.stl"
        va, fa, vb, fb = fractured_bone_pair(path, None, push_mm=push_mm, shell=LHDL_BONES[bone], tilt_deg=tilt_deg)
        folder.mkdir(parents=True)
        (folder / "proximal.stl").write_bytes(write_binary_stl(va, fa))
        (folder / "distal.stl").write_bytes(write_binary_stl(vb, fb))
    return folder


def _mirror_case(work: Path, number: str, side: str, other: str) -> dict:
    """Inputs of graphs/reduce_mirror.json: the fragment labels of ``side`` and the ``other`` side's
    labels joined (the template), meshed as graphs/labels_to_print.json does, as binary STL."""
    sys.path.insert(0, str(ROOT / "bench"))
    from bench_reduce_mirror import label_meshes

    from bonegraph.artifacts.stl import write_binary_stl
    from bonegraph.geometry.mesh.topology import side_by_side

    folder = work / "inputs" / f"fsn_{number}_{side}_mirror"
    if not folder.is_dir():
        cache = work / "cache" / f"fsn_{number}_{side}_mirror"
        fragments = label_meshes(number, side, cache)
        (folder / "fragments").mkdir(parents=True)
        for name, (v, f) in fragments.items():
            (folder / "fragments" / f"{name}.stl").write_bytes(write_binary_stl(v, f))
        template = side_by_side(list(label_meshes(number, other, cache).values()))
        (folder / "template.stl").write_bytes(write_binary_stl(*template))
    return {"fragments": folder / "fragments", "template": folder / "template.stl"}


def _sunk_case(work: Path, case: str) -> Path:
    """Folder with the host and its fragment sunk a third into it, as binary STL."""
    sys.path.insert(0, str(ROOT / "bench"))
    from bench_remove import sunk_fragment_pair

    from bonegraph.artifacts.stl import write_binary_stl

    folder = work / "inputs" / f"sunk_{case}"
    if not folder.is_dir():
        va, fa, vb, fb = sunk_fragment_pair(case)
        folder.mkdir(parents=True)
        (folder / "host.stl").write_bytes(write_binary_stl(va, fa))
        (folder / "fragment.stl").write_bytes(write_binary_stl(vb, fb))
    return folder


def real_cases(work: Path) -> list[Case]:
    """Every real case in ../shared/data with the graphs that apply to it."""
    stl_fix = tuple(f"stl_fix+{r}.json" for r in REMOVALS)
    labels = tuple(f"labels_to_print+{r}.json" for r in REMOVALS)
    cases = [
        Case(f"fi_{path.stem}", (*stl_fix, "tibial_pcl_avulsion.json"), {"fragments": path},
             ("load.split_shells=true",))
        for path in sorted((DATA / "fracture_insights_tibial_pcl" / "stl").glob("*.stl"))
    ]
    cases += [Case(f"sunk_{case}", stl_fix, {"fragments": _sunk_case(work, case)}) for case in ("104375", "136682")]
    cases += [Case(f"lhdl_{bone}", stl_fix, {"fragments": _lhdl_case(work, bone)}) for bone in LHDL_BONES]
    shallow = _lhdl_case(work, "femur_r", push_mm=0.3, tilt_deg=0.5, tag="_shallow")  # overlap < 1 mm deep
    cases.append(Case("lhdl_femur_r_shallow", stl_fix, {"fragments": shallow}))
    for number, bone in FRACSEGNET:
        folder = DATA / "fracsegnet_pelvic_fracture_ct" / number
        cases.append(Case(f"fsn_{number}_{bone}", (*labels, "labels_to_print_auto.json"), {
            "ct": folder / f"{number}_{bone}.nii.gz", "labels": folder / f"{number}_{bone}_mask.nii.gz"}))
    mirror = _mirror_case(work, "002", "LI", "RI")
    cases.append(Case("fsn_002_LI_mirror", ("reduce_mirror.json",), mirror))
    folder = DATA / "fracsegnet_pelvic_fracture_ct" / "002"
    cases.append(Case("fsn_002_LI_mirror_print", ("labels_to_print_mirror.json",), {
        "ct": folder / "002_LI.nii.gz", "labels": folder / "002_LI_mask.nii.gz", "template": mirror["template"]}))
    for series in ("vhf_pelvis_ct_dicom", "totalsegmentator_ct_dicom_j2k"):
        cases.append(Case(f"dicom_{series.split('_')[0]}", ("ct_to_fragments.json", "ct_to_print_auto.json"),
                          {"ct": DATA / series / "dicom"}))
    return cases


def _error_line(stderr: str) -> str:
    lines = [line for line in stderr.splitlines() if line.startswith("bonegraph: error")]
    return (lines[-1] if lines else (stderr.strip().splitlines() or ["no output"])[-1])[:400]


def run_case(case: Case, graph: str, work: Path) -> dict:
    """One CLI run; returns the matrix row (measurements when it finished)."""
    out = work / "out" / case.name / graph.removesuffix(".json")
    args = [sys.executable, "-m", "bonegraph.cli", "run", str(work / "graphs" / graph), "--out", str(out),
            "--cache-dir", str(work / "cache" / case.name), "--quiet"]
    args += [f"--input={name}={path}" for name, path in case.inputs.items()]
    args += [f"--set={s}" for s in case.sets]
    start = time.perf_counter()
    try:
        done = subprocess.run(args, capture_output=True, text=True, timeout=RUN_TIMEOUT_S, cwd=ROOT)
        code, error = done.returncode, _error_line(done.stderr) if done.returncode else ""
    except subprocess.TimeoutExpired:
        code, error = -1, f"timed out after {RUN_TIMEOUT_S} s"
    row = {"case": case.name, "graph": graph.removesuffix(".json"), "finished": code == 0,
           "seconds": round(time.perf_counter() - start, 1), "error": error}
    if code == 0 and (out / "metrics.json").is_file():
        row.update(measure(out, work / "cache" / case.name))
        row.update(judged(out))
    elif code == 0:
        row["parts"] = len(list((out / "fragments").glob("*.stl")))
    if (out / "manifest.json").is_file():
        row.update(_matches(out, work / "cache" / case.name))
    return row


def widest_pin_spread(metrics: dict) -> float:
    """Degrees between the two least parallel pins of any one interface (0 with one pin or none)."""
    from bonegraph.report.metrics import placed_pins

    axes: dict[tuple, list] = {}
    for pin in placed_pins(metrics):
        axes.setdefault((pin["fragment_a"], pin["fragment_b"]), []).append([pin[f"axis_{c}"] for c in "xyz"])
    spread = 0.0
    for group in axes.values():
        unit = np.asarray(group, dtype=np.float64)
        cosines = np.abs(unit @ unit.T).min()
        spread = max(spread, float(np.degrees(np.arccos(np.clip(cosines, -1.0, 1.0)))))
    return spread


def judged(out: Path) -> dict:
    """The assembly plan's figures and the independent checks' one-line verdicts on ``out``."""
    metrics = json.loads((out / "metrics.json").read_text())
    row = {"widest_pin_spread_deg": round(widest_pin_spread(metrics), 2)}
    plates = (metrics.get("print_job") or {}).get("plates") or []
    if plates and all("estimated_time_s" in plate or "error" in plate for plate in plates):  # prusa-slicer ran
        row["slices"] = all(plate.get("estimated_time_s") is not None for plate in plates)
    if (out / "assembly.json").is_file():
        plan = json.loads((out / "assembly.json").read_text())
        drafted = [step for step in plan["sequence"] if step["status"] == "drafted"]
        row.update(assembles=plan["assembles"], drafted=len(drafted),
                   drafted_mm3=round(sum(step["drafted_mm3"] for step in drafted), 1),
                   draft_depth_max_mm=round(max((step["draft_depth_mm"] for step in drafted), default=0.0), 2),
                   plan_seconds=round(plan["seconds"], 1))
    for key, tool in (("assembly_check", "assembly_check.py"), ("print_check", "print_check.py")):
        if (JUDGES / tool).is_file():
            done = subprocess.run([sys.executable, str(JUDGES / tool), str(out)], capture_output=True, text=True,
                                  timeout=RUN_TIMEOUT_S)
            lines = done.stdout.strip().splitlines() or [done.stderr.strip()[-300:]]
            row[key] = ("ok: " if done.returncode == 0 else "FAIL: ") + lines[0][:300]
    return row


def _matches(out: Path, cache_root: Path) -> dict:
    """The run's fracture-surface matches (its ``match`` node's report), if it has one: per fragment
    "name score applied|kept rms_mm/deg", and how many were kept at their input pose."""
    from bonegraph.cache import Cache

    manifest = json.loads((out / "manifest.json").read_text())
    nodes = [n for n in manifest["nodes"] if n["id"] == "match" and n.get("outputs")]
    if not nodes:
        return {}
    rows = Cache(cache_root).get(nodes[0]["outputs"]["report"]).rows

    return {"matches": "; ".join(f"{r['fragment']} {r['score']:.3f} {'applied' if r['applied'] else 'kept'} "
                                 f"{r['match_change_rms_mm']:.1f} mm/{r['match_change_rotation_deg']:.1f} deg"
                                 for r in rows),
            "kept_at_input_pose": sum(not r["applied"] for r in rows)}


def _removal_input(out: Path, cache_root: Path):
    """The fragments the run's ``remove`` node took (from its manifest and cache)."""
    from bonegraph.cache import Cache

    manifest = json.loads((out / "manifest.json").read_text())
    source, port = manifest["graph"]["resolved"]["nodes"]["remove"]["inputs"]["fragments"].split(".")
    (node,) = [n for n in manifest["nodes"] if n["id"] == source]
    return Cache(cache_root).get(node["outputs"][port])


def _near_faces(vertices: np.ndarray, faces: np.ndarray, others: list) -> np.ndarray:
    """(m,) bool faces with a corner, an edge midpoint or the centroid within ``FAR_MM`` of (or
    inside) one of the ``others`` (meshes with ``vertices`` / ``faces``)."""
    from bonegraph.geometry.spatial.signed_distance import SurfaceQuery

    corners = vertices[faces]
    midpoints = 0.5 * (corners + np.roll(corners, -1, axis=1))
    samples = np.concatenate([corners, midpoints, corners.mean(axis=1, keepdims=True)], axis=1)
    near = np.zeros(len(faces), dtype=bool)
    for other in others:
        sd = SurfaceQuery(other.vertices, other.faces).signed_distance(samples.reshape(-1, 3))
        near |= (sd.reshape(len(faces), -1) <= FAR_MM).any(axis=1)
    return near


def measure(out: Path, cache_root: Path) -> dict:
    """Residual overlap, clearance, walls, deviation, far field, volume, pins (see module doc)."""
    import manifold3d

    from bonegraph.geometry.measure.wall_thickness import measure_walls, thin_regions, thinnest_wall
    from bonegraph.geometry.mesh.topology import signed_volume
    from bonegraph.geometry.spatial.signed_distance import SurfaceQuery
    from bonegraph.io.meshes import read_stl

    metrics = json.loads((out / "metrics.json").read_text())
    before = _removal_input(out, cache_root)
    after = {name: read_stl(out / "fragments" / f"{name}.stl") for name in metrics["fragments"]}
    pin_files = sorted(set((out / "fragments").glob("*.stl")) - {out / "fragments" / f"{n}.stl" for n in after})
    pins = [read_stl(p) for p in pin_files]
    solid = {n: manifold3d.Manifold(manifold3d.Mesh(v.astype(np.float32), f.astype(np.uint32)))
             for n, (v, f) in after.items()}
    names = list(after)
    overlap, clearance = 0.0, np.inf
    queries = {n: SurfaceQuery(*after[n]) for n in names}
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            if not np.all(after[a][0].min(0) - 2 <= after[b][0].max(0)) or not np.all(
                    after[b][0].min(0) - 2 <= after[a][0].max(0)):
                continue
            overlap += (solid[a] ^ solid[b]).volume()
            clearance = min(clearance, queries[b].signed_distance(after[a][0]).min(),
                            queries[a].signed_distance(after[b][0]).min())
    walls_before, walls_after, deviation, far, volume_loss, new_thin = [], [], [], [], 0.0, 0.0
    pin_queries = [SurfaceQuery(*p) for p in pins]
    for n in names:
        v0, f0 = before[n].vertices, before[n].faces
        walls0, walls1 = measure_walls(v0, f0), measure_walls(*after[n])
        walls_before.append(thinnest_wall(walls0, thin_regions(v0, f0, MIN_WALL_MM, walls=walls0), MIN_WALL_MM))
        regions = thin_regions(*after[n], MIN_WALL_MM, (v0, f0), walls=walls1)
        walls_after.append(thinnest_wall(walls1, regions, MIN_WALL_MM))
        new_thin += sum(r.area_mm2 for r in regions if r.new)
        moved = queries[n].distance(v0)
        away_from_pins = np.ones(len(v0), dtype=bool)
        for q in pin_queries:
            away_from_pins &= q.distance(v0) > PIN_MARGIN_MM
        near_faces = _near_faces(v0, f0, [before[m] for m in names if m != n])
        near = np.zeros(len(v0), dtype=bool)
        near[f0[near_faces].ravel()] = True
        ring = np.zeros(len(v0), dtype=bool)
        ring[f0[near[f0].any(axis=1)].ravel()] = True  # the near faces' corners and one ring around them
        deviation.append(moved[away_from_pins])
        far.append(moved[away_from_pins & ~ring])
        v0_volume = signed_volume(v0, f0)
        volume_loss = max(volume_loss, 100.0 * (v0_volume - signed_volume(*after[n])) / v0_volume)
    deviation, far = np.concatenate(deviation), np.concatenate(far)
    skipped = metrics.get("pins_skipped", metrics.get("pins", {}).get("skipped", []))
    return {
        "parts": len(names),
        "max_depth_before_mm": round(max((p.get("max_overlap_depth_before_mm") or 0.0)
                                         for p in metrics["pairs"].values()), 3) if metrics["pairs"] else 0.0,
        "residual_overlap_mm3": round(float(overlap), 4),
        "min_clearance_mm": round(float(clearance), 3) if np.isfinite(clearance) else None,
        "min_wall_before_mm": round(float(min(walls_before)), 2),
        "min_wall_after_mm": round(float(min(walls_after)), 2),
        "new_thin_area_mm2": round(float(new_thin), 1),
        "deviation_rms_mm": round(float(np.sqrt(np.mean(deviation**2))), 3),
        "deviation_max_mm": round(float(deviation.max()), 3),
        "far_field_max_mm": round(float(far.max()), 4) if len(far) else 0.0,
        "volume_loss_max_pct": round(volume_loss, 2),
        "pins_placed": len(pins),
        "pins_skipped": len(skipped) if isinstance(skipped, list) else 0,
        "print_problems": len(metrics.get("print_problems", [])),
    }


COLUMNS = ("case", "graph", "finished", "seconds", "parts", "max_depth_before_mm", "residual_overlap_mm3",
           "min_clearance_mm", "min_wall_before_mm", "min_wall_after_mm", "new_thin_area_mm2", "deviation_rms_mm",
           "deviation_max_mm", "far_field_max_mm", "volume_loss_max_pct", "pins_placed", "pins_skipped",
           "assembles", "slices", "widest_pin_spread_deg", "drafted", "drafted_mm3", "draft_depth_max_mm",
           "plan_seconds", "assembly_check", "print_check",
           "kept_at_input_pose", "matches", "error")


def markdown(rows: list[dict]) -> str:
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for row in rows:
        lines.append("| " + " | ".join(str(row.get(c, "")) for c in COLUMNS) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, default=ROOT / "out" / "real_matrix")
    parser.add_argument("--only", nargs="*", default=(), help="case name prefixes (default: all)")
    parser.add_argument("--graphs", nargs="*", default=(), help="graph name prefixes (default: all)")
    args = parser.parse_args()
    if not DATA.is_dir():
        sys.exit(f"real_matrix: no real data at {DATA}")
    write_variants(args.work)
    rows = []
    for case in real_cases(args.work):
        if args.only and not case.name.startswith(tuple(args.only)):
            continue
        for graph in case.graphs:
            if args.graphs and not graph.startswith(tuple(args.graphs)):
                continue
            row = run_case(case, graph, args.work)
            print(json.dumps(row), flush=True)
            rows.append(row)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "real_matrix.json").write_text(json.dumps(rows, indent=2) + "\n")
    print(markdown(rows))


if __name__ == "__main__":
    main()
