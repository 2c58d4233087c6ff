"""χ(s), β(s) and g_R on Γ (hexbem.boundary) against independent checks, and the Appendix's φ (Eqs. 47–101)."""

import cmath
import math
import types

import numpy as np
import pytest

from hexbem import boundary as bd
from hexbem import geometry as geo
from hexbem import greens as gr

import bruteforce as bf

ZETA = 0.2

# =================================================================================================
# The Appendix's φ expressions (Eqs. 47–101) as printed, and the triangle rule's far-field reaction.
#
# The Appendix's φ expressions (Eqs. 47–101) as printed, and the triangle rule's far-field reaction they describe.
#
# Notation (paper → here): K_ζ = 1 + 2ζs; κ_x = k_x = kx; E = exp(i√3 κ_z/2);
# D = D^(h); δ^p, δ^n, f_x^p, f_x^n, f_z^p, f_z^n as in Eqs. (47)–(48). A mode
# "+" is (A, B) = (1, D)·exp(−iκ_x m/2)·Eⁿ (waves towards +z, amplitudes A_1, A_3),
# a mode "−" is (1, −D)·exp(−iκ_x m/2)·E⁻ⁿ (amplitudes A_2).
# =================================================================================================

R3 = math.sqrt(3.0)


class Sym:
    """The Appendix's shorthand for given s, ζ, κ_x, κ_z and D."""

    def __init__(self, s, zeta, kx, kz, D):
        self.s2 = s * s
        self.K = 1 + 2 * zeta * s
        self.E = cmath.exp(1j * R3 * kz / 2)
        self.Ei = 1 / self.E
        self.D = D
        c, sn = cmath.cos(kx / 2), cmath.sin(kx / 2)
        self.dp = 1 + D * R3
        self.dn = 1 - D * R3
        self.fxp = 0.5 * (c + D * 1j * R3 * sn)
        self.fxn = 0.5 * (c - D * 1j * R3 * sn)
        self.fzp = 1.5 * (D * c + 1j / R3 * sn)
        self.fzn = 1.5 * (D * c - 1j / R3 * sn)
        self.ep, self.em = cmath.exp(1j * kx), cmath.exp(-1j * kx)
        self.hp, self.hm = cmath.exp(0.5j * kx), cmath.exp(-0.5j * kx)
        self.cos = cmath.cos(kx)


