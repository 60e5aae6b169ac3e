"""geometry.measure — measurements of the result: gaps, wall thickness (and thickening)."""
