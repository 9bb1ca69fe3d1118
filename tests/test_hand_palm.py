"""Batched Kabsch fit of the palm (polar factor, with the SVD fallback)."""

from __future__ import annotations

import numpy as np

from handbridge.hand import random_rigid_transforms
from handbridge.hand.palm import fit_rigid_batch, polar_rotation


def _svd_reference(m: np.ndarray, o: np.ndarray) -> np.ndarray:
    out = []
    for obs in o:
        mc, oc = m.mean(0), obs.mean(0)
        u, _, vt = np.linalg.svd((obs - oc).T @ (m - mc))
        d = np.sign(np.linalg.det(u @ vt))
        r = u @ np.diag([1.0, 1.0, d]) @ vt
        t = np.eye(4)
        t[:3, :3], t[:3, 3] = r, oc - r @ mc
        out.append(t)
    return np.array(out)


def test_exact_points_give_the_transform(rng: np.random.Generator) -> None:
    m = rng.normal(scale=0.05, size=(6, 3))
    truth = random_rigid_transforms(rng, 500)
    o = np.einsum("nij,mj->nmi", truth[:, :3, :3], m) + truth[:, None, :3, 3]
    assert np.allclose(fit_rigid_batch(m, o), truth, atol=1e-12)


def test_noisy_and_mirrored_points_match_svd(rng: np.random.Generator) -> None:
    m = rng.normal(scale=0.05, size=(6, 3))
    truth = random_rigid_transforms(rng, 300)
    o = np.einsum("nij,mj->nmi", truth[:, :3, :3], m) + truth[:, None, :3, 3]
    o = o + rng.normal(scale=0.01, size=o.shape)
    o[:50] *= [-1.0, 1.0, 1.0]  # mirror images: the polar factor is improper, SVD path
    o[50:52] = o[50:52, :1]  # all points equal: degenerate
    got = fit_rigid_batch(m, o)
    assert np.allclose(np.linalg.det(got[:, :3, :3]), 1.0)
    assert np.allclose(got[52:], _svd_reference(m, o[52:]), atol=1e-10)
    assert np.allclose(got[:50], _svd_reference(m, o[:50]), atol=1e-10)


def test_polar_rotation_of_rotations_is_identity_map(rng: np.random.Generator) -> None:
    r = random_rigid_transforms(rng, 100)[:, :3, :3]
    assert np.allclose(polar_rotation(r * 3.0), r, atol=1e-14)