# Each entry: equation number -> function of Sym, exactly as printed.
PHI = {
    # 1. left surface particle
    49: lambda q: q.s2 / 3 + q.K / 6 * (1.5 - q.ep + q.dn / 4 - (q.dn / 4 * q.hp + q.fxn) * q.E),
    50: lambda q: q.s2 / 3 + q.K / 6 * (1.5 - q.ep + q.dp / 4 - (q.dp / 4 * q.hp + q.fxp) * q.Ei),
    51: lambda q: q.s2 / 3 * q.D + q.K / 6 * (1.5 * q.D - R3 / 4 * q.dn + (R3 / 4 * q.dn * q.hp - q.fzn) * q.E),
    52: lambda q: -q.s2 / 3 * q.D - q.K / 6 * (1.5 * q.D + R3 / 4 * q.dp - (R3 / 4 * q.dp * q.hp + q.fzp) * q.Ei),
    # 2. left slope, n_i != n_j
    53: lambda q: q.s2 / 2 + q.K / 6 * (3 - 2 * q.ep - q.dp / 4 * q.hp * q.Ei - (q.dn / 4 * q.hp + q.fxn) * q.E),
    54: lambda q: q.s2 / 2 + q.K / 6 * (3 - 2 * q.ep - q.dn / 4 * q.hp * q.E - (q.dp / 4 * q.hp + q.fxp) * q.Ei),
    55: lambda q: q.s2 / 2 * q.D + q.K / 6 * (3 * q.D - R3 / 4 * q.dp * q.hp * q.Ei + (R3 / 4 * q.dn * q.hp - q.fzn) * q.E),
    56: lambda q: q.s2 / 2 * q.D + q.K / 6 * (3 * q.D + R3 / 4 * q.dn * q.hm * q.Ei - (R3 / 4 * q.dp * q.hm + q.fzp) * q.E),
    # 2. left slope, n_i = n_j
    57: lambda q: q.s2 / 6 + q.K / 6 * (1 - q.ep + q.dp / 4 * (1 - q.hp * q.Ei)),
    58: lambda q: q.s2 / 6 + q.K / 6 * (1 - q.ep + q.dn / 4 * (1 - q.hp * q.E)),
    59: lambda q: q.s2 / 3 + q.K / 6 * (1.5 - q.ep + q.dn / 4 - (q.dn / 4 * q.hp + q.fxn) * q.E),
    60: lambda q: q.s2 / 6 * q.D + q.K / 6 * R3 / 4 * q.dp * (1 - q.hp * q.Ei),
    61: lambda q: -q.s2 / 6 * q.D + q.K / 6 * R3 / 4 * q.dn * (1 - q.hp * q.E),
    62: lambda q: q.s2 / 3 * q.D + q.K / 6 * (1.5 * q.D - R3 / 4 * q.dn + (R3 / 4 * q.dn * q.hp - q.fzn) * q.E),
    # 3. left corner, n_i != n_j (63: phi_1 = phi_2 = 0)
    64: lambda q: 2 * q.s2 / 3 + q.K / 6 * (4 - 2 * q.cos - q.ep + q.dp / 4 * (1 - q.hp * q.Ei) - 2 * q.fxn * q.E),
    65: lambda q: 2 * q.s2 / 3 * q.D + q.K / 6 * (3 * q.D + R3 / 4 * q.dp * (1 - q.hp * q.Ei) - 2 * q.fzn * q.E),
    # 3. left corner, n_i = n_j
    66: lambda q: q.s2 / 6 + q.K / 6 * (1 - q.ep + q.dp / 4 * (1 - q.hp * q.Ei)),
    67: lambda q: q.s2 / 6 + q.K / 6 * (1 - q.ep + q.dn / 4 * (1 - q.hp * q.E)),
    68: lambda q: q.s2 / 2 + q.K / 3 * (1.5 - q.cos - q.fxn * q.E),
    69: lambda q: q.s2 / 6 * q.D + q.K / 6 * R3 / 4 * q.dp * (1 - q.hp * q.Ei),
    70: lambda q: -q.s2 / 6 * q.D + q.K / 6 * R3 / 4 * q.dn * (1 - q.hp * q.E),
    71: lambda q: q.s2 / 2 * q.D + q.K / 3 * (1.5 * q.D - q.fzn * q.E),
    # 4. bottom (72: phi_1 = phi_2 = 0)
    73: lambda q: q.s2 / 2 + q.K / 3 * (1.5 - q.cos - q.fxn * q.E),
    74: lambda q: q.s2 / 2 * q.D + q.K / 3 * (1.5 * q.D - q.fzn * q.E),
    # 5. right corner, n_i != n_j (75: phi_1 = phi_2 = 0)
    76: lambda q: 2 * q.s2 / 3 + q.K / 6 * (4 - 2 * q.cos - q.em + q.dn / 4 * (1 - q.hm * q.Ei) - 2 * q.fxn * q.E),
    77: lambda q: 2 * q.s2 / 3 * q.D + q.K / 6 * (3 * q.D - R3 / 4 * q.dn * (1 - q.hm * q.Ei) - 2 * q.fzn * q.E),
    # 5. right corner, n_i = n_j
    78: lambda q: q.s2 / 6 + q.K / 6 * (1 - q.em + q.dn / 4 * (1 - q.hm * q.Ei)),
    79: lambda q: q.s2 / 6 + q.K / 6 * (1 - q.em + q.dp / 4 * (1 - q.hm * q.E)),
    80: lambda q: q.s2 / 2 + q.K / 3 * (1.5 - q.cos - q.fxn * q.E),
    81: lambda q: q.s2 / 6 * q.D - q.K / 6 * R3 / 4 * q.dn * (1 - q.hm * q.Ei),
    82: lambda q: -q.s2 / 6 * q.D - q.K / 6 * R3 / 4 * q.dp * (1 - q.hm * q.E),
    83: lambda q: q.s2 / 2 * q.D + q.K / 3 * (1.5 * q.D - q.fzn * q.E),
    # 6. right slope, n_i != n_j
    84: lambda q: q.s2 / 2 + q.K / 6 * (3 - 2 * q.em - q.dn / 4 * q.hm * q.Ei - (q.dp / 4 * q.hm + q.fxn) * q.E),
    85: lambda q: q.s2 / 2 + q.K / 6 * (3 - 2 * q.em - q.dp / 4 * q.hm * q.E - (q.dn / 4 * q.hm + q.fxn) * q.Ei),
    86: lambda q: q.s2 / 2 + q.K / 6 * (3 - 2 * q.em - q.dn / 4 * q.hm * q.Ei - (q.dp / 4 * q.hm + q.fxn) * q.E),
    87: lambda q: q.s2 / 2 * q.D + q.K / 6 * (3 * q.D + R3 / 4 * q.dp * q.hm * q.Ei - (R3 / 4 * q.dn * q.hm + q.fzn) * q.E),
    88: lambda q: -q.s2 / 2 * q.D - q.K / 6 * (3 * q.D - R3 / 4 * q.dp * q.hm * q.E + (R3 / 4 * q.dn * q.hm - q.fzn) * q.Ei),
    89: lambda q: q.s2 / 2 * q.D + q.K / 6 * (3 * q.D + R3 / 4 * q.dn * q.hm * q.Ei - (R3 / 4 * q.dp * q.hm + q.fzn) * q.E),
    # 6. right slope, n_i = n_j
    90: lambda q: q.s2 / 6 + q.K / 6 * (1 - q.em + q.dn / 4 * (1 - q.hm * q.Ei)),
    91: lambda q: q.s2 / 6 + q.K / 6 * (1 - q.em + q.dp / 4 * (1 - q.hm * q.E)),
    92: lambda q: q.s2 / 3 + q.K / 6 * (1.5 - q.em + q.dp / 4 - (q.dn / 4 * q.hm + q.fxn) * q.E),
    93: lambda q: q.s2 / 6 * q.D - q.K / 6 * R3 / 4 * q.dn * (1 - q.hm * q.Ei),
    94: lambda q: -q.s2 / 6 * q.D - q.K / 6 * R3 / 4 * q.dp * (1 - q.hm * q.E),
    95: lambda q: q.s2 / 3 * q.D + q.K / 6 * (1.5 * q.D + R3 / 4 * q.dp - (R3 / 4 * q.dn * q.hm + q.fzn) * q.E),
    # 7. right surface particle
    96: lambda q: q.s2 / 3 + q.K / 6 * (1.5 - q.em + q.dp / 4 - (q.dn / 4 * q.hm + q.fxn) * q.E),
    97: lambda q: q.s2 / 3 + q.K / 6 * (1.5 - q.em + q.dn / 4 - (q.dp / 4 * q.hm + q.fxn) * q.Ei),
    98: lambda q: q.s2 / 3 + q.K / 6 * (1.5 - q.em + q.dp / 4 - (q.dn / 4 * q.hm + q.fxn) * q.E),
    99: lambda q: q.s2 / 3 * q.D + q.K / 6 * (1.5 * q.D + R3 / 4 * q.dp - (R3 / 4 * q.dn * q.hm + q.fzn) * q.E),
    100: lambda q: -q.s2 / 3 * q.D - q.K / 6 * (1.5 * q.D - R3 / 4 * q.dn + (R3 / 4 * q.dn * q.hm - q.fzn) * q.Ei),
    101: lambda q: q.s2 / 3 * q.D + q.K / 6 * (1.5 * q.D + R3 / 4 * q.dp - (R3 / 4 * q.dp * q.hm + q.fzn) * q.E),
}
ZERO = {63, 72, 75}

