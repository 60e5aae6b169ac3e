"""imaging — from CT voxels to fragment surfaces: DICOM/NIfTI/NRRD reading, bone segmentation,
interior filling, fragment splitting, marching cubes, and the synthetic fractured-bone phantom.

Modules are imported on demand (``from bonegraph.imaging.segmentation import threshold``) so
that importing this package stays cheap.
"""
