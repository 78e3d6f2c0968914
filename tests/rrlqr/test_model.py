"""PolytopicModel, Weights and input validation."""

import re

import numpy as np
import pytest

from rrlqr import PolytopicModel, TimeVaryingModel, Weights, examples


def _model(**kw):
    args = dict(F0=np.eye(2), G0=np.ones((2, 1)), F=[0.1 * np.eye(2)], G=[np.zeros((2, 1))], dt=0.1)
    args.update(kw)
    return PolytopicModel(**args)


def test_shapes_and_read_only():
    m = _model()
    assert (m.n, m.m, m.V) == (2, 1, 1)
    with pytest.raises(ValueError):
        m.F0[0, 0] = 3.0


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        (dict(G0=np.ones((3, 1))), "G0 must have shape (2, m)"),
        (dict(F=[np.eye(3)]), "F[0] must have shape (2, 2), got (3, 3)"),
        (dict(F=[np.eye(2), np.eye(2)]), "same number of vertices"),
        (dict(F0=[[1.0, 2.0], [3.0]]), "F0 must be a numeric matrix"),
        (dict(F0=[[np.nan, 0.0], [0.0, 1.0]]), "F0 must be finite"),
        (dict(G=[]), "at least one vertex"),
        (dict(dt=0.0), "dt must be a finite number > 0"),
    ],
)
def test_bad_models_name_the_argument(kw, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        _model(**kw)


@pytest.mark.parametrize(
    ("Q", "R", "P0", "message"),
    [
        (np.diag([1.0, -1.0]), np.eye(1), np.eye(2), "Q must be positive definite"),
        (np.eye(2), np.zeros((1, 1)), np.eye(2), "R must be positive definite"),
        (np.array([[1.0, 0.5], [0.0, 1.0]]), np.eye(1), np.eye(2), "Q must be symmetric"),
        (np.eye(2), np.eye(1), np.eye(3), r"P0 must have shape \(2, 2\)"),
        (np.eye(2), [[np.inf]], np.eye(2), "R must be finite"),
    ],
)
def test_bad_weights(Q, R, P0, message):
    with pytest.raises(ValueError, match=message):
        Weights(Q, R, P0)


def test_symmetry_tolerance_is_relative():
    big = 1e12 * np.eye(2)
    big[0, 1] = 1e-3  # asymmetry tiny relative to the entries
    big[1, 0] = 0.0
    w = Weights(big, np.eye(1), np.eye(2))  # accepted and symmetrized
    np.testing.assert_array_equal(w.Q, w.Q.T)
    assert w.Q[0, 1] == w.Q[1, 0] == 0.5e-3
    small = np.eye(2)
    small[0, 1] = 1e-3  # the same asymmetry is large next to entries of size one
    with pytest.raises(ValueError, match="Q must be symmetric"):
        Weights(small, np.eye(1), np.eye(2))


def test_step_matches_matrices_for_a_batch():
    ex = examples.quadrotor()
    rng = np.random.default_rng(1)
    x, u = rng.normal(size=(5, 8)), rng.normal(size=(5, 4))
    a = rng.dirichlet(np.ones(2), size=5)
    F, G = ex.model.matrices(a)
    expected = np.einsum("bij,bj->bi", F, x) + np.einsum("bij,bj->bi", G, u)
    np.testing.assert_allclose(ex.model.step(x, u, a), expected, rtol=1e-13, atol=1e-13)


def test_scaled_and_nominal():
    m = examples.paper1().model
    s = m.scaled(2.0)
    np.testing.assert_array_equal(s.F, 2.0 * m.F)
    np.testing.assert_array_equal(s.G, m.G)
    assert np.all(m.nominal().F == 0) and np.all(m.nominal().G == 0)


def test_time_varying_requires_consistent_sizes():
    a = _model()
    b = PolytopicModel(np.eye(3), np.ones((3, 1)), [np.eye(3)], [np.zeros((3, 1))])
    with pytest.raises(ValueError, match=r"models\[1\]"):
        TimeVaryingModel((a, b))
    assert TimeVaryingModel.constant(a, 3).horizon == 3
