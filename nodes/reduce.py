"""Fracture reduction: landmarks in, paired-point (SVD) poses, fracture-zone ICP, moved fragments out.

Transforms flow in *reduction order*: the reference first (identity), then each fragment
in the order it was put back, so a later step knows what was already in place.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from bonegraph.artifacts import Files, Fragments, InputPath, Mesh, Table
from bonegraph.artifacts.landmarks import Landmarks
from bonegraph.artifacts.transform import Transforms
from bonegraph.artifacts.volume import Volume
from bonegraph.errors import InputDataError, InputFileError, ParamError
from bonegraph.params import Params, param
from bonegraph.registry import node


@node("io.load_landmarks", version=1, inputs={"path": InputPath}, outputs={"landmarks": Landmarks})
def load_landmarks(*, path: InputPath, params) -> dict:
    """Read landmarks: a Slicer .mrk.json / .fcsv or our JSON per fragment (named after it), or one JSON."""
    from bonegraph.io.landmarks import SUFFIXES, fragment_name, read_landmarks

    files = path.files
    if len(files) > 1:  # a folder may hold other files (a Slicer scene, notes): skip them
        files = tuple(f for f in files if fragment_name(f) is not None)
        if not files:
            raise InputFileError(path.path, f"no landmark file ({', '.join(SUFFIXES)}) in the folder")
    return {"landmarks": read_landmarks(files)}


class PairedPointsParams(Params):
    reference: str = param("", "Fragment that stays in place (empty: the largest by volume)")
    order: tuple[str | tuple[str, str], ...] = param(
        (),
        "Reduction order: fragment names (each onto the reduced fragment it shares most labels with) "
        "or [moving, fixed] pairs; a fixed fragment must already be reduced; unlisted fragments stay put. "
        "Empty: every fragment with landmarks, by shared labels",
    )
    allow_reflection: bool = param(False, "Allow a mirror-image fit (det -1); off = proper rotation only")


@node("reduce.paired_points", version=1, inputs={"fragments": Fragments, "landmarks": Landmarks},
      outputs={"transforms": Transforms, "fre": Table}, params=PairedPointsParams)
def paired_points(*, fragments: Fragments, landmarks: Landmarks, params: PairedPointsParams) -> dict:
    """Rigid least-squares (SVD) pose of each fragment from landmarks paired by label, onto a reference."""
    from bonegraph.geometry.reduce.rigid_fit import fit_rigid
    from bonegraph.geometry.reduce.rigid_transform import apply_transform

    if not len(fragments):
        raise InputDataError("reduce.paired_points: no fragments to reduce; check the fragments input")
    reference = params.reference or largest_fragment(fragments)
    if reference not in fragments.names:
        raise ParamError(f"reduce.paired_points.reference: no fragment {reference!r}; "
                         f"have {list(fragments.names)}")
    matrices = {reference: np.eye(4)}
    rows = []
    for moving, fixed in reduction_plan(fragments, landmarks, reference, params.order):
        labels, moving_pts, fixed_pts, weights = landmarks.pairs(moving, fixed)
        fit = fit_rigid(moving_pts, apply_transform(matrices[fixed], fixed_pts), weights,
                        allow_reflection=params.allow_reflection,
                        where=f"fragment {moving!r} onto {fixed!r}", labels=labels)
        matrices[moving] = fit.matrix
        rows += [{"fragment": moving, "onto": fixed, "label": label, "fre_mm": error,
                  "fragment_fre_rms_mm": fit.fre_rms_mm, "reflection": fit.reflection}
                 for label, error in zip(labels, fit.fre_mm, strict=True)]
    fre = Table(tuple(rows), "fiducial registration error")
    return {"transforms": Transforms.from_dict(matrices), "fre": fre}


def largest_fragment(fragments: Fragments) -> str:
    """Name of the fragment enclosing the largest volume."""
    from bonegraph.geometry.mesh.topology import signed_volume

    volumes = [abs(signed_volume(m.vertices, m.faces)) for m in fragments.meshes]
    return fragments.names[max(range(len(volumes)), key=volumes.__getitem__)]


def reduction_plan(
    fragments: Fragments, landmarks: Landmarks, reference: str, order: tuple
) -> list[tuple[str, str]]:
    """(moving, fixed) steps: each fixed is the reference or reduced by an earlier step."""
    available = [n for n in fragments.names if n in landmarks]
    shared = {(a, b): len(landmarks.pairs(a, b)[0]) for a in available for b in available if a != b}
    done = [reference]

    def best_fixed(moving: str) -> str:
        return max(done, key=lambda f: shared.get((moving, f), 0))

    steps = []
    if order:
        for entry in order:
            moving, fixed = (entry, None) if isinstance(entry, str) else entry
            for name in (moving, fixed):
                if name is not None and name not in fragments.names:
                    raise ParamError(f"reduce.paired_points.order: no fragment {name!r}; "
                                     f"have {list(fragments.names)}")
            if moving in done:
                raise ParamError(f"reduce.paired_points.order: {moving!r} is reduced twice "
                                 "(or is the reference)")
            if fixed is not None and fixed not in done:
                raise ParamError(f"reduce.paired_points.order: {moving!r} onto {fixed!r}, but {fixed!r} "
                                 "is not reduced yet; list it earlier")
            steps.append((moving, fixed or best_fixed(moving)))
            done.append(moving)
        return steps
    pending = [n for n in available if n != reference]
    while pending:
        moving = max(pending, key=lambda m: max(shared.get((m, f), 0) for f in done))
        fixed = best_fixed(moving)
        if shared.get((moving, fixed), 0) == 0:
            raise InputDataError(f"fragments {pending} share no landmark label with {done}; "
                                 "label the same points on both sides of each fracture")
        steps.append((moving, fixed))
        done.append(moving)
        pending.remove(moving)
    return steps


class IcpParams(Params):
    zone_mm: float = param(3.0, "Fracture zone: faces within this distance of the counterpart after the "
                           "coarse pose", unit="mm", gt=0, le=50)
    facing_deg: float = param(60.0, "Fracture zone: faces whose normal is within this angle of facing "
                              "the counterpart (excludes the cortex along the fracture line)",
                              unit="deg", gt=0, le=180)
    rounds: int = param(3, "ICP runs, the fracture zone re-extracted at the current pose before each",
                        ge=1, le=20)
    max_distance_mm: float = param(2.0, "Maximum correspondence distance", unit="mm", gt=0, le=50)
    iterations: int = param(50, "Maximum ICP iterations", ge=1, le=10000)
    tolerance: float = param(1e-7, "Stop when fitness and RMSE change less than this (relative)",
                             gt=0, le=0.1)


class PointToPlaneParams(IcpParams):
    kernel: Literal["tukey", "huber", "none"] = param("tukey", "Robust kernel on point-to-plane residuals")
    kernel_scale_mm: float = param(1.0, "Robust kernel scale k", unit="mm", gt=0, le=50)


ICP_PORTS = {"inputs": {"fragments": Fragments, "transforms": Transforms},
             "outputs": {"transforms": Transforms, "report": Table}}


@node("reduce.icp.point_to_plane", version=2, interface="reduce.icp", params=PointToPlaneParams,
      libraries=("open3d-cpu",), **ICP_PORTS)
def icp_point_to_plane(*, fragments: Fragments, transforms: Transforms, params: PointToPlaneParams) -> dict:
    """Refine poses by point-to-plane ICP (Open3D, robust kernel) on each fragment's fracture zone."""
    return refine_in_order(fragments, transforms, params, method="point_to_plane",
                           kernel=params.kernel, kernel_scale_mm=params.kernel_scale_mm)


