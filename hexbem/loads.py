r"""Loads: force signals F(t) in time and in the Laplace domain (Section 4.3, Fig. 7a), and a case's loads.

All quantities are dimensionless (hexbem.conventions §1): time in 1/ω0, angular frequency in ω0, force in
M ω0² ℓ. A :class:`Load` is the force F(t)·d on one particle, d a unit (x, z) vector; a case may have
several, and the model's external force is their sum. The signals F(t), each a small frozen
dataclass that follows the :class:`Signal` protocol:

============ ======================================================================== ==================
shape        F(t) for t ≥ 0 (F = 0 for t < 0: the run starts at rest)                  F ≡ 0 after
============ ======================================================================== ==================
``sine``     A sin(Ω t) on [0, T], T = periods · 2π/Ω (the paper's single-sine pulse)   T
``ricker``   A (1 − 2a²) e^{−a²}, a = π f_p (t − t0), f_p = Ω_p / 2π                    never (≈ 2 t0)
``harmonic`` A r(t) sin(Ω t), r = sin²(π t / 2T_r) for t < T_r, 1 after                 never
``table``    samples (t_i, F_i) interpolated linearly, by a cubic spline or by PCHIP     the last sample
============ ======================================================================== ==================

Every signal gives ``value(t)``, ``rate(t)`` = dF/dt, ``laplace(s)`` = ∫_0^∞ F(t) e^{−st} dt (exact
and in closed form), ``kinks`` (the times where F is not smooth; the solver restarts IDA there),
``support_end`` (F ≡ 0 after it; inf if never) and ``duration`` (the end of the load: support_end,
or 2 t0 for the Ricker wavelet, after which |F| ≤ |F(0)| ≤ 1e-6 A).

How the transforms are computed:

- ``sine``, ``harmonic`` and ``table`` are *exponential-polynomial pieces*: on [a_k, a_k + h_k),
  F = q_k(t − a_k) e^{λ_k (t − a_k)} with q_k a polynomial of degree ≤ 3 (sines are two exponentials
  e^{±iΩt}; table segments have λ = 0). Each piece transforms to
  e^{−s a_k} Σ_p q_{k,p} h_k^{p+1} g_p((s − λ_k) h_k), g_p(x) = ∫_0^1 u^p e^{−xu} du, evaluated by its
  Taylor series for |x| ≤ 2 and by the upward recurrence g_p = (p g_{p−1} − e^{−x})/x beyond
  (:func:`_moments`). So there is no 0/0 at s = ±iΩ and no cancellation for small |s h|.
- ``ricker``: the one-sided transform of the wavelet truncated at t = 0 in terms of erfcx
  (:meth:`Ricker.laplace`).

>>> p = Pulse(amplitude=1.0, frequency=0.5, periods=1.0)
>>> round(float(p.duration), 4)
12.5664
>>> float(p.value(np.array([np.pi]))[0])
1.0
>>> F = complex(p.laplace(0.5j))    # s = iΩ: ∫_0^T sin(Ωt) e^{−iΩt} dt = −iT/2, no 0/0
>>> round(F.real, 12), round(F.imag, 12)
(0.0, -6.28318530718)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar, Protocol, runtime_checkable

import numpy as np

__all__ = ["SHAPES", "SHAPE_KEYS", "Signal", "Sine", "Pulse", "Ricker", "Harmonic", "Table", "Load",
           "check_samples", "read_table", "stop_times", "describe_loads"]

#: Load shapes hexbem knows.
SHAPES = ("sine", "ricker", "harmonic", "table")

#: The case-file keys of each shape (besides particle, direction and shape, which every load has).
SHAPE_KEYS = {
    "sine": ("amplitude", "frequency", "periods"),
    "ricker": ("amplitude", "frequency", "delay"),
    "harmonic": ("amplitude", "frequency", "ramp_periods"),
    "table": ("file", "units", "interpolation"),
}

#: Interpolations of a ``table`` load: the spline degree of :func:`scipy.interpolate.make_interp_spline`,
#: or PCHIP (:class:`scipy.interpolate.PchipInterpolator`).
INTERPOLATIONS = ("linear", "cubic", "pchip")

#: Smallest Ricker delay t0 in units of 1/f_p: at t0 = 1.3252/f_p the truncated part starts at
#: |F(0)| = 1e-6 A ((2d² − 1) e^{−d²} = 1e-6 at d = π f_p t0 = 4.1632). The default 1.5/f_p gives 1e-8 A.
RICKER_MIN_DELAY = 1.3251763074617886
RICKER_DEFAULT_DELAY = 1.5

#: A table must start, and (unless it covers the run) end, at |F| ≤ this fraction of max|F|.
TABLE_ZERO = 1e-12


@runtime_checkable
class Signal(Protocol):
    """What the model, the solver and the Laplace-domain solves need of a load's time function F(t).

    ``value``, ``rate`` and ``laplace`` are vectorised (arrays in, arrays out); F and dF/dt are zero for
    t < 0 and after ``support_end``.
    """

    shape: str

    @property
    def amplitude(self) -> float:
        """F̂, the load's nominal peak |F| (dimensionless force)."""

    @property
    def kinks(self) -> tuple[float, ...]:
        """Times > 0 where F or one of its first two derivatives jumps (the solver restarts there)."""

    @property
    def support_end(self) -> float:
        """F ≡ 0 for t > support_end (inf if the load never ends)."""

    @property
    def duration(self) -> float:
        """The end of the load for plots and summaries: |F| ≤ 1e-6 F̂ afterwards (inf if never)."""

    def value(self, t) -> np.ndarray:
        """F(t)."""

    def rate(self, t) -> np.ndarray:
        """dF/dt."""

    def laplace(self, s) -> np.ndarray:
        """F̃(s) = ∫_0^∞ F(t) e^{−st} dt."""

    #: What the load is called in summaries ("sine pulse", "Ricker wavelet", …).
    title: str

    def summary(self, medium) -> str:
        """Its parameters on one line, dimensionless and in the SI units of ``medium``."""


