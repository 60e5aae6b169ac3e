"""geometry.spatial — the shared queries: broadphase boxes, exact triangle–triangle tests, signed
distance to a surface, face gaps, surface deviation (numba kernels on (V, F) arrays, mm)."""
