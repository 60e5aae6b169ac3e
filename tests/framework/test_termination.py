"""termination.py: SIGTERM raises Terminated, but never inside an uninterrupted block."""

import os
import signal
import time

import pytest

from bonegraph.termination import Terminated, raise_on_sigterm, uninterrupted


@pytest.fixture
def sigterm_raises():
    previous = signal.getsignal(signal.SIGTERM)
    raise_on_sigterm()
    yield
    signal.signal(signal.SIGTERM, previous)


def test_sigterm_inside_an_uninterrupted_block_is_raised_when_it_ends(sigterm_raises):
    done = []
    with pytest.raises(Terminated):
        with uninterrupted():
            os.kill(os.getpid(), signal.SIGTERM)
            done.append("first")
            with uninterrupted():
                done.append("nested")
            done.append("last")
    assert done == ["first", "nested", "last"]


def test_sigterm_outside_raises_at_once(sigterm_raises):
    with pytest.raises(Terminated):
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(30)   # interrupted: the handler raises (else: DID NOT RAISE)