@node("reduce.icp.point_to_point", version=2, interface="reduce.icp", params=IcpParams,
      libraries=("open3d-cpu",), **ICP_PORTS)
def icp_point_to_point(*, fragments: Fragments, transforms: Transforms, params: IcpParams) -> dict:
    """Refine poses by point-to-point ICP (Open3D) on each fragment's fracture zone."""
    return refine_in_order(fragments, transforms, params, method="point_to_point", kernel="none")


def refine_in_order(fragments: Fragments, transforms: Transforms, params: IcpParams, **options) -> dict:
    """ICP of each fragment (after the first) onto the union of those placed before it.

    A fragment with no fracture zone within ``zone_mm`` of the others keeps its paired-point
    pose: its row says ``fitted`` False with a ``warning``, and the others go on."""
    from bonegraph.geometry.reduce.icp import pose_change, refine_pose
    from bonegraph.geometry.reduce.rigid_transform import apply_transform

    missing = [n for n in transforms.names if n not in fragments.names]
    if missing:
        raise InputDataError(f"transforms name fragments {missing} that are not in the input; "
                             f"have {list(fragments.names)}")
    placed = {}
    refined = {}
    rows = []
    for name in transforms.names:
        mesh, coarse = fragments[name], transforms[name]
        if not placed:
            refined[name] = coarse
        else:
            offsets = np.cumsum([0] + [len(v) for v, _ in placed.values()])
            union = (np.concatenate([v for v, _ in placed.values()]),
                     np.concatenate([f + o for (_, f), o in zip(placed.values(), offsets, strict=False)]))
            result, source, target = refine_pose(
                (mesh.vertices, mesh.faces), coarse, union, zone_mm=params.zone_mm,
                facing_deg=params.facing_deg, rounds=params.rounds,
                max_distance_mm=params.max_distance_mm, iterations=params.iterations,
                tolerance=params.tolerance, **options,
            )
            refined[name] = result.matrix
            change_rms, change_max, angle = pose_change(coarse, result.matrix, mesh.vertices)
            onto = "+".join(placed)
            rows.append({"fragment": name, "onto": onto, "fitted": result.fitted, "zone_faces": len(source.faces),
                         "counterpart_zone_faces": len(target.faces), "fitness": result.fitness,
                         "inlier_rmse_mm": result.inlier_rmse_mm, "correspondences": result.correspondences,
                         "change_rms_mm": change_rms, "change_max_mm": change_max,
                         "change_rotation_deg": angle,
                         "warning": "" if result.fitted else unfitted_warning(name, onto, source, target, params)})
        placed[name] = (apply_transform(refined[name], mesh.vertices), mesh.faces)
    return {"transforms": Transforms.from_dict(refined), "report": Table(tuple(rows), "ICP refinement")}


