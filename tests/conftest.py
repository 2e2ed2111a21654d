"""Shared fixtures: paths to the real research data copied into tests/data (see its README), and
the expensive objects of the simulated rig that several test files use (built once a session).

The rig objects are shared read-only: a test that changes one (its data, its meta) would change
the next test's input, so the target's fixture checks at the end of the session that its arrays
are bit for bit the ones it made (an FRF's arrays are read-only already).  A test that needs to
change one makes its own."""

import hashlib
from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).resolve().parent / "data"


@pytest.fixture
def research_data() -> Path:
    """Folder with the real, third-party test data (RPC III file, road profile, IRI reference)."""
    return DATA


def _digest(*arrays: np.ndarray) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


@pytest.fixture(scope="session")
def short_road_target():
    """The short road target of the rig tests: the paper's mediocre road, 100 m at 20 m/s (5 s),
    at 1024 Hz, the shipped bus (:func:`rpc.targets.make_road_target`, deterministic)."""
    from rpc.targets import make_road_target

    tg = make_road_target(length_m=100.0, speed_mps=20.0, fs=1024.0)
    before = _digest(tg.responses.data, tg.wheel_inputs.data)
    yield tg
    assert _digest(tg.responses.data, tg.wheel_inputs.data) == before, \
        "a test changed the shared short_road_target: make a copy in that test"


@pytest.fixture(scope="session")
def ideal_nlc_rig():
    """The ideal rig (the paper's model) with the NLC at the paper's road-test poles.  It keeps no
    state between runs (its noise seed and oil temperature belong to the realistic rig only), so
    every test that plays it sees the same rig."""
    from innerloop import controller_from_name, make_rig

    rig = make_rig(controller_from_name("nlc"), "ideal")
    assert rig.rig_name == "ideal" and rig.imperfections is None      # the sharing relies on it
    return rig


@pytest.fixture(scope="session")
def ideal_nlc_frf(ideal_nlc_rig, short_road_target):
    """The FRF of :func:`ideal_nlc_rig` identified for :func:`short_road_target` (its wheel inputs
    shape the multisine), 0.5-50 Hz, 2 realisations, seed 0: what the iteration tests on the
    nonlinear rig start from.  Its arrays are read-only."""
    from rpc.identify import identify_rig

    frf = identify_rig(ideal_nlc_rig, target=short_road_target, band=(0.5, 50.0), seed=0,
                       n_realisations=2).frf
    assert not frf.H.flags.writeable
    return frf
