"""geometry/reduce/mirror_reduction.py — put fragments back onto the mirrored contralateral bone, then onto each other.

For a paired bone (pelvis, femur, tibia) whose other side is intact:

1. the contralateral bone (the *template*) is mirrored across a first guess (``symmetry_plane``)
   and every fragment's intact cortex is registered onto it (``template_fit``: FPFH + seeded
   RANSAC, contact ICP, score, ambiguity);
2. the reference fragment stays: its fit fixes where the mirrored template lies, so the
   mirror S = (reference fit)⁻¹ · first guess maps the contralateral bone onto this side, and the
   mid-sagittal plane is read off S (``plane_of``). Every other fragment's *template pose* is
   its fit carried into the reference's frame;
3. the fragments are then refined against each other by their fracture surfaces, starting from
   their template poses: the pending fragment whose fracture surface rests most on the free
   fracture surfaces placed (``assembly``) goes next, refined by ``contact_icp`` (the
   interpenetration penalty included; samples and probes thinned to ``refine_voxel_mm``) onto
   them. The refined pose is kept when its fracture score is better than the template pose's, it
   has moved the fracture samples by at most ``max_refine_mm`` (RMS), and either the fracture
   surfaces mate (score at least ``min_score``) or the share of its cortex on the mirrored
   template has dropped by at most ``template_slack``: mating fracture surfaces correct the
   template (the two sides are not exact mirror images: a real contralateral hip bone leaves a
   template pose 3–4 mm off), surfaces that do not mate do not overrule it. At the end every
   pose is rescored against all the others (``assembly_check``).

With ``fracture.input_pose``, a fragment whose fracture surfaces mate as it lies (its input pose
scores at least ``min_score`` against the fragments placed, and no less than ``margin`` under the
template path's pose) keeps its input pose, trusted: a fragment the scan shows still in contact
needs no template, which only places the ones that have come away.

A pose is ambiguous when its template fit is (below ``min_score`` or a distinct pose as good: a
symmetric fragment) or when the final check flags it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from bonegraph.geometry.mesh.topology import face_areas
from bonegraph.geometry.reduce.assembly import (
    Assembly,
    FractureOptions,
    Fragments,
    PlacedFragment,
    resting_on,
    with_placed,
)
from bonegraph.geometry.reduce.assembly_check import checked_steps
from bonegraph.geometry.reduce.contact_icp import ContactSamples
from bonegraph.geometry.reduce.placed_union import placed_union
from bonegraph.geometry.reduce.rigid_transform import apply_transform, compose, invert, snapped
from bonegraph.geometry.reduce.surface_match import (
    MatchOptions,
    SurfaceMatch,
    contact_refined,
    fragment_samples,
    free_target,
    pose_score,
)
from bonegraph.geometry.reduce.symmetry_plane import Plane, first_guess, plane_of
from bonegraph.geometry.reduce.template_fit import cortex_samples, fit_to_template, one_per_voxel, template_of


@dataclass(frozen=True)
class MirrorOptions:
    """``cortex_voxel_mm``: cortex samples thinned to this; ``template``: the fit onto the mirrored
    template (its ``contact_mm`` allows for the two sides differing); ``fracture``: the refinement
    and scoring against the other fragments; ``max_refine_mm``: how far the refinement may move a
    fragment from its template pose (RMS over its fracture samples, mm); ``refine_voxel_mm``: the
    fracture samples and probes of the refinement thinned to this (mm); ``template_slack``: how much
    of its cortex's share on the template it may lose by it."""

    cortex_voxel_mm: float = 2.0
    refine_voxel_mm: float = 1.0
    template: MatchOptions = field(default_factory=lambda: MatchOptions(voxel_mm=3.0, draws=8000, contact_mm=1.0))
    fracture: MatchOptions = field(default_factory=MatchOptions)
    max_refine_mm: float = 10.0
    template_slack: float = 0.05


@dataclass(frozen=True)
class MirrorReduction:
    """``plane`` the mid-sagittal plane found; ``mirror`` (4, 4, det −1) maps the template onto this
    side in the reference's frame; ``fits`` each fragment's fit onto the mirrored template (its
    own frame to the first guess's); ``template_poses`` (name -> (4, 4)) before the refinement;
    ``steps`` the fragments but the reference, in the order they were placed; ``fracture_faces``
    (name -> count) found on each."""

    plane: Plane
    mirror: np.ndarray
    fits: dict[str, SurfaceMatch]
    template_poses: dict[str, np.ndarray]
    steps: list[PlacedFragment]
    fracture_faces: dict[str, int]


def rms_apart(a: np.ndarray, b: np.ndarray, points: np.ndarray) -> float:
    """RMS distance (mm) between ``points`` (k, 3) moved by the poses ``a`` and ``b`` (4, 4)."""
    if len(points) == 0:
        return 0.0
    return float(np.sqrt(np.mean(np.sum((apply_transform(a, points) - apply_transform(b, points)) ** 2, axis=1))))


def thinned(samples: ContactSamples, voxel_mm: float) -> ContactSamples:
    """``samples`` with its points (and, apart, its probes) thinned to one per ``voxel_mm`` voxel."""
    keep, probes = one_per_voxel(samples.points, voxel_mm), one_per_voxel(samples.probes, voxel_mm)
    return ContactSamples(samples.points[keep], samples.normals[keep], samples.areas[keep], samples.probes[probes])