def unfitted_warning(name: str, onto: str, source, target, params: IcpParams) -> str:
    """Why ICP left fragment ``name`` at its paired-point pose, and what to try."""
    return (f"fragment {name!r}: at its paired-point pose no fracture zone lies within zone_mm {params.zone_mm} mm "
            f"of {onto} ({len(source.faces)} faces on it, {len(target.faces)} on {onto}; ICP needs 3 on each), so "
            "that pose is kept; raise zone_mm above the gap between the fracture surfaces, or pick the landmarks "
            "again")


class FractureSurfaceParams(Params):
    """What the fracture-surface nodes share: finding the fracture faces, scoring a pose."""

    radius_mm: float = param(3.0, "Fracture surface: neighbourhood radius of the local quadric fit", unit="mm",
                             gt=0, le=20)
    roughness_mm: float = param(0.12, "Fracture surface: faces whose quadric-fit residual (RMS) is at least this "
                                "(fracture_surface.ROUGHNESS_MM)", unit="mm", gt=0, le=5)
    min_area_mm2: float = param(20.0, "Fracture surface: drop rough patches smaller than this", unit="mm2",
                                ge=0, le=10000)
    neighbour_gap_mm: float = param(0.0, "Fracture surface from the fragments as scanned: the faces that face "
                                    "another fragment within this gap (facing_surfaces; for fragments meshed "
                                    "from one CT or label map, in its frame). With the volume input too, only "
                                    "those with no cortex beneath (a joint's cortical surfaces face each other "
                                    "as well). 0: off, the roughness or the CT alone", unit="mm", ge=0, le=50)
    penetration_weight: float = param(1.0, "Refinement: weight of a probe inside the other fragment, "
                                      "relative to a contact sample", ge=0, le=1000)
    contact_mm: float = param(0.5, "Score: a fracture sample within this of the other fracture surface is in "
                              "contact; a probe deeper than this inside it penetrates", unit="mm", gt=0, le=10)
    min_score: float = param(0.5, "Flag a pose scoring below this (contact fraction minus penetration fraction); "
                             "the matching and the fracture-contact ICP then keep the fragment's input pose",
                             ge=-1, le=1)


