"""Admissible functions of Eq. (12) and their integrals, against analytic results."""
import numpy as np
import pytest

from fsr.modal import MODE_TABLE, ArmIntegrals, mode_shapes

L, M, EI = 10.0, 10.0, 1.0e4
CLAMPED_FREE = [0, 2, 4]      # k = 1, 3, 5
CLAMPED_CLAMPED = [1, 3]      # k = 2, 4


def test_every_function_is_clamped_at_the_root():
    assert np.allclose(mode_shapes(0.0, L), 0.0, atol=1e-14)
    assert np.allclose(mode_shapes(0.0, L, 1), 0.0, atol=1e-14)


def test_clamped_free_functions_have_no_moment_at_the_tip():
    curvature_tip = mode_shapes(L, L, 2)[CLAMPED_FREE]
    scale = (MODE_TABLE[CLAMPED_FREE, 0] / L) ** 2
    assert np.all(np.abs(curvature_tip / scale) < 1e-8)


def test_clamped_clamped_functions_vanish_with_their_slope_at_the_tip():
    assert np.all(np.abs(mode_shapes(L, L)[CLAMPED_CLAMPED]) < 1e-8)
    assert np.all(np.abs(mode_shapes(L, L, 1)[CLAMPED_CLAMPED] * L) < 1e-7)


def test_derivatives_agree_with_finite_differences():
    x = np.linspace(0.5, 9.5, 7)
    step = 1e-5
    slope = (mode_shapes(x + step, L) - mode_shapes(x - step, L)) / (2 * step)
    curvature = (mode_shapes(x + step, L, 1) - mode_shapes(x - step, L, 1)) / (2 * step)
    assert np.allclose(mode_shapes(x, L, 1), slope, rtol=1e-7, atol=1e-8)
    assert np.allclose(mode_shapes(x, L, 2), curvature, rtol=1e-7, atol=1e-8)


@pytest.mark.parametrize("family", [CLAMPED_FREE, CLAMPED_CLAMPED])
def test_eigenfunctions_of_one_family_are_orthogonal_with_norm_L(family):
    arm = ArmIntegrals.of(M, L, EI)
    rho = M / L
    block = arm.Lam[np.ix_(family, family)] / rho
    assert np.allclose(block, L * np.eye(len(family)), atol=1e-9 * L)
    lam = MODE_TABLE[family, 0]
    stiffness = arm.Kbar[np.ix_(family, family)]
    assert np.allclose(stiffness, np.diag(EI * lam ** 4 / L ** 3), rtol=1e-9, atol=1e-6)


def test_integrals_have_converged_in_the_quadrature():
    coarse, fine = ArmIntegrals.of(M, L, EI, points=48), ArmIntegrals.of(M, L, EI, points=96)
    for name in ("Phibar", "Phitilde", "Lam", "Kbar"):
        a, b = getattr(coarse, name), getattr(fine, name)
        assert np.allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max()), name