# --- exponential-polynomial pieces and their exact transform ---------------------------------------

#: g_p(x) by its Taylor series for |x| ≤ this; the upward recurrence beyond loses at most a factor
#: p/|x| ≤ 1.5 per step there.
_SERIES_RADIUS = 2.0
_SERIES_TERMS = 30          # 2^30/30! ≈ 4e-24


def _moments(x, p_max: int) -> np.ndarray:
    """g_p(x) = ∫_0^1 u^p e^{−xu} du for p = 0..p_max, shape ``x.shape + (p_max + 1,)`` (complex x).

    >>> g = _moments(np.array([1e-9, 3.0 + 4.0j]), 2)
    >>> np.allclose(g[0], [1 - 5e-10, 1 / 2 - 1e-9 / 3, 1 / 3 - 1e-9 / 4], rtol=1e-15)
    True
    >>> x = 3.0 + 4.0j; bool(abs(g[1, 0] - (1 - np.exp(-x)) / x) < 1e-16)
    True
    """
    x = np.asarray(x, dtype=complex)
    g = np.empty(x.shape + (p_max + 1,), dtype=complex)
    small = np.abs(x) <= _SERIES_RADIUS
    if small.any():
        xs = x[small][:, None]
        k = np.arange(_SERIES_TERMS)
        # (−x)^k / k! by running products; g_p = Σ_k (−x)^k / (k! (p + k + 1)).
        terms = np.cumprod(np.concatenate([np.ones_like(xs), np.broadcast_to(-xs, (xs.shape[0], _SERIES_TERMS - 1))
                                           / k[1:]], axis=1), axis=1)
        g[small] = np.stack([(terms / (p + k + 1)).sum(axis=1) for p in range(p_max + 1)], axis=-1)
    if (~small).any():
        xl = x[~small]
        e = np.exp(-xl)
        gp = -np.expm1(-xl) / xl
        cols = [gp]
        for p in range(1, p_max + 1):
            gp = (p * gp - e) / xl
            cols.append(gp)
        g[~small] = np.stack(cols, axis=-1)
    return g


