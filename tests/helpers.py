"""Shared test helpers (importable because pytest puts tests/ on sys.path)."""
import numpy as np

from ins_gnss import frames


def random_rotation(rng, scale=np.pi):
    phi = rng.standard_normal(3)
    phi *= scale * rng.uniform(0.2, 1.0) / np.linalg.norm(phi)
    return frames.rotation_matrix(phi)
