"""bonegraph.exporters."""