class ScreenedSurfaceParams(FractureSurfaceParams):
    """... and which fragments' fracture surfaces are not to be matched at all."""

    min_fracture_mm2: float = param(100.0, "A fragment with less fracture surface than this is not matched (an "
                                    "intact bone): it keeps its input pose, with a warning", unit="mm2",
                                    ge=0, le=100000)
    max_fracture_fraction: float = param(0.6, "A fragment with more of its surface read as fracture than this is "
                                         "not matched (the detector cannot tell its cortex, as on a thick-slice "
                                         "CT): it keeps its input pose, with a warning", gt=0, le=1)


class PlacingParams(Params):
    """What the nodes that place every fragment share: the one that stays, when a pose is ambiguous."""

    reference: str = param("", "Fragment that stays in place (empty: the largest by volume)")
    margin: float = param(0.1, "Flag a match when a pose more than distinct_mm away scores within this of it",
                          ge=0, le=2)
    distinct_mm: float = param(2.0, "Poses further apart than this (RMS over the fracture samples) are distinct",
                               unit="mm", gt=0, le=100)
    landmarks_hint: str = param("graphs/reduce.json", "What a warning suggests for reducing a doubtful "
                                "fragment from landmarks (a graph, or a node)")
    try_input_pose: bool = param(True, "The fragment's input pose is a candidate too (the matching: as it is "
                                 "and refined; the mirror: as it is, where its fracture surfaces mate): "
                                 "fragments meshed from one scan lie near their place")


class MatchFractureSurfacesParams(ScreenedSurfaceParams, PlacingParams):
    voxel_mm: float = param(1.5, "Global match: fracture samples thinned to one per voxel of this size",
                            unit="mm", gt=0, le=20)
    seeds: tuple[int, ...] = param((0, 1, 2, 3), "Global match: one RANSAC run per seed (numpy generator)")
    draws: int = param(20000, "Global match: RANSAC triples drawn per seed", ge=100, le=1000000)
    fgr: bool = param(False, "Global match: add an Open3D fast global registration candidate (its pose "
                      "varies from run to run: on, two runs may differ)")
    cortical_hu: float = param(700.0, "Fracture surface from the CT (volume input): faces whose densest HU "
                               "0.5-1.5 mm beneath is below this", unit="HU", gt=-1000, le=4000)
    contrast_hu: float = param(150.0, "Fracture surface from the CT: ... and exceeds the densest HU 3-5 mm "
                               "beneath by less than this (no cortical shell)", unit="HU", gt=0, le=4000)
    max_fragments: int = param(12, "More fragments than this stop the node with an error: each step matches "
                               "every pending fragment, so the cost grows with the square of the count (65 "
                               "separate bones of a whole-body CT ran over 30 min)", ge=2, le=1000)


def checked_reference(fragments: Fragments, params: PlacingParams, node_type: str) -> str:
    """The reference fragment's name (``params.reference`` or the largest), refused when unknown."""
    reference = params.reference or largest_fragment(fragments)
    if reference not in fragments.names:
        raise ParamError(f"{node_type}.reference: no fragment {reference!r}; have {list(fragments.names)}")
    return reference


def fracture_options(params: FractureSurfaceParams):
    """``assembly.FractureOptions`` from the node's fracture-surface params."""
    from bonegraph.geometry.reduce.assembly import FractureOptions

    return FractureOptions(radius_mm=params.radius_mm, roughness_mm=params.roughness_mm,
                           min_area_mm2=params.min_area_mm2)


def ambiguity_warning(name: str, onto: str, match, landmarks_hint: str) -> str:
    """The warning of an ambiguous pose: which fragment, why, and what to do ("" when it is not)."""
    if not match.ambiguous:
        return ""
    return (f"fragment {name!r} onto {onto!r}: ambiguous pose, {match.reason}; check it, "
            f"or reduce this fragment from landmarks ({landmarks_hint})")


@node("reduce.match_fracture_surfaces", version=4, inputs={"fragments": Fragments, "volume": Volume | None},
      outputs={"transforms": Transforms, "report": Table}, params=MatchFractureSurfacesParams,
      libraries=("open3d-cpu", "scipy"))