# Which particle, which component, which amplitude each printed φ multiplies. "single": the far-field
# cell lies in one subsystem (n_i != n_j, or cells without a row above); "same": n_i = n_j, Eqs. (29)-(30).
# Entries: eq -> (configuration, component 0/1 for x/z, role) with role "+" (A_1 or A_3), "-" (A_2),
# or in "same" cases "1", "2", "3".
ROLES = {
    49: (1, 0, "+"), 50: (1, 0, "-"), 51: (1, 1, "+"), 52: (1, 1, "-"),
    53: (2, 0, "+"), 54: (2, 0, "-"), 55: (2, 1, "+"), 56: (2, 1, "-"),
    64: (3, 0, "+"), 65: (3, 1, "+"),
    73: (4, 0, "+"), 74: (4, 1, "+"),
    76: (5, 0, "+"), 77: (5, 1, "+"),
    84: (6, 0, "+"), 85: (6, 0, "-"), 86: (6, 0, "+"), 87: (6, 1, "+"), 88: (6, 1, "-"), 89: (6, 1, "+"),
    96: (7, 0, "+"), 97: (7, 0, "-"), 98: (7, 0, "+"), 99: (7, 1, "+"), 100: (7, 1, "-"), 101: (7, 1, "+"),
}
# n_i = n_j groups: configuration -> {component: (eq for phi_1, eq for phi_2, eq for phi_3)}
SAME_ROW = {
    2: {0: (57, 58, 59), 1: (60, 61, 62)},
    3: {0: (66, 67, 68), 1: (69, 70, 71)},
    5: {0: (78, 79, 80), 1: (81, 82, 83)},
    6: {0: (90, 91, 92), 1: (93, 94, 95)},
}


def config_particle(N: int, config: int) -> tuple[int, int]:
    """A Γ particle of the given cell configuration (Fig. 15) for the near field of dimension N ≥ 3."""
    return {1: (-2 * N, 0), 2: (-2 * N + 1, 1), 3: (-N, N), 4: (-N + 2, N), 5: (N, N), 6: (N + 1, N - 1),
            7: (2 * N, 0)}[config]


def far_reaction(N, particle, field, s, zeta):
    """Far-field reaction (R_x, R_z) at Γ particle by the triangle rule, for displacements field(m, n) -> (2,).

    The far-field triangles at the particle are the half-plane triangles touching it that are not
    near-field triangles; each gives mass 1/6 and half a bond (stiffness (1 + 2ζs)/6) per edge.
    """
    m, n = particle
    tris = [((m, n), (m + 2, n), (m + 1, n + 1)), ((m - 2, n), (m, n), (m - 1, n + 1)),
            ((m - 1, n - 1), (m + 1, n - 1), (m, n)), ((m, n), (m + 1, n - 1), (m + 2, n)),
            ((m - 2, n), (m - 1, n - 1), (m, n)), ((m - 1, n + 1), (m, n), (m + 1, n + 1))]
    R = np.zeros(2, dtype=complex)
    u0 = np.asarray(field(m, n))
    for tri in tris:
        if any(q[1] < 0 for q in tri):
            continue
        if geo.in_near_field(np.asarray(tri), N).all():
            continue
        R += s * s / 6 * u0
        for q in tri:
            if q == (m, n):
                continue
            d = np.array([(q[0] - m) / 2, (q[1] - n) * R3 / 2])
            d /= np.linalg.norm(d)
            R += (1 + 2 * zeta * s) / 6 * np.outer(d, d) @ (u0 - np.asarray(field(*q)))
    return R


