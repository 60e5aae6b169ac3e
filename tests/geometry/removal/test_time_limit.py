"""geometry/removal/time_limit.py: each removal method stops inside its rounds once its deadline passed."""

from __future__ import annotations

import time

import pytest

from bonegraph.geometry.removal.pair_setup import RemovalPair
from bonegraph.geometry.removal.time_limit import NO_DEADLINE, Deadline, TimeLimitExceeded
from overlap_cases import sphere_pair


def test_a_deadline_raises_only_once_it_has_passed():
    deadline = Deadline.after(0.05)
    deadline.check("waiting")
    time.sleep(0.06)
    with pytest.raises(TimeLimitExceeded, match="waiting passed the 0.05 s time limit"):
        deadline.check("waiting")
    NO_DEADLINE.check("anything")


@pytest.mark.parametrize(("method", "loop"), [
    ("project", "the clearance projection"),
    ("boolean", "the clearance projection"),  # its projected share comes first
    ("laplacian", "the Laplacian flattening"),
])
def test_every_removal_method_checks_its_deadline_in_its_rounds(method, loop):
    from bonegraph.geometry.removal.boolean_ops import boolean_pair
    from bonegraph.geometry.removal.clearance_projection import project_pair
    from bonegraph.geometry.removal.laplacian_flatten import laplacian_flatten_pair

    call = {"project": project_pair, "boolean": boolean_pair, "laplacian": laplacian_flatten_pair}[method]
    given = {"project": project_pair} if method == "boolean" else {}
    passed = Deadline(time.monotonic() - 1.0, 1.0)
    with pytest.raises(TimeLimitExceeded, match=loop):
        call(RemovalPair(*sphere_pair(), 0.2, 0.5), deadline=passed, **given)


def test_the_boolean_touch_up_checks_its_deadline():
    from bonegraph.geometry.removal.boolean_ops import boolean_pair
    from bonegraph.geometry.removal.clearance_projection import project_pair

    with pytest.raises(TimeLimitExceeded, match="the Boolean's touch-up"):
        boolean_pair(
            RemovalPair(*sphere_pair(), 0.2, 0.0),
            deadline=Deadline(time.monotonic() - 1.0, 1.0),
            project=project_pair,
        )