def match_fracture_surfaces(*, fragments: Fragments, params: MatchFractureSurfacesParams,
                            volume: Volume | None = None) -> dict:
    """Poses from the fracture surfaces alone (no landmarks): fracture faces found per fragment (facing a
    neighbour as scanned with ``neighbour_gap_mm``; from the CT's cortical shell when ``volume`` is given, the
    fragments in its LPS mm; else by roughness), matched by FPFH + seeded RANSAC (and from the input pose,
    ``try_input_pose``), refined by ICP that penalises interpenetration; best-scoring match first. A flagged
    match is not applied: that fragment keeps its input pose and its row warns."""
    from bonegraph.geometry.reduce.assembly import reduce_by_fracture_surfaces
    from bonegraph.geometry.reduce.surface_match import MatchOptions
    from bonegraph.geometry.reduce.trusted_poses import decide

    if len(fragments) < 2:
        raise InputDataError(f"reduce.match_fracture_surfaces: {len(fragments)} fragment(s); matching needs two "
                             "or more, check the fragments input")
    if len(fragments) > params.max_fragments:
        raise InputDataError(f"reduce.match_fracture_surfaces: {len(fragments)} fragments, more than max_fragments "
                             f"{params.max_fragments} (separate intact bones?); crop the CT to the fractured bone, "
                             "raise max_fragments, or reduce from landmarks")
    if not params.seeds:
        raise ParamError("reduce.match_fracture_surfaces.seeds: empty; give at least one seed, e.g. [0, 1, 2, 3]")
    reference = checked_reference(fragments, params, "reduce.match_fracture_surfaces")
    fracture = fracture_options(params)
    options = MatchOptions(voxel_mm=params.voxel_mm, seeds=tuple(params.seeds), draws=params.draws,
                           fgr=params.fgr, input_pose=params.try_input_pose,
                           penetration_weight=params.penetration_weight,
                           contact_mm=params.contact_mm, min_score=params.min_score, margin=params.margin,
                           distinct_mm=params.distinct_mm)
    meshes = {name: (mesh.vertices, mesh.faces) for name, mesh in fragments.items()}
    masks, refused = fracture_masks(meshes, fracture, volume, params)
    steps = reduce_by_fracture_surfaces(meshes, reference, fracture, options, masks)
    decisions = decide(steps, {name: v for name, (v, _) in meshes.items()})
    matrices = {reference: np.eye(4)} | {d.step.name: d.matrix for d in decisions}
    rows = [{"fragment": d.step.name, "onto": d.step.onto, "score": d.step.match.score,
             "final_score": d.step.final_score, "contact_fraction": d.step.match.contact_fraction,
             "penetration_fraction": d.step.match.penetration_fraction, "rms_mm": d.step.match.rms_mm,
             "second_score": d.step.match.second_score, "method": d.step.match.method,
             "candidates": d.step.match.candidates, "fracture_faces": d.step.fracture_faces,
             "ambiguous": d.step.match.ambiguous, "applied": not d.kept,
             "match_change_rms_mm": d.change_rms_mm, "match_change_rotation_deg": d.change_rotation_deg,
             "warning": kept_warning(d, refused.get(d.step.name), params.landmarks_hint) if d.kept else ""}
            for d in decisions]
    return {"transforms": Transforms.from_dict(matrices), "report": Table(tuple(rows), "fracture-surface matching")}


def kept_warning(decision, refused: str | None, landmarks_hint: str) -> str:
    """Why a fragment was left at its input pose (``refused``: why it was not matched at all), and what to do."""
    step = decision.step
    if refused or step.match.method == "none":
        why = f"not matched: {refused or decision.why}"
    else:
        why = (f"its match onto {step.onto!r} is doubtful: {decision.why}; the match would move it "
               f"{decision.change_rms_mm:.1f} mm RMS / {decision.change_rotation_deg:.0f} deg")
    return (f"fragment {step.name!r}: not moved (kept at its input pose), {why}. Check it, or reduce it from "
            f"landmarks ({landmarks_hint})")


