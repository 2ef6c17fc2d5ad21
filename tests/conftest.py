import os
from pathlib import Path

import numpy as np
import pytest

SHARED = Path(__file__).resolve().parents[1].parent / "shared"


@pytest.fixture
def rng():
    return np.random.default_rng(0)


@pytest.fixture(scope="session")
def shared_dir():
    if not SHARED.exists():
        pytest.skip(f"{SHARED} is absent (the project's shared data lies beside the checkout)")
    return SHARED


@pytest.fixture(scope="session")
def quick_data(tmp_path_factory):
    """The quick synthetic benchmark (2 scenes x 20 frames, depth 120 x 160), generated once
    for the session: the tests that run `reconbench run --quick --data-dir` on it only read it
    (and the GT caches a run adds are the same for every run)."""
    from bench.synthetic import ensure_split

    d = tmp_path_factory.mktemp("quick-data")
    ensure_split("test", data_dir=d, quick=True, progress=False)
    return d


@pytest.fixture(scope="session")
def tiny_synthetic_scene():
    """One small rendered room (20 frames, 120 x 160), shared by the tests that need a scene."""
    from bench.synthetic import make_scene

    return make_scene(seed=0, n_frames=20, hw=(120, 160))


os.environ.setdefault("OMP_NUM_THREADS", "2")
