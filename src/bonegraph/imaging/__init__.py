"""bonegraph.imaging."""