def fracture_masks(meshes: dict, fracture, volume: Volume | None, params: ScreenedSurfaceParams
                   ) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """(name -> (m,) bool fracture faces, name -> why a fragment's were dropped): facing a neighbour when
    ``neighbour_gap_mm`` is set, from the CT's cortical shell with a ``volume`` (``params`` gives the HU
    thresholds; both: the faces both find), else by roughness; a fragment with less than
    ``min_fracture_mm2`` of them, or more than ``max_fracture_fraction`` of its surface, gets none."""
    from bonegraph.geometry.mesh.topology import face_areas
    from bonegraph.geometry.reduce.cortical_shell import cortex_free_faces

    facing = facing_masks(meshes, fracture, params)
    masks, refused = {}, {}
    for name, (v, f) in meshes.items():
        if volume is not None:
            found = cortex_free_faces(v, f, volume.voxels, volume.index_to_patient(), cortical_hu=params.cortical_hu,
                                      contrast_hu=params.contrast_hu, close_rings=fracture.close_rings,
                                      min_area_mm2=fracture.min_area_mm2)
            if facing is not None:
                found &= facing[name]
        elif facing is not None:
            found = facing[name]
        else:
            found = fracture.faces(v, f)
        areas = face_areas(v, f)
        found_mm2, total_mm2 = float(areas[found].sum()), float(areas.sum())
        if found_mm2 < params.min_fracture_mm2:
            refused[name] = (f"{found_mm2:.0f} mm2 of fracture surface found, under min_fracture_mm2 "
                             f"{params.min_fracture_mm2:g} (an intact bone?)")
        elif found_mm2 > params.max_fracture_fraction * total_mm2:
            refused[name] = (f"{found_mm2 / total_mm2:.0%} of its surface reads as fracture, over "
                             f"max_fracture_fraction {params.max_fracture_fraction:g}: the fracture surface "
                             "cannot be told from the cortex")
        masks[name] = np.zeros_like(found) if name in refused else found
    return masks, refused


def facing_masks(meshes: dict, fracture, params: FractureSurfaceParams) -> dict[str, np.ndarray] | None:
    """name -> (m,) bool: the faces facing a neighbour within ``neighbour_gap_mm`` as scanned (tidied by
    ``fracture``'s rings and patch size), or None when ``neighbour_gap_mm`` is 0 (off)."""
    from bonegraph.geometry.reduce.facing_surfaces import facing_faces

    if params.neighbour_gap_mm <= 0:
        return None
    return facing_faces(meshes, gap_mm=params.neighbour_gap_mm, close_rings=fracture.close_rings,
                        min_area_mm2=fracture.min_area_mm2)


class FractureContactParams(ScreenedSurfaceParams):
    """reduce.icp.fracture_contact: a fragment not matched, or whose refinement is flagged, keeps its coarse pose."""


@node("reduce.icp.fracture_contact", version=1, interface="reduce.icp", params=FractureContactParams,
      libraries=("scipy",), **ICP_PORTS)
def icp_fracture_contact(*, fragments: Fragments, transforms: Transforms, params: FractureContactParams) -> dict:
    """Refine coarse poses (landmarks) on the fracture surfaces (rough faces) by ICP that penalises
    interpenetration, no global search; a refinement scoring below min_score keeps the coarse pose."""
    from bonegraph.geometry.reduce.refine_from_pose import refine_from_poses
    from bonegraph.geometry.reduce.surface_match import MatchOptions

    missing = [n for n in transforms.names if n not in fragments.names]
    if missing:
        raise InputDataError(f"reduce.icp.fracture_contact: transforms name fragments {missing} that are not in "
                             f"the input; have {list(fragments.names)}")
    meshes = {name: (fragments[name].vertices, fragments[name].faces) for name in transforms.names}
    masks, refused = fracture_masks(meshes, fracture_options(params), None, params)
    options = MatchOptions(penetration_weight=params.penetration_weight, contact_mm=params.contact_mm,
                           min_score=params.min_score)
    steps = refine_from_poses(meshes, masks, dict(transforms.items()), options)
    matrices = {transforms.names[0]: transforms[transforms.names[0]]} | {r.name: r.matrix for r in steps}
    rows = [{"fragment": r.name, "onto": r.onto, "score": r.score, "contact_fraction": r.contact_fraction,
             "penetration_fraction": r.penetration_fraction, "rms_mm": r.rms_mm, "applied": r.applied,
             "change_rms_mm": r.change_rms_mm, "change_rotation_deg": r.change_deg,
             "warning": "" if r.applied else (f"fragment {r.name!r}: its coarse (landmark) pose is kept, the fracture "
                                              f"surfaces do not refine it: {refused.get(r.name, r.why)}; check "
                                              "the landmarks")}
            for r in steps]
    return {"transforms": Transforms.from_dict(matrices), "report": Table(tuple(rows), "fracture-contact refinement")}