def mode(kx, E, D, sign):
    """Plane-wave mode: sign +1 gives (1, D) e^{-i kx m/2} E^n, sign -1 gives (1, -D) e^{-i kx m/2} E^{-n}."""
    return lambda m, n: np.array([1.0, sign * D]) * cmath.exp(-0.5j * kx * m) * E ** (sign * n)


# Corrections of the printed expressions that disagree with the triangle rule (minimal edits; see FIXES).
CORRECTED = {
    56: lambda q: -q.s2 / 2 * q.D - q.K / 6 * (3 * q.D + R3 / 4 * q.dn * q.hp * q.E - (R3 / 4 * q.dp * q.hp + q.fzp) * q.Ei),
    85: lambda q: q.s2 / 2 + q.K / 6 * (3 - 2 * q.em - q.dp / 4 * q.hm * q.E - (q.dn / 4 * q.hm + q.fxp) * q.Ei),
    87: lambda q: q.s2 / 2 * q.D + q.K / 6 * (3 * q.D + R3 / 4 * q.dn * q.hm * q.Ei - (R3 / 4 * q.dp * q.hm + q.fzn) * q.E),
    88: lambda q: -q.s2 / 2 * q.D - q.K / 6 * (3 * q.D - R3 / 4 * q.dp * q.hm * q.E + (R3 / 4 * q.dn * q.hm - q.fzp) * q.Ei),
    96: lambda q: q.s2 / 3 + q.K / 6 * (1.5 - q.em + q.dp / 4 - (q.dp / 4 * q.hm + q.fxn) * q.E),
    97: lambda q: q.s2 / 3 + q.K / 6 * (1.5 - q.em + q.dn / 4 - (q.dn / 4 * q.hm + q.fxp) * q.Ei),
    98: lambda q: q.s2 / 3 + q.K / 6 * (1.5 - q.em + q.dp / 4 - (q.dp / 4 * q.hm + q.fxn) * q.E),
    99: lambda q: q.s2 / 3 * q.D + q.K / 6 * (1.5 * q.D + R3 / 4 * q.dp - (R3 / 4 * q.dp * q.hm + q.fzn) * q.E),
    100: lambda q: -q.s2 / 3 * q.D - q.K / 6 * (1.5 * q.D - R3 / 4 * q.dn + (R3 / 4 * q.dn * q.hm - q.fzp) * q.Ei),
    92: lambda q: q.s2 / 3 + q.K / 6 * (1.5 - q.em + q.dp / 4 - (q.dp / 4 * q.hm + q.fxn) * q.E),
    95: lambda q: q.s2 / 3 * q.D + q.K / 6 * (1.5 * q.D + R3 / 4 * q.dp - (R3 / 4 * q.dp * q.hm + q.fzn) * q.E),
}
FIXES = {
    56: "sign of the whole expression, e^{-ik_x/2} -> e^{+ik_x/2} in both terms, and E^{-1} <-> E "
        "(printed form is the right-slope pattern; the correct one is Eq. 55 with D -> -D, E -> 1/E, negated)",
    85: "f_x^n -> f_x^p in the E^{-1} term",
    87: "delta^p <-> delta^n (phi_z;1 must equal phi_z;3 of Eq. 89)",
    88: "f_z^n -> f_z^p in the E^{-1} term",
    96: "delta^n -> delta^p in the E term",
    97: "delta^p -> delta^n and f_x^n -> f_x^p in the E^{-1} term",
    98: "delta^n -> delta^p in the E term (as Eq. 96)",
    99: "delta^n -> delta^p in the E term (phi_z;1 must equal phi_z;3 of Eq. 101)",
    100: "f_z^n -> f_z^p in the E^{-1} term",
    92: "delta^n -> delta^p in the E term (mirror image of Eq. 59; as Eq. 96)",
    95: "delta^n -> delta^p in the E term (mirror image of Eq. 62; as Eq. 101)",
}


