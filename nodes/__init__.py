"""bonegraph_nodes — the built-in node catalogue: thin declarations over src/bonegraph algorithms.

Every module in this package is imported by ``bonegraph.registry.discover``. Keep heavy
imports (open3d, pymeshlab, skimage, numba) inside the node functions so that listing
the catalogue and replaying a cached run stay fast.
"""
