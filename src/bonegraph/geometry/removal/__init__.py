"""geometry.removal — overlap removal with a print clearance.

``pair_setup`` (on ``pair_parts`` and the proof ``overlap_check``) is what every method shares;
the three methods ``laplacian_flatten``, ``clearance_projection`` and ``boolean_ops`` use it (and
``pushes``, ``seam_repair``, ``surface_offset``), never each other.
"""
