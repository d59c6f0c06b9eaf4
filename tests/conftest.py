import numpy as np
import pytest

from ins_gnss import frames


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)


@pytest.fixture
def frame():
    return frames.TangentialFrame(35.0, 139.0, 40.0)