def same_row_check(N, config, phis, s, zeta, kx, waves, rng):
    """Eqs. (29)-(30) for a Γ particle on the loaded row: triangle rule minus the paper's combination.

    ``waves`` = [(kz, D), (kz, D)] for h = 1, 2; random amplitudes A_1, A_2 and A_3 from the
    continuity conditions (32)-(33) on the particle's row. ``phis[comp] = (f1, f2, f3)`` are
    functions of :class:`Sym`. Returns (R_triangle_rule, R_paper), both (2,).
    """
    m, n = config_particle(N, config)
    qs = [Sym(s, zeta, kx, kz, D) for kz, D in waves]
    A1 = rng.standard_normal(2) + 1j * rng.standard_normal(2)
    A2 = rng.standard_normal(2) + 1j * rng.standard_normal(2)
    # continuity at row n: sum_h A3 E^n (1, D) = sum_h [A1 E^n (1, D) + A2 E^-n (1, -D)]
    rhs = sum(A1[h] * qs[h].E ** n * np.array([1, qs[h].D]) + A2[h] * qs[h].E ** (-n) * np.array([1, -qs[h].D])
              for h in range(2))
    Mat = np.array([[qs[h].E ** n for h in range(2)], [qs[h].D * qs[h].E ** n for h in range(2)]])
    A3 = np.linalg.solve(Mat, rhs)

    def field(mm, nn):
        ph = cmath.exp(-0.5j * kx * mm)
        if nn <= n:
            u = sum(A1[h] * qs[h].E ** nn * np.array([1, qs[h].D]) + A2[h] * qs[h].E ** (-nn) * np.array([1, -qs[h].D])
                    for h in range(2))
        else:
            u = sum(A3[h] * qs[h].E ** nn * np.array([1, qs[h].D]) for h in range(2))
        return u * ph

    R_rule = far_reaction(N, (m, n), field, s, zeta)
    ph = cmath.exp(-0.5j * kx * m)
    R_paper = np.array([sum((phis[c][0](qs[h]) * A1[h] + phis[c][2](qs[h]) * A3[h]) * qs[h].E ** n
                            + phis[c][1](qs[h]) * A2[h] * qs[h].E ** (-n) for h in range(2)) * ph
                        for c in range(2)])
    return R_rule, R_paper


ap = types.SimpleNamespace(PHI=PHI, ROLES=ROLES, SAME_ROW=SAME_ROW, CORRECTED=CORRECTED, FIXES=FIXES,
                           Sym=Sym, mode=mode, far_reaction=far_reaction, config_particle=config_particle,
                           same_row_check=same_row_check)


def _gdofs(rows):
    rows = np.asarray(rows)
    return np.ravel(np.stack([2 * rows, 2 * rows + 1], axis=1))


# --- against the brute-force far field -----------------------------------------------------------

@pytest.mark.parametrize("N, L", [(2, 26), (4, 28), (8, 32)])
@pytest.mark.parametrize("s", [0.6, 0.5 + 1.0j, 0.3 + 2.5j])
def test_stiffness_matches_bruteforce(N, L, s):
    # Brute force: Schur complement of the far-field triangles of a fixed-edge patch onto Γ; its
    # self-convergence (L vs L + 6) is checked first. Observed agreement ~1e-15; tolerance 1e-10 is the
    # brief's contract (quadrature tol 1e-12 amplified by at most cond(g_u)).
    ref, selfconv = bf.converged(lambda L_: bf.far_field_stiffness(s, ZETA, N, L_), L)
    assert selfconv < 1e-11
    chi = bd.stiffness(s, N, zeta=ZETA, tol=1e-12)
    assert np.abs(chi - ref).max() <= 1e-10 * np.abs(ref).max()


def test_stiffness_matches_bruteforce_small_re_s():
    # Re s = 0.25 needs a bigger patch (echo ~exp(-0.25 * 2 * 40 * 0.87 / 0.61) ~ 1e-12).
    s, N = 0.25 + 0.4j, 2
    ref, selfconv = bf.converged(lambda L_: bf.far_field_stiffness(s, ZETA, N, L_), 46)
    assert selfconv < 1e-11
    chi = bd.stiffness(s, N, zeta=ZETA)
    assert np.abs(chi - ref).max() <= 1e-10 * np.abs(ref).max()


# --- identities of the triangle rule -------------------------------------------------------------

def test_reaction_greens_equals_far_field_rows():
    # g_R = I - Z_N[Γ, near] g_u (the code's route) equals (Z_F u)_Γ with the far-field triangles
    # touching Γ and g_u at far-field particles (rows <= N + 1) from hexbem.greens: the two halves of
    # the half-plane add up. Tolerance: both sides carry the quadrature tol = 1e-12.
    N, s = 3, 0.4 + 0.7j
    mn, K, M, rows = bd.far_field_matrices(N)
    Z = ((1 + 2 * ZETA * s) * K + s * s * M).toarray()
    gam = geo.interface(N)
    gR = np.zeros((2 * len(gam), 2 * len(gam)), dtype=complex)
    pts = [tuple(p) for p in mn.tolist()]
    for j, src in enumerate(gam):
        g = gr.displacement(s, src, pts, zeta=ZETA)                  # (P, 2, 2)
        gR[:, 2 * j:2 * j + 2] = Z[_gdofs(rows)] @ g.reshape(-1, 2)
    ref = bd.reaction_greens(s, N, zeta=ZETA)
    assert np.abs(gR - ref).max() < 1e-11 * np.abs(ref).max()


