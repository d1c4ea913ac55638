import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from strategies import affine_maps, configurations

from rhf_opt import FormationError, affinely_spans, fit_affine, in_affine_image


def test_spans_basic():
    assert affinely_spans([[0, 0], [1, 0], [0, 1]])
    assert not affinely_spans([[0, 0], [1, 1], [2, 2]])  # collinear
    assert not affinely_spans([[0, 0], [1, 0]])  # too few
    assert not affinely_spans([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])  # coplanar in 3D
    assert affinely_spans([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])


def test_spans_is_scale_invariant():
    r = np.array([[0, 0], [1, 0], [0, 1]]) * 1e-6
    assert affinely_spans(r) and affinely_spans(r * 1e12)


@given(configurations(), st.data())
def test_fit_recovers_map(r, data):
    a, b = data.draw(affine_maps(r.shape[1]))
    a_fit, b_fit, res = fit_affine(r, r @ a.T + b)
    np.testing.assert_allclose(a_fit, a, atol=1e-8)
    np.testing.assert_allclose(b_fit, b, atol=1e-8)
    assert res < 1e-8
    assert in_affine_image(r, r @ a.T + b)


@given(configurations())
def test_perturbed_is_not_in_image(r):
    p = r.copy()
    p[0] += 0.5
    assert not in_affine_image(r, p, tol=1e-6)


def test_singular_image_of_pentagon_line():
    from rhf_opt import named_shape

    r = named_shape("pentagon")
    assert in_affine_image(r, r @ np.array([[2, 0], [0.5, 0]]).T)


@pytest.mark.parametrize(
    "bad, match",
    [
        ([[0, 0], [1, np.nan], [0, 1]], "agent 1, coordinate 1 is nan"),
        ([[0, 0, 0, 0]], "shape"),
        ([0, 1, 2], "shape"),
        ([["a", "b"]], "numeric"),
        ([[0, 0], [1, np.inf], [0, 1]], "not finite"),
    ],
)
def test_bad_points(bad, match):
    with pytest.raises(FormationError, match=match):
        affinely_spans(bad)


def test_fit_errors():
    with pytest.raises(FormationError, match="does not match"):
        fit_affine([[0, 0], [1, 0], [0, 1]], [[0, 0], [1, 0]])
    with pytest.raises(FormationError, match="do not affinely span"):
        fit_affine([[0, 0], [1, 1], [2, 2]], [[0, 0], [1, 0], [0, 1]])
    with pytest.raises(FormationError, match="tol"):
        in_affine_image([[0, 0], [1, 0], [0, 1]], [[0, 0], [1, 0], [0, 1]], tol=-1)
