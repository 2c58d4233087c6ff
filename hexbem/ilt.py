r"""Numerical inverse Laplace transforms for many times at once.

Two methods are provided. Each is split into a *plan* (which Laplace
parameters ``s`` to sample, decided from the times alone) and a *combine*
step (how to turn the samples ``F(s)`` into ``f(t)``). The split lets a
caller evaluate an expensive transform once per node, cache it and reuse
it. :func:`talbot` and :func:`dehoog` are thin wrappers that call ``F``
exactly once per time window.

Conventions
-----------
* ``F`` is a vectorised callable: for a 1-D complex array ``s`` it returns
  an array of shape ``s.shape + trailing``; ``trailing`` may be ``()`` or a
  matrix shape such as ``(74, 74)``.
* ``t`` is a 1-D array of positive times, in whatever unit ``s`` is the
  reciprocal of (in hexbem: the dimensionless time of hexbem.conventions §1).
* Results are :class:`InverseResult` objects. ``values`` has shape
  ``(len(t),) + trailing``; ``error`` has the **same shape as values**: an
  estimate of the absolute error of each entry. With ``real=True`` (the
  default) the original is assumed real, i.e. ``F(conj(s)) = conj(F(s))``,
  only the upper half of each contour is sampled and ``values`` is real.

Which method to use
-------------------
**de Hoog** (:func:`dehoog`; de Hoog, Knight & Stokes, SIAM J. Sci. Stat.
Comput. 3 (1982) 357) samples ``F`` on a Bromwich line
``s = gamma + i*pi*k/T``, ``k = 0..2M``, and accelerates the Fourier series
with the quotient-difference (QD) continued fraction and the published
remainder ``R_2M = -h(1 - sqrt(1 + d_2M z / h^2))``,
``h = (1 + (d_{2M-1} - d_2M) z)/2``. It needs ``F`` only for
``Re s >= gamma > 0``, so it is safe for singularities **anywhere in
Re s <= 0**: on the imaginary axis (``1/sqrt(s^2+1)``), damped oscillators,
or the lattice's β(s), whose singular arc touches the imaginary axis at
``s = 0``. This is the method to use for hexbem's kernels.

**Talbot / Weideman–Trefethen** (:func:`talbot`; Weideman & Trefethen,
Math. Comp. 76 (2007) 1341) integrates along the hyperbola
``s = shift + mu*(1 + sin(i*u - alpha))`` with the midpoint rule. It
converges much faster per node but needs the analytic continuation of ``F``
into ``Re s < 0``: every singularity must lie in the sector
``|arg(-(s - shift))| <= sector`` (``sector = 0``: negative real axis, the
default). If a singularity lies outside the sector the contour may pass on
the wrong side of it, and that error can be invisible to any estimate
built from the contour's own samples (see Limits). Use
:func:`sector_angle` to compute the half-angle for a known singular set.

Parameter choices (defaults)
----------------------------
Both methods split ``[min(t), max(t)]`` into geometric windows of ratio at
most ``window_ratio`` and plan all windows up front; ``plan.s`` is the union
of the nodes, ``plan.slices[j]`` the part that belongs to window ``j``.

de Hoog, per window ``[t_lo, t_hi]``:

* ``T = T_factor * t_hi`` with ``T_factor = 1.25``: ``t/T <= 0.8``, so the
  damping factor ``exp(gamma*t)`` that multiplies every rounding error stays
  at most ``exp(0.8*gamma_T) ≈ 3e4``, while the Padé acceleration still
  resolves ``t_lo = t_hi/8``.
* ``gamma = abscissa + gamma_T/T`` with ``gamma_T = 13``: the aliasing error
  ``exp(-2*gamma*T) f(t + 2T)`` is ``5e-12`` relative.
* ``M = 64`` (129 samples per window), ``window_ratio = 8``. Oscillatory
  originals need ``M`` to grow with ``T``: about
  ``M >= 1.3 * T * Omega / pi`` where ``Omega`` is the highest angular
  frequency still present in the window (J0 on ``t <= 200`` needs
  ``M ≈ 120``). ``M`` may be a callable ``M(T) -> int`` for that purpose.
* The QD table and the continued-fraction polynomials are computed in
  double-double arithmetic (about 32 digits). In plain double precision
  they lose about nine digits on a damped oscillator
  (``1/((s+0.1)^2+4)``: ``1e-4`` instead of ``1e-12`` at ``t = 0.8 T``),
  because the QD rhombus rules difference slowly varying quotients. The
  resulting numerator and denominator polynomials are well conditioned on
  ``|z| = 1`` and are evaluated in double precision by matrix products, so
  the cost per time is ``O(M)`` per entry with BLAS speed.
* ``algorithm="toeplitz"`` finds the same convergents from Padé systems:
  one batched pivoted LU of the (M-1)x(M-1) Toeplitz block per level gives
  [M-1/M-1] and, by bordering, [M-1/M]; the remainder's d_2M comes from
  the residual of the latter, so no [M/M] solve is needed (entries where
  bordering breaks down are redone with three separate LU solves). About
  ``M^3`` flops per entry and level in double, 20-50x faster than the QD
  table for matrices, equally accurate in the tests. Recommended for
  matrix-valued F (the kernels of :mod:`hexbem.kernel`).
* Windows may also be given explicitly (``edges``), and
  :func:`dehoog_adaptive` raises each window's M (reusing its nodes: T and
  gamma stay, so the nodes ``k <= 2M`` are a subset of the larger set)
  until the estimate meets a relative tolerance.

Talbot, per window ``[t0, Λ t0]``:

* ``window_ratio = 8``; the effective ratio ``Λ`` is the geometric ratio
  after splitting ``[min t, max t]`` evenly.
* ``alpha``, the step ``h``, the truncation ``a = n h`` and ``mu`` come from
  minimising the larger of the three Weideman–Trefethen error terms
  (upper strip ``exp(mu t1 (1-cos(sector)) - 2 pi d+/h)``, lower strip
  ``exp(mu t1 - 2 pi alpha/h)`` and truncation
  ``exp(mu t0 (1 - sin(alpha) cosh(a)))``, ``d+ = pi/2 - sector - alpha``)
  over the window. For one time and ``sector = 0`` this reproduces their
  ``alpha = 1.1721``, ``mu = 4.492 n/t``, ``h = 1.0818/n``.
* The predicted convergence is ``exp(-rate*n)`` with ``rate ≈ 2.32, 1.36,
  1.08, 0.90`` for ``Λ = 1, 4, 8, 16`` (``sector = 0``) and ``0.57`` for
  ``Λ = 8, sector = 0.6``. ``n`` (nodes per window for the result) is chosen
  so that the *check* contour alone reaches ``tol = 1e-10``; the result
  itself is then typically 100-1000 times better.
* ``shift`` multiplies every error by ``exp(shift*t)``; keep
  ``shift*t_max`` below about 10.

Error estimates
---------------
``error`` is an estimate of the absolute error, per entry, never a bound.

* de Hoog: ``exp(gamma t) max exp(-gamma t')|f_M - f_M'|(t')`` over the
  window's times ``t'``, with ``M' = M - max(2, M//8)`` from the *same*
  samples (the continued fraction's coefficients ``d_0..d_n`` depend on the
  first ``n+1`` samples only), plus the aliasing term
  ``exp(-2 gamma T) (1 + 2T/t_hi) max|f|`` over the window, plus a rounding
  term ``16 eps exp(gamma t)/T sum|F_k|``. The check approximants are
  evaluated at up to 128 evenly spread times of the window (the maximum of
  a smooth difference). If ``|F_k|`` rises to 1.5 times its running minimum
  with the highest rise at some ``k > 0.8 M`` (a resonance near
  ``i pi k/T`` that M cannot follow; the Padé approximants then agree with
  each other on a wrong, non-oscillating value, often near zero), and the
  peak is prominent (among the largest samples, or at least 1.5 times the
  level before the dip that precedes it, which a resonance on a larger
  low-frequency background is), the estimate is ``inf`` and
  ``params["unresolved_resonance"]`` says which windows: increase ``M``.
  Not flagged are resonances whose measured width says they have died out
  before the window starts (below ``NOISE_FLOOR`` of one sample's
  contribution), and entries that are rounding noise of a matrix
  computation (all samples below ``NOISE_FLOOR = 1e-13`` of the window's
  largest sample; their error is bounded by their whole Fourier sum).
* Talbot: ``max |f_n - f_n'|`` over the window's times, where ``f_n'`` uses
  a second, smaller contour (``n' ≈ 0.8 n`` nodes, different ``mu`` and
  ``h``) for the same window, plus ``8 eps sum_k |w_k exp(s_k t) F_k|`` for
  rounding. The maximum over the window is taken because the difference
  of two oscillating errors has zeros in t. It is pessimistic
  by roughly ``exp(rate*(n - n'))`` when everything converges.

Both estimates are large when the method visibly fails (too few terms,
a singularity close to a contour, a window too long for ``M``). Talbot's
cannot see a singularity that lies outside the sector and to the right of
*both* of its contours: both then converge to the same wrong value. That is
a property of contour methods, not of the estimate; choose ``sector`` and
``shift`` from the singular set, or use de Hoog.

Accuracy measured (see tests/test_ilt.py): "relative" means the maximum
absolute error over the test times divided by ``max|f|`` over those times,
which for oscillating originals such as J0 is the only meaningful scale.

Limits
------
* de Hoog loses accuracy for ``t`` much below ``t_hi/8`` of a window, and
  near ``2T``; the windows keep every ``t`` in ``[t_hi/8, t_hi]``.
* Entries whose samples are all exactly zero give zero with zero error; a
  breakdown of the QD algorithm (a zero divisor) gives ``nan`` values with
  ``inf`` error.
* Talbot's absolute error is relative to the size of ``F`` on the contour,
  so an original that decays like ``exp(-t)`` cannot be resolved
  pointwise-relatively at large ``t`` by either method.
* The resonance check is a heuristic. A resonance that lies beyond
  ``k = M`` (where all approximants agree on a wrong value) and does not
  stand out from its neighbourhood is invisible to it and to
  ``|f_M - f_M'|``: measured for a pole at -0.2 ± 2i at T = 250, M = 128
  under 1/(s + 0.05) (estimate 4 times below the error). Where the
  singular set is known, choose ``M >= 1.25 Omega T / pi`` for the highest
  frequency Omega it still has in the window, as :mod:`hexbem.kernel`
  does; then every resonance sits at ``k <= 0.8 M`` and is resolved.

Code
----
This module is the public interface. The methods live in :mod:`hexbem.talbot` and :mod:`hexbem.dehoog`
(with its series acceleration, :mod:`hexbem.dehoog_series`, in the double-double arithmetic of
:mod:`hexbem.doubledouble`), and their shared results, windows and input checks in :mod:`hexbem.ilt_plan`.
"""

from __future__ import annotations

from .dehoog import dehoog, dehoog_adaptive, dehoog_combine, dehoog_plan
from .ilt_plan import DeHoogPlan, DeHoogWindow, InverseResult, TalbotPlan, TalbotWindow
from .talbot import hyperbola_parameters, sector_angle, talbot, talbot_combine, talbot_plan

__all__ = [
    "InverseResult",
    "TalbotWindow",
    "TalbotPlan",
    "DeHoogWindow",
    "DeHoogPlan",
    "talbot_plan",
    "talbot_combine",
    "talbot",
    "dehoog_plan",
    "dehoog_combine",
    "dehoog",
    "dehoog_adaptive",
    "sector_angle",
    "hyperbola_parameters",
]