def test_stiffness_is_inverse_greens_minus_near_schur():
    # χ = g_R g_u^-1 equals g_u^-1 - S_N, S_N the near field's Schur complement onto Γ (the half-plane's
    # Schur complement onto Γ is g_u^-1 = S_N + χ). Exact identity; tolerance = rounding * cond.
    from hexbem.assembly import lattice_matrices
    from hexbem.lattice import build_lattice
    N, s = 4, 0.7 + 0.3j
    lat = build_lattice(N)
    Mm, Cm, Km = (a.toarray() for a in lattice_matrices(lat, ZETA))
    Z = s * s * Mm + s * Cm + Km
    g = _gdofs(lat.gamma)
    i = np.setdiff1d(np.arange(Z.shape[0]), g)
    S_N = Z[np.ix_(g, g)] - Z[np.ix_(g, i)] @ np.linalg.solve(Z[np.ix_(i, i)], Z[np.ix_(i, g)])
    chi = bd.stiffness(s, N, zeta=ZETA)
    gu = bd.interface_greens(s, N, zeta=ZETA)
    assert np.abs(chi - (np.linalg.inv(gu) - S_N)).max() < 1e-11 * np.abs(chi).max()


def test_symmetry_raw():
    # χ and β are complex symmetric; nothing symmetrises them, so the raw asymmetry must be rounding.
    for N in (2, 8):
        for s in (0.05 + 0.0j, 0.3 + 1.7j):
            sol = bd.interface_solution(gr.frequency_squared(s, ZETA), N, 1e-12)
            for A in (sol.chi, sol.beta, sol.g_u):
                assert np.abs(A - A.T).max() < 1e-13 * np.abs(A).max()
            # Eq. 7's transpose is immaterial: χ = g_R g_u^-1 symmetric <=> g_u^T g_R symmetric
            P = sol.g_u.T @ sol.g_R
            assert np.abs(P - P.T).max() < 1e-13 * np.abs(P).max()


def test_compliance_is_inverse_of_stiffness_and_vectorised():
    s = np.array([0.4 + 0.2j, 1.0 - 2.0j])
    chi = bd.stiffness(s, 2, zeta=ZETA)
    beta = bd.compliance(s, 2, zeta=ZETA)
    assert beta.shape == (2, 14, 14)
    for k in range(2):
        assert np.abs(chi[k] @ beta[k] - np.eye(14)).max() < 1e-12


# --- limits and structure ------------------------------------------------------------------------

def test_far_field_masses():
    mf = bd.far_field_masses(4)
    expect = [1 / 3] + [1 / 2] * 3 + [2 / 3] + [1 / 2] * 3 + [2 / 3] + [1 / 2] * 3 + [1 / 3]
    assert np.allclose(mf, expect, rtol=0, atol=1e-15)


@pytest.mark.parametrize("zeta", [0.2, 0.0])
def test_high_s_mass_limit(zeta):
    # s²β(s) = M_F^-1 - ((1 + 2ζs)/s²) M_F^-1 K_F,ΓΓ M_F^-1 + O(|w|^-2) (Neumann series of the far
    # field's resolvent; K_F,ΓΓ its Γ block), so s²β - M_F^-1 is O(1/s) for ζ > 0 and O(1/s²) for ζ = 0.
    # The second-order term is checked by the remaining O(1/s²) (ζ > 0) resp. O(1/s⁴) misfit.
    N = 2
    mn, K, M, rows = bd.far_field_matrices(N)
    Kgg = K.toarray()[np.ix_(_gdofs(rows), _gdofs(rows))]
    Minv = np.repeat(1 / bd.far_field_masses(N), 2)
    C = Minv[:, None] * Kgg * Minv[None, :]
    errs = []
    for s in (40.0, 80.0):
        b = bd.compliance(s, N, zeta=zeta)
        first = np.abs(s * s * b - np.diag(Minv)).max()
        second = np.abs(s * s * b - np.diag(Minv) + (1 + 2 * zeta * s) / s**2 * C).max()
        errs.append((first, second))
    (f1, s1), (f2, s2) = errs
    if zeta > 0:
        assert 1.8 < f1 / f2 < 2.2 and 3.6 < s1 / s2 < 4.4       # O(1/s) and O(1/s²)
    else:
        assert 3.6 < f1 / f2 < 4.4 and 14.0 < s1 / s2 < 18.0     # O(1/s²) and O(1/s⁴)


def test_correspondence_principle():
    # β(s) (1 + 2ζs) = β0(w) = β(s', ζ = 0) with s'² = -w; χ likewise. Two quadratures: 2 tol.
    for s in (0.3 + 0.8j, 0.9 - 0.2j):
        w = gr.frequency_squared(s, ZETA)
        b = bd.compliance(s, 4, zeta=ZETA) * (1 + 2 * ZETA * s)
        assert np.abs(b - bd.compliance0(w, 4)).max() < 1e-12 * np.abs(b).max()
        b0 = bd.compliance(cmath.sqrt(-w), 4, zeta=0.0)
        assert np.abs(b - b0).max() < 2e-12 * np.abs(b).max()
        c = bd.stiffness(s, 4, zeta=ZETA) / (1 + 2 * ZETA * s)
        assert np.abs(c - bd.stiffness0(w, 4)).max() < 1e-12 * np.abs(c).max()


