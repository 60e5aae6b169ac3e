"""geometry.overlap — overlap detection: intersecting faces, regions and penetration depth,
the fracture zone."""
