"""Artefacts: typed immutable values on graph edges, with content hashes and codecs."""

from bonegraph.artifacts.base import ARTIFACT_KINDS, Artifact, read_artifact, write_artifact
from bonegraph.artifacts.data import Files, Record, Table
from bonegraph.artifacts.mesh import Fragments, Mesh
from bonegraph.artifacts.paths import InputPath

__all__ = [
    "ARTIFACT_KINDS",
    "Artifact",
    "Files",
    "Fragments",
    "InputPath",
    "Mesh",
    "Record",
    "Table",
    "read_artifact",
    "write_artifact",
]