def test_stieltjes_on_negative_w():
    # For real w < 0, K - wM is positive definite, so β0(w), its resolvent's Γ block, is real, symmetric
    # and positive definite, and decreasing in |w| (a Stieltjes function).
    b1 = bd.compliance0(-0.5, 3)
    b2 = bd.compliance0(-1.0, 3)
    assert np.abs(b1.imag).max() < 1e-15 and np.linalg.eigvalsh(b1.real).min() > 0
    assert np.linalg.eigvalsh((b1 - b2).real).min() > 0


def test_interface_poles_above_the_band():
    # The far field with its cavity has Γ-localised eigenvalues just above the band: for N = 4 one of
    # χ0's eigenvalues changes sign between w = 2.0215 and 2.0218 (root at 2.02173, found by bisection).
    e1 = np.linalg.eigvalsh(bd.stiffness0(2.0215, 4).real)
    e2 = np.linalg.eigvalsh(bd.stiffness0(2.0218, 4).real)
    assert (e1 < 0).sum() != (e2 < 0).sum()
    with pytest.raises(ValueError, match="2.05"):
        bd.compliance0(2.03, 4)


# --- the Appendix's φ expressions (Eqs. 47–101) ---------------------------------------------------

_S, _KX, _KZ, _D = 0.7 + 0.4j, 0.9 + 0.1j, 0.6 - 0.3j, 0.35 + 0.2j   # arbitrary complex values: φ is
# linear in the mode (A, B = DA), so the identity must hold for any κ_x, κ_z, D, s.
_AGREE = sorted(set(ap.ROLES) - set(ap.CORRECTED))


def _mode_reaction(eq, N=5):
    cfg, comp, role = ap.ROLES[eq]
    q = ap.Sym(_S, ZETA, _KX, _KZ, _D)
    field = ap.mode(_KX, q.E, _D, 1 if role == "+" else -1)
    p = ap.config_particle(N, cfg)
    return (ap.far_reaction(N, p, field, _S, ZETA) / field(*p)[0])[comp], q


@pytest.mark.parametrize("eq", _AGREE)
def test_appendix_phi_agrees_with_triangle_rule(eq):
    # Printed φ (K_ζ = 1 + 2ζs, k_x = κ_x) = far-field reaction of the triangle rule for one plane-wave
    # mode; rounding-level tolerance.
    R, q = _mode_reaction(eq)
    assert abs(R - ap.PHI[eq](q)) < 1e-13


@pytest.mark.parametrize("eq", sorted(e for e in ap.CORRECTED if e in ap.ROLES))
def test_appendix_phi_errata(eq):
    # These printed equations disagree with the triangle rule by O(1); the minimal corrections in
    # CORRECTED / FIXES above agree to rounding.
    R, q = _mode_reaction(eq)
    assert abs(R - ap.PHI[eq](q)) > 1e-3, ap.FIXES[eq]
    assert abs(R - ap.CORRECTED[eq](q)) < 1e-13


@pytest.mark.parametrize("cfg", sorted(ap.SAME_ROW))
def test_appendix_phi_same_row(cfg):
    # n_i = n_j (Eqs. 29–30 with 57–62, 66–71, 78–83, 90–95): the combination with A_3 from continuity
    # (32)–(33) equals the triangle rule for the two-subsystem field. Right slope (90–95) needs the
    # corrections of Eqs. 92 and 95.
    rng = np.random.default_rng(cfg)
    waves = [(0.6 - 0.3j, 0.35 + 0.2j), (1.1 + 0.4j, -0.7 + 0.1j)]
    printed = {c: tuple(ap.PHI[e] for e in ap.SAME_ROW[cfg][c]) for c in range(2)}
    fixed = {c: tuple(ap.CORRECTED.get(e, ap.PHI[e]) for e in ap.SAME_ROW[cfg][c]) for c in range(2)}
    R_rule, R_fixed = ap.same_row_check(5, cfg, fixed, _S, ZETA, _KX, waves, rng)
    assert np.abs(R_rule - R_fixed).max() < 1e-13 * max(1.0, np.abs(R_rule).max())
    needs_fix = any(e in ap.CORRECTED for c in range(2) for e in ap.SAME_ROW[cfg][c])
    R_rule, R_printed = ap.same_row_check(5, cfg, printed, _S, ZETA, _KX, waves, np.random.default_rng(cfg))
    assert (np.abs(R_rule - R_printed).max() > 1e-3) == needs_fix


