"""bonegraph.report."""
