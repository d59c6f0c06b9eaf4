"""Shared test helpers: random rotations, and the errors of a solution against a truth table
(`solution_errors`, which lives in ins_gnss.protocols because the scripts that print the
figures the tests bound use it too; independent of ins_gnss.evaluate)."""
import numpy as np

from ins_gnss import frames
from ins_gnss.protocols import solution_errors  # noqa: F401  (re-exported for the tests)


def random_rotation(rng, scale=np.pi):
    phi = rng.standard_normal(3)
    phi *= scale * rng.uniform(0.2, 1.0) / np.linalg.norm(phi)
    return frames.rotation_matrix(phi)
