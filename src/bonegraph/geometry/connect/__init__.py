"""geometry.connect — what makes printed parts go together: the assembly plan (order, one direction
per fragment, the swept proof) and the pins along it."""
