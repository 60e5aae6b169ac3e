"""io — every file bonegraph reads or writes: meshes (STL/PLY/OBJ/OFF), volumes (DICOM, NIfTI,
NRRD), landmark files, 3MF assemblies."""
