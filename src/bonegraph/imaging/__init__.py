"""imaging — from CT voxels to fragment surfaces: bone segmentation, interior filling, fragment
splitting, marching cubes, and the synthetic fractured-bone phantom (the DICOM, NIfTI and NRRD
files are read in ``bonegraph.io``).

Modules are imported on demand (``from bonegraph.imaging.segmentation import threshold``) so
that importing this package stays cheap.
"""