@dataclass(frozen=True, eq=False)
class _Pieces:
    """F(t) = Σ_k Σ_p coef[k, p] (t − start_k)^p e^{rate_k (t − start_k)} on [start_k, start_k + width_k).

    ``width`` may be inf (a tail); the transform is then p!/(s − rate)^{p+1}, the analytic continuation
    where Re(s − rate) ≤ 0. Only the Laplace transform is computed from pieces: each shape evaluates F(t)
    itself, and the tests check the two against each other.
    """

    start: np.ndarray          # (K,)
    width: np.ndarray          # (K,)
    coef: np.ndarray           # (K, P + 1) complex, ascending powers of (t − start)
    rate: np.ndarray           # (K,) complex

    @classmethod
    def concat(cls, *parts: "_Pieces") -> "_Pieces":
        P = max(p.coef.shape[1] for p in parts)
        coef = np.concatenate([np.pad(p.coef, ((0, 0), (0, P - p.coef.shape[1]))) for p in parts])
        return cls(np.concatenate([p.start for p in parts]), np.concatenate([p.width for p in parts]), coef,
                   np.concatenate([p.rate for p in parts]))

    def laplace(self, s) -> np.ndarray:
        s = np.asarray(s, dtype=complex)
        flat = s.reshape(-1)
        out = np.empty(flat.shape, dtype=complex)
        K, P1 = self.coef.shape
        finite = np.isfinite(self.width)
        h = np.where(finite, self.width, 0.0)
        hp = h[:, None] ** np.arange(1, P1 + 1)                     # h^{p+1}
        fact = np.array([math.factorial(p) for p in range(P1)], dtype=float)
        chunk = max(1, 200_000 // max(K, 1))                        # bounds the (S, K, P) temporaries
        for lo in range(0, flat.size, chunk):
            sk = flat[lo:lo + chunk, None]
            z = sk - self.rate[None, :]                             # (S, K)
            g = _moments(z * h, P1 - 1)                             # (S, K, P + 1)
            seg = np.einsum("skp,kp->sk", g, self.coef * hp)
            if not finite.all():
                zt = z[:, ~finite, None] ** np.arange(1, P1 + 1)
                seg[:, ~finite] = np.einsum("skp,kp->sk", fact / zt, self.coef[~finite])
            out[lo:lo + chunk] = (np.exp(-sk * self.start[None, :]) * seg).sum(axis=1)
        return out.reshape(s.shape)


def _sinusoid(amplitude: float, omega: float, start: float, width: float, phase: float = 0.0) -> _Pieces:
    """amplitude · sin(ω (t − start) + phase) on [start, start + width) as two exponentials e^{±iωτ}."""
    c = amplitude * np.exp(1j * phase) / 2j
    return _Pieces(start=np.full(2, float(start)), width=np.full(2, float(width)),
                   coef=np.array([[c], [np.conj(c)]]), rate=np.array([1j * omega, -1j * omega]))


def _gate(t, lo: float, hi: float):
    """t as a float array and the mask lo ≤ t ≤ hi."""
    t = np.asarray(t, dtype=float)
    return t, (t >= lo) & (t <= hi)


def _si_time(medium, t: float) -> str:
    return "inf" if not np.isfinite(t) else f"{t:.4g} = {medium.to_si(t, 'time') * 1e3:.4g} ms"


def _si_force(medium, f: float) -> str:
    return f"{medium.to_si(f, 'force'):.4g} N = {f:.4g} (dimensionless)"


def _check_positive(**values):
    for name, v in values.items():
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a finite number > 0, got {v!r}")


# --- the shapes -------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Sine:
    """F(t) = A sin(Ω t) for 0 ≤ t ≤ T = periods · 2π/Ω, zero afterwards (the paper's single-sine pulse).

    ``periods`` may be fractional (0.5 gives a half-sine bump); F jumps at T unless 2·periods is an
    integer. F̃(s) = A [Ω − e^{−sT}(Ω cos ΩT + s sin ΩT)] / (s² + Ω²), entire in s.

    >>> Sine(1.0, 0.5).kinks == (Sine(1.0, 0.5).duration,)
    True
    """

    amplitude: float
    frequency: float = 0.5
    periods: float = 1.0
    shape: ClassVar[str] = "sine"
    title: ClassVar[str] = "sine pulse"

    def __post_init__(self):
        _check_positive(frequency=self.frequency, periods=self.periods)

    @property
    def duration(self) -> float:
        """Pulse length T = periods · 2π / Ω (dimensionless time)."""
        return self.periods * 2.0 * np.pi / self.frequency

    support_end = duration

    @property
    def kinks(self) -> tuple[float, ...]:
        return (self.duration,)

    def value(self, t):
        t, on = _gate(t, 0.0, self.duration)
        return np.where(on, self.amplitude * np.sin(self.frequency * t), 0.0)

    def rate(self, t):
        t, on = _gate(t, 0.0, self.duration)
        return np.where(on, self.amplitude * self.frequency * np.cos(self.frequency * t), 0.0)

    def laplace(self, s):
        return _sinusoid(self.amplitude, self.frequency, 0.0, self.duration).laplace(s)

    def summary(self, medium) -> str:
        return (f"F̂ = {_si_force(medium, self.amplitude)}, Ω_F = {self.frequency:g}, "
                f"{self.periods:g} period(s), duration {_si_time(medium, self.duration)}")


#: The paper's pulse (the ``sine`` shape); the name the rest of hexbem has always used.
Pulse = Sine


@dataclass(frozen=True)
class Ricker:
    r"""Ricker wavelet F(t) = A (1 − 2a²) e^{−a²}, a = π f_p (t − t0), for t ≥ 0; zero for t < 0.

    ``frequency`` is the *angular* peak frequency Ω_p (dimensionless, like the sine's Ω_F), so
    f_p = Ω_p / 2π and π f_p = Ω_p / 2. ``delay`` t0 defaults to 1.5/f_p = 3π/Ω_p, where
    |F(0)| = 1e-8 A; it must be at least 1.3252/f_p (|F(0)| ≤ 1e-6 A). The model uses F for t ≥ 0
    only: the wavelet is truncated at t = 0, a jump of |F(0)| ≤ 1e-6 A, and the transform is that of
    the truncated wavelet. The peak F(t0) = A; the side lobes are −2 e^{−3/2} A = −0.446 A at
    a = ±√(3/2). After 2 t0, |F| ≤ |F(0)| (the wavelet is symmetric about t0).

    With b = π f_p, c = s/(2b) and u0 = c − b t0 (complete the square in the exponent, then
    ∫_{u0}^∞ (1 − 2(u − c)²) e^{−u²} du = (2c − u0) e^{−u0²} − √π c² erfc(u0)):

        F̃(s) = (A/b) e^{−b² t0²} [2c − u0 − √π c² erfcx(u0)],

    erfcx(z) = e^{z²} erfc(z) (:func:`scipy.special.erfcx`, complex), which keeps every factor finite.
    For large |s| the bracket cancels to ~ b t0 · (b t0/c), a relative loss ~ |c|²/(b t0)² of a term that
    is itself e^{−b²t0²} small (the transform of the truncation step, F(0)/s).

    >>> r = Ricker(1.0, 0.5)
    >>> round(r.delay, 6), float(r.value(r.delay))
    (18.849556, 1.0)
    >>> bool(abs(r.value(0.0)) < 1e-8)
    True
    """

    amplitude: float
    frequency: float = 0.5
    delay: float | None = None
    shape: ClassVar[str] = "ricker"
    title: ClassVar[str] = "Ricker wavelet"

    def __post_init__(self):
        _check_positive(frequency=self.frequency)
        f_p = self.frequency / (2 * np.pi)
        if self.delay is None:
            object.__setattr__(self, "delay", RICKER_DEFAULT_DELAY / f_p)
        t_min = RICKER_MIN_DELAY / f_p
        if not (np.isfinite(self.delay) and self.delay >= t_min * (1 - 1e-12)):
            raise ValueError(f"delay = {self.delay!r} must be >= 1.3252/f_p = {t_min:.6g} (f_p = Ω_p/2π = "
                             f"{f_p:.6g}) so that the wavelet truncated at t = 0 starts at |F(0)| <= 1e-6 A")

    @property
    def _b(self) -> float:
        return 0.5 * self.frequency               # π f_p

    @property
    def kinks(self) -> tuple[float, ...]:
        return ()

    support_end = math.inf

    @property
    def duration(self) -> float:
        return 2.0 * self.delay

    def value(self, t):
        t = np.asarray(t, dtype=float)
        a2 = (self._b * (t - self.delay)) ** 2
        return np.where(t >= 0, self.amplitude * (1 - 2 * a2) * np.exp(-a2), 0.0)

    def rate(self, t):
        t = np.asarray(t, dtype=float)
        a = self._b * (t - self.delay)
        return np.where(t >= 0, 2 * self.amplitude * self._b * a * (2 * a * a - 3) * np.exp(-a * a), 0.0)

    def laplace(self, s):
        from scipy.special import erfcx

        s = np.asarray(s, dtype=complex)
        b, d = self._b, self._b * self.delay
        c = s / (2 * b)
        u0 = c - d
        return self.amplitude / b * np.exp(-d * d) * (2 * c - u0 - np.sqrt(np.pi) * c * c * erfcx(u0))

    def summary(self, medium) -> str:
        f_p = self.frequency / (2 * np.pi)
        return (f"F̂ = {_si_force(medium, self.amplitude)}, Ω_p = {self.frequency:g} "
                f"(f_p = {f_p:.4g} = {f_p / medium.scale('time'):.4g} Hz), delay t0 = {_si_time(medium, self.delay)}, "
                f"duration 2 t0 = {_si_time(medium, self.duration)}")


@dataclass(frozen=True)
class Harmonic:
    r"""F(t) = A r(t) sin(Ω t), t ≥ 0, with the ramp r = sin²(π t / 2T_r) for t < T_r and 1 after; it never ends.

    T_r = ramp_periods · 2π/Ω. r rises from 0 to 1 with r'(0) = r'(T_r) = 0, so F is C¹ (F(0) = F'(0) = 0);
    F'' jumps at T_r, which is the load's kink. ``ramp_periods = 0`` starts at full amplitude
    (F'(0) = AΩ).

    Transform: with a = π/T_r, A sin Ωt (1 − r) = A [½ sin Ωt + ¼ sin(Ω+a)t + ¼ sin(Ω−a)t] on [0, T_r],

        F̃(s) = A Ω/(s² + Ω²) − A ∫_0^{T_r} [½ sin Ωt + ¼ sin(Ω+a)t + ¼ sin(Ω−a)t] e^{−st} dt,

    each term two exponential pieces (the tail after T_r is one piece of infinite width).

    >>> h = Harmonic(1.0, 0.5, ramp_periods=1.0)
    >>> round(h.kinks[0], 4), float(h.value(h.kinks[0] + np.pi))   # full amplitude after the ramp
    (12.5664, 1.0)
    """

    amplitude: float
    frequency: float = 0.5
    ramp_periods: float = 2.0
    shape: ClassVar[str] = "harmonic"
    title: ClassVar[str] = "harmonic load"

    def __post_init__(self):
        _check_positive(frequency=self.frequency)
        if not (np.isfinite(self.ramp_periods) and self.ramp_periods >= 0):
            raise ValueError(f"ramp_periods must be a finite number >= 0, got {self.ramp_periods!r}")

    @property
    def ramp_time(self) -> float:
        """T_r = ramp_periods · 2π / Ω."""
        return self.ramp_periods * 2.0 * np.pi / self.frequency

    @property
    def kinks(self) -> tuple[float, ...]:
        return (self.ramp_time,) if self.ramp_time > 0 else ()

    support_end = math.inf
    duration = math.inf

    def _ramp(self, t):
        """r(t) and r'(t) for t ≥ 0."""
        Tr = self.ramp_time
        if Tr == 0:
            return np.ones_like(t), np.zeros_like(t)
        x = np.clip(t, 0.0, Tr) * (np.pi / Tr)
        on = t < Tr
        return np.where(on, np.sin(0.5 * x) ** 2, 1.0), np.where(on, 0.5 * np.pi / Tr * np.sin(x), 0.0)

    def value(self, t):
        t = np.asarray(t, dtype=float)
        r, _ = self._ramp(t)
        return np.where(t >= 0, self.amplitude * r * np.sin(self.frequency * t), 0.0)

    def rate(self, t):
        t = np.asarray(t, dtype=float)
        r, dr = self._ramp(t)
        W = self.frequency
        return np.where(t >= 0, self.amplitude * (dr * np.sin(W * t) + r * W * np.cos(W * t)), 0.0)

    def laplace(self, s):
        A, W, Tr = self.amplitude, self.frequency, self.ramp_time
        parts = [_sinusoid(A, W, Tr, math.inf, phase=W * Tr)]            # A sin Ωt, t ≥ T_r
        if Tr > 0:
            a = np.pi / Tr                                               # A sin Ωt · r(t), t < T_r
            parts += [_sinusoid(A / 2, W, 0.0, Tr), _sinusoid(-A / 4, W + a, 0.0, Tr),
                      _sinusoid(-A / 4, W - a, 0.0, Tr)]
        return _Pieces.concat(*parts).laplace(s)

    def summary(self, medium) -> str:
        return (f"F̂ = {_si_force(medium, self.amplitude)}, Ω = {self.frequency:g}, ramp "
                f"{self.ramp_periods:g} period(s) = {_si_time(medium, self.ramp_time)}, to the end of the run")


@dataclass(frozen=True, eq=False)
class Table:
    r"""F(t) interpolated from samples (t_i, F_i), i = 0..n−1; F = 0 before t_0 and after t_{n−1}.

    ``interpolation``: ``"linear"`` (:func:`scipy.interpolate.make_interp_spline`, k = 1),
    ``"cubic"`` (k = 3, not-a-knot; C²) or ``"pchip"`` (:class:`scipy.interpolate.PchipInterpolator`,
    C¹, no overshoot). Times must increase strictly and start at t_0 ≥ 0 with F_0 = 0
    (|F_0| ≤ 1e-12 max|F|), so F is continuous at t_0. A table that ends at nonzero force jumps to zero
    at t_{n−1} (:meth:`check_run` refuses that inside the run).

    Transform: every interpolant is a piecewise polynomial (:class:`scipy.interpolate.PPoly`) of degree
    k ≤ 3, and each segment [t_i, t_{i+1}] transforms exactly, e^{−s t_i} Σ_p c_{i,p} h_i^{p+1} g_p(s h_i)
    (module docstring), with no cancellation at small |s h_i|.

    Kinks: t_0 (if > 0) and t_{n−1}, where F' jumps. The samples of a linear table are kinks too, but
    they are *not* given to the solver: IDA's error control passes a jump of F' with a few shortened
    steps, while a restart costs a fresh low-order start. Measured on a linear table of one sine period
    (Ω = 0.5, N = 2 in a fixed N = 4 lattice, to t = 16, rtol 1e-8), against a run at rtol 1e-11:
    with 1000 samples, stops at the ends only took 1947 steps and erred 1.1e-7, stops at every sample
    16987 steps (4× the wall time) and erred 1.5e-6; with 50 samples both took ~2000 steps and erred
    ~7e-8.

    >>> tab = Table(np.array([0.0, 1.0, 2.0]), np.array([0.0, 2.0, 0.0]))
    >>> tab.value([0.5, 1.5, 3.0]).tolist(), tab.rate([0.5, 1.5]).tolist()
    ([1.0, 1.0, 0.0], [2.0, -2.0])
    >>> complex(tab.laplace(1e-30)).real       # ∫ F dt
    2.0
    """

    time: np.ndarray
    force: np.ndarray
    interpolation: str = "linear"
    source: str = ""                      # the file, for summaries
    shape: ClassVar[str] = "table"
    title: ClassVar[str] = "table"
    _poly: object = field(init=False, repr=False)
    _slope: object = field(init=False, repr=False)

    def __post_init__(self):
        from scipy.interpolate import PchipInterpolator, PPoly, make_interp_spline

        t, f = check_samples(self.time, self.force, self.interpolation)
        if self.interpolation == "pchip":
            poly = PchipInterpolator(t, f, extrapolate=False)
        else:
            poly = PPoly.from_spline(make_interp_spline(t, f, k=1 if self.interpolation == "linear" else 3),
                                     extrapolate=False)
            # from_spline pads the knot vector: keep only the segments inside [t_0, t_{n−1}].
            inside = (poly.x[:-1] >= t[0]) & (poly.x[1:] <= t[-1]) & (np.diff(poly.x) > 0)
            poly = PPoly(poly.c[:, inside], np.append(poly.x[:-1][inside], t[-1]), extrapolate=False)
        object.__setattr__(self, "time", t)
        object.__setattr__(self, "force", f)
        object.__setattr__(self, "_poly", poly)
        object.__setattr__(self, "_slope", poly.derivative())

    @property
    def amplitude(self) -> float:
        """F̂ = max|F_i| (dimensionless force)."""
        return float(np.abs(self.force).max())

    @property
    def kinks(self) -> tuple[float, ...]:
        return tuple(float(x) for x in (self.time[0], self.time[-1]) if x > 0)

    @property
    def support_end(self) -> float:
        return float(self.time[-1])

    duration = support_end

    def _eval(self, poly, t):
        t = np.asarray(t, dtype=float)
        return np.nan_to_num(poly(t), nan=0.0)       # nan outside [t_0, t_{n−1}] (extrapolate=False)

    def value(self, t):
        return self._eval(self._poly, t)

    def rate(self, t):
        return self._eval(self._slope, t)

    def laplace(self, s):
        c, x = self._poly.c, self._poly.x
        return _Pieces(start=x[:-1], width=np.diff(x), coef=c[::-1].T.astype(complex),
                       rate=np.zeros(x.size - 1, dtype=complex)).laplace(s)

    def check_run(self, t_end: float) -> None:
        """Refuse a table that lies outside the run [0, t_end] or that jumps to zero inside it.

        The rule: the table must start before t_end, and it must end at zero force
        (|F| ≤ 1e-12 max|F|) unless its last time is at or after t_end (then the jump to F = 0 after the
        last sample is never reached by the run; a longer run, e.g. ``simulate(case, t_end=...)``, would
        see it and restart IDA there).

        >>> Table(np.array([0.0, 1.0]), np.array([0.0, 1.0])).check_run(0.5)
        >>> Table(np.array([0.0, 1.0]), np.array([0.0, 1.0])).check_run(2.0)
        Traceback (most recent call last):
        ValueError: the table ends at t = 1 (1/ω0) with F = 1 (not zero) before the run ends (time.end = 2); end it at zero force or cover the run
        """
        t0, t1, f1 = self.time[0], self.time[-1], self.force[-1]
        if t0 >= t_end:
            raise ValueError(f"the table starts at t = {t0:.6g} (1/ω0), at or after the end of the run "
                             f"(time.end = {t_end:g}): it lies outside the run")
        if abs(f1) > TABLE_ZERO * self.amplitude and t1 < t_end:
            raise ValueError(f"the table ends at t = {t1:.6g} (1/ω0) with F = {f1:.6g} (not zero) before the run "
                             f"ends (time.end = {t_end:g}); end it at zero force or cover the run")

    def summary(self, medium) -> str:
        name = f"'{self.source}', " if self.source else ""
        return (f"{name}{self.interpolation}, {self.time.size} samples, F̂ = max|F| = "
                f"{_si_force(medium, self.amplitude)}, t = {_si_time(medium, self.time[0])} to "
                f"{_si_time(medium, self.time[-1])}")


def check_samples(time, force, interpolation: str = "linear") -> tuple[np.ndarray, np.ndarray]:
    """(time, force) as float arrays if they make a load table (see :class:`Table`), else ValueError.

    The rules do not depend on the units, so a file's samples are checked before they are scaled and the
    messages quote the file's own numbers.

    >>> check_samples([0.0, 2.0, 1.0], [0.0, 1.0, 0.0])
    Traceback (most recent call last):
    ValueError: times must increase: sample 3 (t = 1) is not after sample 2 (t = 2)
    """
    t = np.array(time, dtype=float).reshape(-1)
    f = np.array(force, dtype=float).reshape(-1)
    if interpolation not in INTERPOLATIONS:
        raise ValueError(f"interpolation = {interpolation!r} is not one of {INTERPOLATIONS}")
    need = 4 if interpolation == "cubic" else 2
    if t.shape != f.shape or t.size < need:
        raise ValueError(f"needs at least {need} samples (time, force) for {interpolation} interpolation, "
                         f"got {min(t.size, f.size)}")
    bad = ~(np.isfinite(t) & np.isfinite(f))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"sample {i + 1} is not finite (t = {t[i]!r}, F = {f[i]!r})")
    steps = np.flatnonzero(np.diff(t) <= 0)
    if steps.size:
        i = int(steps[0])
        raise ValueError(f"times must increase: sample {i + 2} (t = {t[i + 1]:.6g}) is not after sample "
                         f"{i + 1} (t = {t[i]:.6g})")
    if t[0] < 0:
        raise ValueError(f"times must start at t >= 0 (the run starts from rest at t = 0), got t = {t[0]:.6g}")
    peak = float(np.abs(f).max())
    if peak == 0:
        raise ValueError("the force is zero at every sample")
    if abs(f[0]) > TABLE_ZERO * peak:
        raise ValueError(f"the table does not start at zero force: F = {f[0]:.6g} at its first time "
                         f"t = {t[0]:.6g} (|F| must be <= {TABLE_ZERO:g} max|F|, so that F is continuous there)")
    return t, f