class MirrorTemplateParams(FractureSurfaceParams, PlacingParams):
    seeds: tuple[int, ...] = param((0, 1, 2, 3), "Template fit: one RANSAC run per seed (numpy generator)")
    template_voxel_mm: float = param(3.0, "Template fit: cortex and template thinned to one point per voxel of "
                                     "this size for the features", unit="mm", gt=0, le=20)
    template_draws: int = param(8000, "Template fit: RANSAC triples drawn per seed", ge=100, le=1000000)
    cortex_voxel_mm: float = param(2.0, "Template fit: the intact-cortex samples fitted by ICP, one face per "
                                   "voxel of this size", unit="mm", gt=0, le=20)
    template_contact_mm: float = param(1.0, "Template fit: a cortex sample within this of the mirrored template "
                                       "fits it (the two sides differ by about this)", unit="mm", gt=0, le=20)
    min_template_score: float = param(0.5, "Flag a fragment whose cortex fits the mirrored template below this "
                                      "share of its area", ge=0, le=1)
    max_refine_mm: float = param(10.0, "Refinement against the other fragments may move a fragment at most this "
                                 "far from its template pose (RMS over its fracture samples)", unit="mm",
                                 gt=0, le=100)
    refine_voxel_mm: float = param(1.0, "Refinement against the other fragments: fracture samples and probes "
                                   "thinned to one per voxel of this size", unit="mm", gt=0, le=20)
    template_slack: float = param(0.05, "Refinement against the other fragments whose fracture surfaces do not "
                                  "mate (score below min_score) may lower the share of a fragment's cortex on "
                                  "the mirrored template by at most this", ge=0, le=1)


@node("reduce.mirror_template", version=3, inputs={"fragments": Fragments, "template": Mesh},
      outputs={"transforms": Transforms, "report": Table, "plane": Table}, params=MirrorTemplateParams,
      libraries=("open3d-cpu", "scipy"))
