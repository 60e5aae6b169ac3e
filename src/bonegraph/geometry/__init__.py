"""bonegraph.geometry."""
