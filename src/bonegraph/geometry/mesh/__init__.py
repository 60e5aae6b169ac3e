"""geometry.mesh — one mesh on its own: topology, validation, cleaning, holes, smoothing,
decimation, remeshing, vertex neighbourhoods, closed solids for the Booleans."""