def test_appendix_zero_entries_and_interface_masses():
    # Eqs. 63, 72, 75: at the corner (n_i != n_j) and bottom cells, φ_1 = φ_2 = 0: the far-field cell of
    # the Γ particle lies wholly on the far side of every load on another row of Γ, so only the waves
    # below the load (A_3) reach it. And the s² coefficients of φ are the far-field masses M_F (1/3, 1/2,
    # 2/3). Checked on the package's far-field rows (far_field_matrices, the triangle rule's K_F and M_F
    # of the triangles touching Γ) and far_field_masses, against the Appendix's φ.
    N = 5
    mn, K, M, rows = bd.far_field_matrices(N)
    K, M = K.tocsr(), M.tocsr()
    gamma = geo.interface(N)
    first_x = {1: 49, 2: 53, 3: 64, 4: 73, 5: 76, 6: 84, 7: 96}       # φ_x of the "+" mode, n_i != n_j
    single = set()
    for cfg, mf in ((1, 1 / 3), (2, 1 / 2), (3, 2 / 3), (4, 1 / 2), (5, 2 / 3), (6, 1 / 2), (7, 1 / 3)):
        p = ap.config_particle(N, cfg)
        idx = gamma.index(p)
        i = rows[idx]
        assert tuple(mn[i]) == p
        # The masses: far_field_masses, the assembled M_F row, and the s² coefficient of the printed φ
        # (ζ = 0 makes φ = M s² + b: the coefficient is (φ(2) − φ(1)) / 3).
        eq = first_x[cfg]
        phi = ap.CORRECTED.get(eq, ap.PHI[eq])
        c2 = (phi(ap.Sym(2.0, 0.0, _KX, _KZ, _D)) - phi(ap.Sym(1.0, 0.0, _KX, _KZ, _D))) / 3
        assert abs(c2 - mf) < 1e-14, eq
        assert abs(bd.far_field_masses(N)[idx] - mf) < 1e-15
        for comp in (0, 1):
            assert abs(M[2 * i + comp].sum() - mf) < 1e-15
        # The particles the far-field rows of p couple to: its cell, rows n − 1 .. n + 1.
        cols = np.union1d(K[2 * i:2 * i + 2].nonzero()[1], M[2 * i:2 * i + 2].nonzero()[1])
        cell_rows = set(mn[np.unique(cols // 2), 1].tolist())
        assert cell_rows <= {p[1] - 1, p[1], p[1] + 1} and p[1] + 1 in cell_rows
        load_rows = {n for _, n in gamma if n != p[1]}
        if min(cell_rows) >= max(load_rows):
            single.add(cfg)
            # The cell is reached by the waves below the load only: the package's rows applied to one such
            # mode give the printed φ_3 (there is no φ_1, φ_2 to add).
            q = ap.Sym(_S, ZETA, _KX, _KZ, _D)
            field = ap.mode(_KX, q.E, _D, 1)
            u = np.concatenate([field(int(a), int(b)) for a, b in mn])
            R = (((1 + 2 * ZETA * _S) * K + _S**2 * M)[2 * i:2 * i + 2] @ u) / field(*p)[0]
            eq_z = {3: 65, 4: 74, 5: 77}[cfg]
            assert abs(R[0] - ap.PHI[eq](q)) < 1e-13 and abs(R[1] - ap.PHI[eq_z](q)) < 1e-13
    # Exactly the corners and the bottom are such cells, and exactly they have no A_2 ("−") entry in the
    # Appendix: the zero entries of Eqs. 63, 72 and 75.
    minus = {cfg for cfg, _, role in ap.ROLES.values() if role == "-"}
    assert single == {3, 4, 5} == set(range(1, 8)) - minus


# --- bad input -----------------------------------------------------------------------------------

@pytest.mark.parametrize("call, match", [
    (lambda: bd.compliance(1.0, 0), "N must be an integer >= 1"),
    (lambda: bd.stiffness(1.0, 2.5), "N must be an integer >= 1"),
    (lambda: bd.compliance(1.0, 2, zeta=-1.0), "zeta"),
    (lambda: bd.compliance(0.0, 2), "spectral arc"),
    (lambda: bd.compliance(gr.spectral_arc(ZETA, 3)[1], 2), "spectral arc"),
    (lambda: bd.compliance0(1.0, 2), "interval"),
    (lambda: bd.interface_solution(-1.0, 2, target="nope"), "target"),
    (lambda: bd.compliance(1.0, 2, tol=0.0), "tol"),
])
def test_bad_input(call, match):
    with pytest.raises(ValueError, match=match):
        call()


@pytest.mark.parametrize("s", [0.02 + 0.05j, 0.05, 0.003 + 0.2j])
def test_error_estimate_is_honest_near_the_origin(s):
    # No brute force reaches Re s this small; instead the reported error of a tol = 1e-8 solution must
    # bound its actual error against a tol = 1e-13 solution (whose own error is below 1e-13).
    w = gr.frequency_squared(s, ZETA)
    lo = bd.interface_solution(w, 4, 1e-8)
    hi = bd.interface_solution(w, 4, 1e-13)
    actual = np.abs(lo.beta - hi.beta).max() / np.abs(hi.beta).max()
    assert lo.error <= 1e-8 and actual <= max(lo.error, 1e-13)
    assert hi.points >= lo.points