def refined_step(fragments: Fragments, assembly: Assembly, name: str, start: np.ndarray, fit: SurfaceMatch,
                 doubt: str, on_template: Callable[[np.ndarray], float], options: MirrorOptions
                 ) -> tuple[SurfaceMatch, str]:
    """The match of fragment ``name`` from its template pose ``start`` (4, 4) (its ``fit`` onto the
    template; ``doubt`` why that pose is ambiguous, "" if not; ``on_template`` the share of its cortex
    on the template at a pose) against the free fracture surfaces placed, and the fragments it rests on."""
    samples, match_options = fragments.samples[name], fragments.options
    union = placed_union(fragments.meshes, assembly.poses, assembly.free)
    if not union.free.any() or len(samples.points) < 3:
        return SurfaceMatch(start, 0.0, 0.0, 0.0, float("nan"), "template", fit.second_score, fit.candidates,
                            True, doubt or "no fracture surface to refine against: template pose kept"), ""
    target, area = free_target(union)
    before = pose_score(samples, start, target, area, match_options)
    fit_icp = contact_refined(thinned(samples, options.refine_voxel_mm), start, target, match_options)
    after = pose_score(samples, fit_icp.matrix, target, area, match_options)
    mates = after[0] >= match_options.min_score
    if (after[0] > before[0] and rms_apart(fit_icp.matrix, start, samples.points) <= options.max_refine_mm
            and (mates or on_template(fit_icp.matrix) >= on_template(start) - options.template_slack)):
        matrix, (score, contact, penetration), method = fit_icp.matrix, after, "template + contact icp"
    else:
        matrix, (score, contact, penetration), method = start, before, "template"
    as_scanned = pose_score(samples, np.eye(4), target, area, match_options) if match_options.input_pose else None
    if (as_scanned is not None and as_scanned[0] >= match_options.min_score
            and as_scanned[0] >= score - match_options.margin):
        matrix, (score, contact, penetration), method, doubt = np.eye(4), as_scanned, "input pose", ""
    match = SurfaceMatch(matrix, score, contact, penetration, fit_icp.rms_mm, method, fit.second_score,
                         fit.candidates, bool(doubt), doubt)
    return match, resting_on(samples, matrix, union, target)


def next_fragment(fragments: Fragments, assembly: Assembly, starts: dict[str, np.ndarray]) -> str:
    """The pending fragment whose fracture surface, at its template pose, rests most on the free
    fracture surfaces placed (ties: the fragments' order)."""
    pending = [name for name in fragments.meshes if name not in assembly.poses]
    union = placed_union(fragments.meshes, assembly.poses, assembly.free)
    if not union.free.any():
        return pending[0]
    target, area = free_target(union)
    contact = [pose_score(fragments.samples[name], starts[name], target, area, fragments.options)[1]
               if len(fragments.samples[name].points) else 0.0 for name in pending]
    return pending[int(np.argmax(contact))]


def reduce_by_mirrored_template(
    meshes: dict[str, tuple[np.ndarray, np.ndarray]],
    template: tuple[np.ndarray, np.ndarray],
    reference: str,
    fracture: FractureOptions,
    options: MirrorOptions,
    masks: dict[str, np.ndarray] | None = None,
) -> MirrorReduction:
    """Poses of the fragments ``meshes`` (name -> (V (n, 3) mm, F)) from the contralateral bone
    ``template`` (V, F) (closed, outward, in the same scan frame); ``reference`` stays; ``masks``
    (name -> (m,) bool) their fracture faces, found by ``fracture`` when not given. See the module doc."""
    if masks is None:
        masks = {name: fracture.faces(v, f) for name, (v, f) in meshes.items()}
    template_vertices = np.asarray(template[0], dtype=np.float64)
    guess = first_guess(template_vertices, np.concatenate([v for v, _ in meshes.values()]))
    mirrored = template_of(apply_transform(guess, template_vertices), np.asarray(template[1])[:, ::-1])
    cortex = {name: cortex_samples(v, f, masks[name], options.cortex_voxel_mm) for name, (v, f) in meshes.items()}
    fits = {name: fit_to_template(cortex[name], mirrored, options.template) for name in meshes}
    to_reference = invert(fits[reference].matrix)
    mirror = compose(to_reference, guess)
    starts = {name: snapped(compose(to_reference, fit.matrix)) for name, fit in fits.items()}
    fragments = Fragments(meshes, masks, {name: fragment_samples(*meshes[name], masks[name]) for name in meshes},
                          {name: face_areas(*meshes[name]) for name in meshes}, fracture, options.fracture)
    assembly = Assembly({reference: np.eye(4)}, dict(masks), ())
    # the reference's fit places the template: were it ambiguous, so would every template pose be
    shared_doubt = f"the reference {reference!r} is: {fits[reference].reason}" if fits[reference].ambiguous else ""
    while len(assembly.poses) < len(meshes):
        name = next_fragment(fragments, assembly, starts)
        doubt = fits[name].reason if fits[name].ambiguous else shared_doubt

        def on_template(pose: np.ndarray, name: str = name) -> float:
            return pose_score(cortex[name], compose(fits[reference].matrix, pose), mirrored.target,
                              mirrored.area_mm2, options.template)[1]

        assembly = with_placed(fragments, assembly, name, *refined_step(fragments, assembly, name, starts[name],
                                                                        fits[name], doubt, on_template, options))
    steps = checked_steps(list(assembly.steps), meshes, masks, fragments.samples, reference, options.fracture)
    return MirrorReduction(plane_of(mirror, template_vertices.mean(axis=0)), mirror, fits, starts, steps,
                           {name: int(np.count_nonzero(mask)) for name, mask in masks.items()})