# --- tables from files ------------------------------------------------------------------------------

NETCDF_SUFFIXES = (".nc", ".nc4", ".cdf", ".netcdf")


def read_table(path) -> tuple[np.ndarray, np.ndarray]:
    """(time, force) of a load table file, in the file's own units (not yet checked beyond its format).

    A netCDF file (suffix .nc, .nc4, .cdf, .netcdf) holds 1-D variables ``time`` and ``force`` of one
    length. Any other file is CSV: two comma-separated columns time, force; one header line is allowed,
    and blank lines and lines starting with ``#`` are skipped. Raises ValueError (one line) when the file
    is missing or is not such a table.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError("no such file" if not path.exists() else "is not a file")
    if path.suffix.lower() in NETCDF_SUFFIXES:
        return _read_netcdf(path)
    return _read_csv(path)


def _read_csv(path: Path):
    import csv

    with open(path, newline="") as fh:
        rows = [(k + 1, r) for k, r in enumerate(csv.reader(fh))
                if r and any(c.strip() for c in r) and not r[0].lstrip().startswith("#")]
    values = []
    for n, (line, row) in enumerate(rows):
        if len(row) != 2:
            raise ValueError(f"line {line} has {len(row)} column(s); a load table has two, time and force")
        try:
            values.append((float(row[0]), float(row[1])))
        except ValueError:
            if n == 0:
                continue               # the header
            raise ValueError(f"line {line} is not two numbers: {','.join(row)!r}") from None
    if not values:
        raise ValueError("holds no samples (two columns time, force)")
    data = np.array(values)
    return data[:, 0], data[:, 1]


def _read_netcdf(path: Path):
    import netCDF4

    try:
        ds = netCDF4.Dataset(path)
    except OSError as exc:
        raise ValueError(f"is not a readable netCDF file ({exc})") from None
    with ds:
        out = []
        for name in ("time", "force"):
            if name not in ds.variables:
                raise ValueError(f"has no variable '{name}' (a load table has variables time and force)")
            v = np.ma.filled(ds.variables[name][:].astype(float), np.nan)
            if v.ndim != 1:
                raise ValueError(f"variable '{name}' has {v.ndim} dimensions; it must be 1-D")
            out.append(np.asarray(v))
    if out[0].shape != out[1].shape:
        raise ValueError(f"variables time ({out[0].size}) and force ({out[1].size}) differ in length")
    return out[0], out[1]


# --- loads ------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Load:
    """A force ``signal(t) · direction`` on the particle ``particle`` = (m, n); ``direction`` is a unit (x, z)."""

    particle: tuple[int, int]
    direction: tuple[float, float]
    signal: Signal

    def laplace(self, s):
        """F̃(s) of the signal (the direction is not included)."""
        return self.signal.laplace(s)


def stop_times(loads) -> tuple[float, ...]:
    """The kinks of all ``loads``, sorted and without duplicates: where the solver restarts IDA.

    >>> stop_times([Load((0, 0), (0.0, 1.0), Sine(1.0, 0.5)), Load((2, 0), (1.0, 0.0), Sine(1.0, 0.5))])
    (12.566370614359172,)
    """
    return tuple(sorted({float(k) for load in loads for k in load.signal.kinks}))


def describe_loads(case) -> list[str]:
    """Lines for ``hexbem info``: one per load, a 16-character label (``load``, or ``load 1``, ``load 2``, …)
    then where it acts and :meth:`Signal.summary` (SI and dimensionless; times also in ms).

    >>> from hexbem.case import from_dict
    >>> print(describe_loads(from_dict({"lattice": {"N": 4}}))[0])
    load            sine pulse at (0, 0), direction (0, 1), F̂ = 1e+05 N = 0.009021 (dimensionless), Ω_F = 0.5, 1 period(s), duration 12.57 = 14.05 ms
    """
    loads = case.loads()
    lines = []
    for k, load in enumerate(loads):
        label = "load" if len(loads) == 1 else f"load {k + 1}"
        d = ", ".join(f"{x:g}" for x in load.direction)
        lines.append(f"{label:<16}{load.signal.title} at {tuple(load.particle)}, direction ({d}), "
                     f"{load.signal.summary(case.medium)}")
    return lines
