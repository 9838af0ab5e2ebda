"""Building model (Eq 4-8, 26-28) against the paper's modal data and MODEL.md's sign."""

from __future__ import annotations

import numpy as np
import pytest

from rt_engine.core.model.building import C_PRINTED, K_PRINTED, Building, BuildingError


@pytest.fixture
def building():
    return Building.paper()


def test_modal_frequencies_match_paper(building):
    freqs, _ = building.modal()
    np.testing.assert_allclose(freqs, [1.09, 3.17, 4.74], atol=0.006)          # paper, 2-3 digits
    np.testing.assert_allclose(freqs, [1.0936, 3.1689, 4.7376], atol=1e-4)     # MODEL.md


def test_modal_damping_matches_paper(building):
    _, zeta = building.modal()
    np.testing.assert_allclose(zeta * 100, [0.31, 0.62, 0.63], atol=0.006)
    np.testing.assert_allclose(zeta * 100, [0.306, 0.619, 0.631], atol=6e-4)


def test_printed_k_in_n_per_m_gives_far_too_low_modes():
    freqs, _ = Building.paper(k_scale=1.0).modal()
    assert freqs[0] < 0.05 and freqs[2] < 0.2


def test_damper_force_sign_follows_eq4(building):
    # A static positive damper force F pushes floor 1 towards negative x (G_s = [-1, 0, 0]).
    A, B, E = building.state_space()
    x_static = -np.linalg.solve(A, B * 1e4)
    assert x_static[0] < 0 and np.all(x_static[:3] < 0)
    np.testing.assert_allclose(B, [0, 0, 0, -1 / 20253, 0, 0])
    np.testing.assert_allclose(E, [0, 0, 0, -1, -1, -1])


def test_weight():
    assert Building.paper().weight == pytest.approx(3 * 20253 * 9.80665)


def test_dict_round_trip(building):
    b2 = Building.from_dict(building.to_dict())
    np.testing.assert_array_equal(b2.K, building.K)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(M=np.diag([1.0, -1.0, 1.0])), "M"),
        (dict(M=np.ones((3, 3))), "M"),
        (dict(C=C_PRINTED + np.triu(np.ones((3, 3)), 1)), "C"),
        (dict(K=-K_PRINTED), "K"),
        (dict(K=np.full((3, 3), np.nan)), "K"),
        (dict(K=np.eye(2)), "K"),
        (dict(Gs=[1.0, 0.0]), "Gs"),
        (dict(C="abc"), "C"),
    ],
    ids=["negative-mass", "non-diagonal-M", "asymmetric-C", "negative-K", "nan-K", "wrong-shape-K",
         "short-Gs", "text-C"],
)
def test_bad_matrix_is_named(kwargs, field):
    with pytest.raises(BuildingError, match=rf"^{field}:"):
        Building(**kwargs)


def test_bad_k_scale():
    with pytest.raises(BuildingError, match="k_scale"):
        Building.paper(k_scale=float("nan"))
