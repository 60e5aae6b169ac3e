"""geometry — (V, F) mesh algorithms, one sub-package per pipeline step.

Arrows point down only: ``spatial`` (shared queries) < ``mesh`` < the steps ``reduce``, ``overlap``,
``measure`` < ``removal`` (which checks the walls it leaves); a step imports the layers below it,
never a sibling step (``tests/test_import_layers.py`` enforces it).
"""
