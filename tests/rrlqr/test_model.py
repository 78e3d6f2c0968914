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


# --- validation branches and the arithmetic of the model, each against its own property ------------------
@pytest.mark.parametrize(("F0", "message"), [(np.ones((2, 3)), "F0 must be a square"),
                                             (np.ones(3), "F0 must be a square"),
                                             (np.zeros((0, 0)), "n >= 1")])
def test_non_square_or_empty_F0_is_refused(F0, message):
    with pytest.raises(ValueError, match=message):
        PolytopicModel(F0, np.ones((2, 1)), [np.eye(2)], [np.zeros((2, 1))])


def test_inputs_given_as_vectors_are_columns():
    m = PolytopicModel(np.eye(2), [1.0, 2.0], [np.zeros((2, 2))], [[0.5, 0.0]])
    assert m.G0.shape == (2, 1) and m.G.shape == (1, 2, 1)
    np.testing.assert_array_equal(m.G0[:, 0], [1.0, 2.0])
    with pytest.raises(ValueError, match="m >= 1"):
        PolytopicModel(np.eye(2), np.zeros((2, 0)), [np.zeros((2, 2))], [np.zeros((2, 0))])


@pytest.mark.parametrize("dt", [True, "0.1", -1.0, float("inf")])
def test_dt_must_be_a_positive_number(dt):
    with pytest.raises(ValueError, match="dt must be"):
        _model(dt=dt)


def test_sizes_and_derived_models():
    m = PolytopicModel(np.eye(3), np.ones((3, 2)), [np.eye(3), 2 * np.eye(3)], [np.ones((3, 2))] * 2, dt=0.5,
                       name="m")
    assert (m.n, m.m, m.V) == (3, 2, 2)
    s = m.scaled(0.5)
    np.testing.assert_array_equal(s.F, 0.5 * m.F)
    np.testing.assert_array_equal(s.F0, m.F0)
    np.testing.assert_array_equal(s.G, m.G)
    assert (s.dt, s.name) == (0.5, "m")
    nom = m.nominal()
    assert nom.V == 1 and nom.F.shape == (1, 3, 3) and nom.G.shape == (1, 3, 2)
    assert (nom.dt, nom.name) == (0.5, "m")


def test_matrices_are_convex_combinations():
    m = PolytopicModel(np.eye(2), np.ones((2, 1)), [np.eye(2), -np.eye(2)],
                       [np.ones((2, 1)), np.zeros((2, 1))])
    F, G = m.matrices([0.25, 0.75])
    np.testing.assert_allclose(F, np.eye(2) + 0.25 * np.eye(2) - 0.75 * np.eye(2))
    np.testing.assert_allclose(G, np.ones((2, 1)) * 1.25)
    F, G = m.matrices(np.eye(2))  # a batch of two points: the vertices
    assert F.shape == (2, 2, 2) and G.shape == (2, 2, 1)
    np.testing.assert_allclose(F[1], np.zeros((2, 2)))
    for bad in ([1.0], [0.2, 0.3, 0.5], np.ones((3, 3))):
        with pytest.raises(ValueError, match="alpha must have last dimension V=2"):
            m.matrices(bad)


def test_step_is_the_uncertain_system_one_sample_on():
    rng = np.random.default_rng(3)
    m = PolytopicModel(rng.normal(size=(3, 3)), rng.normal(size=(3, 2)), rng.normal(size=(2, 3, 3)),
                       rng.normal(size=(2, 3, 2)))
    x, u, a = rng.normal(size=3), rng.normal(size=2), np.array([0.3, 0.7])
    F, G = m.matrices(a)
    np.testing.assert_allclose(m.step(x, u, a), F @ x + G @ u, rtol=1e-13, atol=1e-13)
    # broadcasting: one alpha for a batch of states
    xs, us = rng.normal(size=(4, 3)), rng.normal(size=(4, 2))
    np.testing.assert_allclose(m.step(xs, us, a), xs @ F.T + us @ G.T, rtol=1e-12, atol=1e-12)


def test_closed_loops():
    m = PolytopicModel(np.eye(2), np.ones((2, 1)), [np.eye(2), -np.eye(2)],
                       [np.ones((2, 1)), np.zeros((2, 1))])
    K = np.array([[0.5, -0.25]])
    cl = m.vertex_closed_loops(K)
    for i in range(2):
        np.testing.assert_allclose(cl[i], m.F0 + m.F[i] + (m.G0 + m.G[i]) @ K)
    with pytest.raises(ValueError, match=r"K must have shape \(1, 2\)"):
        m.closed_loop(np.ones((2, 2)), [0.5, 0.5])


def test_time_varying_models_check_every_size():
    a = _model()
    with pytest.raises(ValueError, match="at least one step"):
        TimeVaryingModel(())
    with pytest.raises(ValueError, match=r"models\[1\] must be a PolytopicModel"):
        TimeVaryingModel((a, "not a model"))
    other_m = PolytopicModel(np.eye(2), np.ones((2, 2)), [np.eye(2)], [np.zeros((2, 2))])
    with pytest.raises(ValueError, match=r"models\[1\] has \(n, m, V\) = \(2, 2, 1\), expected \(2, 1, 1\)"):
        TimeVaryingModel((a, other_m))
    other_v = PolytopicModel(np.eye(2), np.ones((2, 1)), [np.eye(2)] * 2, [np.zeros((2, 1))] * 2)
    with pytest.raises(ValueError, match=r"models\[2\]"):
        TimeVaryingModel((a, a, other_v))
    for horizon in (0, -1):
        with pytest.raises(ValueError, match="horizon must be >= 1"):
            TimeVaryingModel.constant(a, horizon)
    tv = TimeVaryingModel((a, a.scaled(2.0)))
    assert tv.horizon == 2 and tv[1].F[0, 0, 0] == 2 * a.F[0, 0, 0] and tv[0] is a


def test_weights_check_definiteness_and_sizes():
    with pytest.raises(ValueError, match="P0 must be positive definite"):
        Weights(np.eye(2), np.eye(1), -np.eye(2))
    w = Weights(np.eye(2), 3.0, np.eye(2))  # a scalar R is a 1x1 matrix
    assert w.R.shape == (1, 1) and w.R[0, 0] == 3.0
    with pytest.raises(ValueError):
        w.Q[0, 0] = 2.0  # read-only
    w.check_sizes(2, 1)
    for n, m, message in ((3, 1, r"Q must have shape \(3, 3\)"), (2, 2, r"R must have shape \(2, 2\)")):
        with pytest.raises(ValueError, match=message):
            w.check_sizes(n, m)
    w2 = Weights(np.eye(2), np.eye(1), np.eye(2))
    object.__setattr__(w2, "P0", np.eye(3))  # only reachable by force: the check still names P0
    with pytest.raises(ValueError, match=r"P0 must have shape \(2, 2\)"):
        w2.check_sizes(2, 1)
    ident = Weights.identity(3, 2)
    np.testing.assert_array_equal(ident.Q, np.eye(3))
    np.testing.assert_array_equal(ident.R, np.eye(2))
    np.testing.assert_array_equal(ident.P0, np.eye(3))