def mirror_template(*, fragments: Fragments, template: Mesh, params: MirrorTemplateParams) -> dict:
    """Poses from the intact contralateral bone: mirrored across the mid-sagittal plane found from the
    scan's symmetry, each fragment's intact cortex fitted onto it (FPFH + seeded RANSAC, ICP), then
    the fragments refined against each other by their fracture surfaces (ICP that penalises
    interpenetration). A flagged pose is not applied, nor one resting on a fragment so kept (trusted_poses):
    that fragment keeps its input pose and its row warns."""
    from bonegraph.geometry.reduce.icp import pose_change
    from bonegraph.geometry.reduce.mirror_reduction import MirrorOptions, reduce_by_mirrored_template
    from bonegraph.geometry.reduce.surface_match import MatchOptions
    from bonegraph.geometry.reduce.trusted_poses import decide

    if not len(fragments):
        raise InputDataError("reduce.mirror_template: no fragments to reduce; check the fragments input")
    if not params.seeds:
        raise ParamError("reduce.mirror_template.seeds: empty; give at least one seed, e.g. [0, 1, 2, 3]")
    reference = checked_reference(fragments, params, "reduce.mirror_template")
    shared = {"min_score": params.min_score, "margin": params.margin, "distinct_mm": params.distinct_mm,
              "penetration_weight": params.penetration_weight}
    options = MirrorOptions(
        cortex_voxel_mm=params.cortex_voxel_mm, max_refine_mm=params.max_refine_mm,
        template_slack=params.template_slack, refine_voxel_mm=params.refine_voxel_mm,
        template=MatchOptions(voxel_mm=params.template_voxel_mm, seeds=tuple(params.seeds),
                              draws=params.template_draws, contact_mm=params.template_contact_mm,
                              **shared | {"min_score": params.min_template_score}),
        fracture=MatchOptions(contact_mm=params.contact_mm, input_pose=params.try_input_pose, **shared))
    meshes = {name: (mesh.vertices, mesh.faces) for name, mesh in fragments.items()}
    fracture = fracture_options(params)
    result = reduce_by_mirrored_template(meshes, (template.vertices, template.faces), reference, fracture, options,
                                         facing_masks(meshes, fracture, params))
    poses = {reference: np.eye(4)} | {step.name: step.matrix for step in result.steps}
    # doubtful, or resting on a doubtful one: not applied (trusted_poses, as the matching decides)
    kept = {d.step.name: d.why for d in decide(result.steps, {n: fragments[n].vertices for n in poses}) if d.kept}
    matrices = {name: np.eye(4) if name in kept else pose for name, pose in poses.items()}
    fits = result.fits

    def row(name: str, onto: str, match, final_score: float) -> dict:
        vertices = fragments[name].vertices
        change_rms, _, change_deg = pose_change(np.eye(4), poses[name], vertices)
        warning = ambiguity_warning(name, onto, match, params.landmarks_hint)
        if name in kept:
            why = warning or f"fragment {name!r} onto {onto!r}: {kept[name]}"
            warning = f"{why} (not moved: kept at its input pose; the pose found would move it {change_rms:.1f} mm)"
        return {"fragment": name, "onto": onto, "template_score": fits[name].score,
                "template_second_score": fits[name].second_score, "score": match.score, "final_score": final_score,
                "method": match.method, "fracture_faces": result.fracture_faces[name],
                "change_from_template_mm": pose_change(result.template_poses[name], poses[name], vertices)[0],
                "ambiguous": match.ambiguous, "applied": name not in kept, "match_change_rms_mm": change_rms,
                "match_change_rotation_deg": change_deg, "warning": warning}

    rows = [row(reference, "the mirrored template", fits[reference], float("nan"))]
    rows += [row(step.name, step.onto or "the mirrored template", step.match, step.final_score)
             for step in result.steps]
    plane = result.plane
    plane_row = {"normal_x": float(plane.normal[0]), "normal_y": float(plane.normal[1]),
                 "normal_z": float(plane.normal[2]), "offset_mm": plane.offset_mm,
                 "asymmetry_deg": plane.asymmetry_deg}
    return {"transforms": Transforms.from_dict(matrices), "report": Table(tuple(rows), "mirrored-template reduction"),
            "plane": Table((plane_row,), "mid-sagittal plane (n . x = offset, LPS mm)")}


@node("reduce.apply", version=1, inputs={"fragments": Fragments, "transforms": Transforms},
      outputs={"fragments": Fragments})
def apply(*, fragments: Fragments, transforms: Transforms, params) -> dict:
    """Move every fragment by its transform (exact float64; fragments without one stay put)."""
    from bonegraph.geometry.reduce.rigid_transform import apply_transform

    def moved(name, mesh):
        matrix = transforms[name]
        faces = mesh.faces if np.linalg.det(matrix[:3, :3]) > 0 else mesh.faces[:, ::-1]
        return mesh.replace(vertices=apply_transform(matrix, mesh.vertices), faces=faces)

    return {"fragments": fragments.map(moved)}


@node("io.export_transforms", version=1, inputs={"transforms": Transforms}, outputs={"files": Files})
def export_transforms(*, transforms: Transforms, params) -> dict:
    """Write transforms.json (4x4 per fragment, LPS mm) and transforms/<fragment>.tfm for 3D Slicer."""
    import json

    from bonegraph.geometry.reduce.rigid_transform import itk_transform_text

    document = {
        "coordinate_system": "LPS",
        "units": "mm",
        "convention": "p_reduced = M[:3, :3] @ p + M[:3, 3] (moves each fragment into place)",
        "order": list(transforms.names),
        "transforms": {name: matrix.tolist() for name, matrix in transforms.items()},
    }
    files = {"transforms.json": (json.dumps(document, indent=2) + "\n").encode()}
    files.update({f"transforms/{name}.tfm": itk_transform_text(matrix).encode()
                  for name, matrix in transforms.items()})
    return {"files": Files(files)}
