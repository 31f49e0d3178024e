"""Grid labels checked against the dots' places: patches labelled whole steps off are cut off."""
import numpy as np
import pytest

from pcstrain.imaging.grid import coherent_with, label_grid


def _lattice(n: int = 21) -> tuple[np.ndarray, np.ndarray]:
    """Dots of an n x n grid seen in perspective (pitch 12-30 px across the image), and their labels."""
    j, i = np.mgrid[0:n, 0:n]
    ij = np.column_stack([i.ravel(), j.ravel()])
    H = np.array([[20.0, 3.0, 100.0], [-2.0, 18.0, 80.0], [0.012, 0.006, 1.0]])
    p = np.column_stack([ij, np.ones(len(ij))]) @ H.T
    return p[:, :2] / p[:, 2:], ij


def test_a_correct_lattice_keeps_its_labels():
    uv, ij = _lattice()
    labels, reached = label_grid(uv, 0)
    S = np.linalg.lstsq(np.column_stack([ij, np.ones(len(ij))]), labels, rcond=None)[0]
    assert reached.all() and np.allclose(np.column_stack([ij, np.ones(len(ij))]) @ S, labels)  # a lattice symmetry
    assert coherent_with(uv, ij, np.ones(len(ij), bool), 0).all()


def test_a_sheared_patch_is_cut_off():
    # The growth's failure near a fisheye corner: beyond column 12 a diagonal passed for the i axis.
    uv, ij = _lattice()
    wrong = ij[:, 0] > 12
    labels = ij + np.column_stack([np.zeros(len(ij), int), np.where(wrong, ij[:, 0] - 12, 0)])
    keep = coherent_with(uv, labels, np.ones(len(ij), bool), 0)
    assert not keep[wrong].any()
    assert keep[ij[:, 0] < 11].mean() > 0.95  # only the seam is lost on the good side


def test_a_patch_labelled_with_every_other_row_is_cut_off():
    # A squeezed view once labelled a patch's even rows as consecutive rows, skipping the odd ones.
    uv, ij = _lattice()
    patch = ij[:, 1] >= 10
    reached = ~patch | (ij[:, 1] % 2 == 0)
    labels = ij.copy()
    labels[patch, 1] = 10 + (ij[patch, 1] - 10) // 2
    keep = coherent_with(uv, labels, reached, 0)
    assert not keep[patch & (ij[:, 1] > 10)].any()
    assert keep[ij[:, 1] < 8].mean() > 0.95


def test_a_dot_far_from_its_label_is_dropped():
    uv, ij = _lattice()
    labels = ij.copy()
    labels[200] += (3, -2)
    keep = coherent_with(uv, labels, np.ones(len(ij), bool), 0)
    assert not keep[200] and keep.sum() >= len(ij) - 13


SMALL = {"3 + 2": [(0, 0), (1, 0), (2, 0), (0, 1), (1, 1)], "plus": [(1, 0), (0, 1), (1, 1), (2, 1), (1, 2)],
         "3 x 2": [(0, 0), (1, 0), (2, 0), (0, 1), (1, 1), (2, 1)]}


@pytest.mark.parametrize("shape", SMALL)
def test_a_lattice_of_five_or_six_dots_keeps_its_labels(shape):
    """The fewest targets PTV takes (5) are labelled when their lattice is coherent; a dot
    labelled a step off is not (and, every other dot having to fit, takes the rest with it)."""
    ij = np.array(SMALL[shape])
    H = np.array([[20.0, 3.0, 100.0], [-2.0, 18.0, 80.0], [0.012, 0.006, 1.0]])
    p = np.column_stack([ij, np.ones(len(ij))]) @ H.T
    uv = p[:, :2] / p[:, 2:]
    seed = int(np.argmin(np.linalg.norm(uv - uv.mean(axis=0), axis=1)))
    labels, reached = label_grid(uv, seed)
    assert reached.all()
    S = np.linalg.lstsq(np.column_stack([ij, np.ones(len(ij))]), labels, rcond=None)[0]
    assert np.allclose(np.column_stack([ij, np.ones(len(ij))]) @ S, labels)  # a lattice symmetry of the truth
    everyone = np.ones(len(ij), bool)
    assert coherent_with(uv, ij, everyone, seed).all()
    wrong = ij.copy()
    other = (seed + 1) % len(ij)
    wrong[other] += (1, 0)
    assert not coherent_with(uv, wrong, everyone, seed)[other]
