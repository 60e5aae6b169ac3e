"""io/volumes.py — NIfTI (.nii, .nii.gz) and NRRD (.nrrd, .nhdr) volumes onto the LPS grid.

NIfTI affines map voxel indices to RAS+ mm; NRRD states its ``space``. Both are turned into
the ``Volume`` grid convention (spacing per array axis, LPS direction columns, origin of voxel
[0, 0, 0]); array axes keep the file's order. Sheared or degenerate affines are refused.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bonegraph.errors import InputFileError

RAS_TO_LPS = np.diag([-1.0, -1.0, 1.0])
NRRD_SPACES = {
    "left-posterior-superior": np.eye(3), "LPS": np.eye(3),
    "right-anterior-superior": RAS_TO_LPS, "RAS": RAS_TO_LPS,
    "left-anterior-superior": np.diag([1.0, -1.0, 1.0]), "LAS": np.diag([1.0, -1.0, 1.0]),
}


def grid_from_lps_matrix(path: Path, matrix: np.ndarray, offset: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(spacing (3,), origin (3,), direction (3, 3)) from ``patient = matrix @ index + offset`` (LPS)."""
    spacing = np.linalg.norm(matrix, axis=0)
    if not (np.isfinite(matrix).all() and (spacing > 0).all()):
        raise InputFileError(path, "the voxel-to-world matrix is degenerate; fix the header")
    direction = matrix / spacing
    if not np.allclose(direction.T @ direction, np.eye(3), atol=1e-4):
        raise InputFileError(path, "the voxel grid is sheared (non-orthogonal axes); resample it first")
    return spacing, np.asarray(offset, dtype=np.float64), direction


def volume_format(path: Path) -> str:
    """"nifti" or "nrrd" from the file name; ``InputFileError`` otherwise."""
    name = path.name.lower()
    if name.endswith((".nii", ".nii.gz")):
        return "nifti"
    if name.endswith((".nrrd", ".nhdr")):
        return "nrrd"
    raise InputFileError(path, "unknown volume format; give a .nii, .nii.gz, .nrrd or .nhdr file "
                         "(DICOM folders go to io.load_dicom)")


def _format_errors() -> tuple[type[Exception], ...]:
    """The readers' own exception classes (nibabel ImageFileError, pynrrd NRRDError)."""
    from nibabel.filebasedimages import ImageFileError
    from nrrd.errors import NRRDError

    return ImageFileError, NRRDError


def read_volume_file(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(array (n0, n1, n2), spacing (3,) mm, origin (3,) LPS mm, direction (3, 3)) of a file."""
    path = Path(path)
    kind = volume_format(path)
    try:
        if kind == "nifti":
            import nibabel

            image = nibabel.load(str(path))
            array = np.asanyarray(image.dataobj)
            affine = RAS_TO_LPS @ np.asarray(image.affine, dtype=np.float64)[:3]
            matrix, offset = affine[:, :3], affine[:, 3]
        else:
            import nrrd

            array, header = nrrd.read(str(path))
            space = header.get("space", "left-posterior-superior")
            if space not in NRRD_SPACES:
                raise InputFileError(path, f"NRRD space {space!r} is not supported; use LPS or RAS")
            directions = np.asarray(header["space directions"], dtype=np.float64)
            to_lps = NRRD_SPACES[space]
            matrix = to_lps @ directions.T
            offset = to_lps @ np.asarray(header.get("space origin", np.zeros(3)), dtype=np.float64)
    except InputFileError:
        raise
    except (OSError, ValueError, KeyError, EOFError, TypeError, *_format_errors()) as exc:
        reason = str(exc).splitlines()[0][:100] if str(exc) else type(exc).__name__
        raise InputFileError(path, f"cannot read the {kind} file ({reason})") from None
    array = np.squeeze(array)
    if array.ndim != 3:
        raise InputFileError(path, f"expected a 3D volume, got shape {array.shape}")
    spacing, origin, direction = grid_from_lps_matrix(path, matrix, offset)
    return array, spacing, origin, direction
