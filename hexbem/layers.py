"""A layered far field: soil layers on a rigid base or on an unbounded last layer (the paper's Section 5).

Everything here is dimensionless in the units of the top layer (hexbem.conventions §1): a layer's density,
Young's modulus and damping are carried as the ratios r = ρ/ρ_top and e = E/E_top and its own damping ratio
ζ (its bond damping C_e over its own C_crit = (2/3) M ω0).

The triangle rule (hexbem.conventions §3) decides everything at the interfaces: the band of triangles between
rows n and n + 1 belongs to the layer that holds that band, each such triangle gives r/6 of mass to its
vertices and half a bond to its edges; in the Laplace domain that half bond acts as

    (e/6)(1 + 2ζ′s),    ζ′ = ζ √(r/e)

(a layer's bond damping in units of the top layer's time 1/ω0: C_e ω0_top / (3 K_top) = (2/3) ζ √(e r)). A
band's dynamic stiffness is therefore a_b K_band − m_b M_band with

- a_b = e_b (1 + 2ζ′_b s),  m_b = −s² r_b                (the "s" path, any medium), or
- a_b = e_b,                m_b = w r_b, w = −s²/(1 + 2ζ′s)  (the "w" path, after dividing by 1 + 2ζ′s),

the second valid only while every layer has the same ζ′, i.e. the same C_e/K_e: then the correspondence
principle (hexbem.conventions §4) gives g(s) = G0(w)/(1 + 2ζ′s) exactly as for the half-plane, and the
undamped operator K0 − wM is what a modal fit needs. :meth:`Layering.coefficients` chooses the path.

>>> lay = Layering((Layer(8), Layer(8, stiffness=4.0)), base="rigid")
>>> lay.depth, lay.proportional, lay.band_layer(16).tolist()
(16, False, [0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1])
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Layer", "Layering", "BandCoefficients", "BASES"]

#: The allowed ``[medium] base`` values.
BASES = ("rigid", "none")


@dataclass(frozen=True)
class Layer:
    """One layer, dimensionless (ratios to the top layer).

    ``rows``: thickness in rows of the lattice (int ≥ 1), or None for an unbounded last layer;
    ``density`` r = ρ/ρ_top, ``stiffness`` e = E/E_top (both > 0), ``damping_ratio`` ζ ≥ 0 (its own).
    """

    rows: int | None = None
    density: float = 1.0
    stiffness: float = 1.0
    damping_ratio: float = 0.2

    def __post_init__(self):
        if self.rows is not None and not (isinstance(self.rows, (int, np.integer)) and not isinstance(self.rows, bool)
                                          and self.rows >= 1):
            raise ValueError(f"layer rows must be an integer >= 1 (or omitted for an unbounded last layer), "
                             f"got {self.rows!r}")
        for name in ("density", "stiffness"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"layer {name} ratio must be a positive number, got {v!r}")
        if not (math.isfinite(self.damping_ratio) and self.damping_ratio >= 0):
            raise ValueError(f"layer damping_ratio must be a finite number >= 0, got {self.damping_ratio!r}")

    @property
    def loss(self) -> float:
        """ζ′ = ζ√(r/e): half the layer's C_e/K_e in units of the top layer's 1/ω0."""
        return self.damping_ratio * math.sqrt(self.density / self.stiffness)

    @property
    def wave_speeds(self) -> tuple[float, float]:
        """Long-wave (c_P, c_S) in units of ℓ ω0_top: √(3/8)·√(e/r) and √(1/8)·√(e/r)."""
        f = math.sqrt(self.stiffness / self.density)
        return math.sqrt(3.0 / 8.0) * f, math.sqrt(1.0 / 8.0) * f


@dataclass(frozen=True)
class BandCoefficients:
    """One Laplace-domain evaluation of a layered medium: band b's dynamic stiffness is a[b] K − m[b] M.

    ``a`` and ``m`` hold one value per layer; ``factor`` is what the "w" path divides displacements by
    (1 + 2ζ′s), 1 on the "s" path; ``path`` is "w" or "s" and ``w`` the frequency squared of the "w" path
    (None on the "s" path).
    """

    a: np.ndarray
    m: np.ndarray
    factor: complex
    path: str
    w: complex | None = None


@dataclass(frozen=True)
class Layering:
    """Layers from the surface down and the base below them ("rigid": the row under the last layer is fixed;
    "none": the last layer has no ``rows`` and extends without end).

    The top layer defines the units, so it must have density and stiffness ratio 1.
    """

    layers: tuple
    base: str = "none"

    def __post_init__(self):
        layers = tuple(self.layers)
        object.__setattr__(self, "layers", layers)
        if not layers:
            raise ValueError("a layered medium needs at least one layer")
        if self.base not in BASES:
            raise ValueError(f"medium base must be one of {', '.join(map(repr, BASES))}, got {self.base!r}")
        top = layers[0]
        if top.density != 1.0 or top.stiffness != 1.0:
            raise ValueError("the top layer defines the units: its density and stiffness ratios must be 1")
        for k, layer in enumerate(layers[:-1]):
            if layer.rows is None:
                raise ValueError(f"layer {k + 1} has no rows: only the last layer may extend without end")
        last = layers[-1]
        if self.base == "rigid" and last.rows is None:
            raise ValueError(f"base = 'rigid' needs a finite last layer: give layer {len(layers)} its rows")
        if self.base == "none" and last.rows is not None:
            raise ValueError(f"base = 'none': the last layer (layer {len(layers)}) extends without end, so it "
                             f"takes no rows (it has rows = {last.rows}); or set base = 'rigid'")

    @property
    def depth(self) -> int:
        """Rows down to the base (rigid) or to the top of the unbounded last layer."""
        return sum(layer.rows for layer in self.layers if layer.rows is not None)

    @property
    def rigid(self) -> bool:
        return self.base == "rigid"

    @property
    def proportional(self) -> bool:
        """Every layer has the same ζ′ (C_e/K_e): the correspondence principle holds."""
        z = self.layers[0].loss
        return all(math.isclose(layer.loss, z, rel_tol=1e-13, abs_tol=0.0) for layer in self.layers)

    @property
    def speed_ratio(self) -> float:
        """max √(e/r) over the layers: the fastest layer's wave speeds relative to the top layer's."""
        return max(math.sqrt(layer.stiffness / layer.density) for layer in self.layers)

    @property
    def homogeneous(self) -> bool:
        """One unbounded layer with the top's properties: the half-plane itself."""
        return len(self.layers) == 1 and not self.rigid

    def band_layer(self, bands: int) -> np.ndarray:
        """Layer index of the bands 0 … ``bands`` − 1 (band n lies between rows n and n + 1)."""
        edges = np.cumsum([layer.rows for layer in self.layers[:-1]], dtype=np.int64)
        idx = np.searchsorted(edges, np.arange(bands), side="right")
        if self.rigid and bands > self.depth:
            raise ValueError(f"band {self.depth} and below lie under the rigid base at row {self.depth}")
        return idx

    def triangle_layer(self, mn, triangles) -> np.ndarray:
        """Layer index of each triangle (vertex indices into particles ``mn``): that of its band, the row of
        its highest vertices (the triangle rule, hexbem.conventions §7)."""
        band = np.asarray(mn)[np.asarray(triangles), 1].min(axis=1)
        return self.band_layer(int(band.max()) + 1 if band.size else 0)[band]

    def check_row(self, n: int, what: str) -> None:
        """``ValueError`` unless row n lies above a rigid base (any row without one)."""
        if self.rigid and n >= self.depth:
            raise ValueError(f"{what} at row {n} is not above the rigid base (row {self.depth}, fixed)")

    def coefficients(self, s: complex) -> BandCoefficients:
        """Per-layer a, m of :class:`BandCoefficients` at one s with Re s > 0, on the "w" path where the
        medium is proportionally damped and the "s" path otherwise (see the module docstring)."""
        s = complex(s)
        if not (math.isfinite(s.real) and math.isfinite(s.imag) and s.real > 0):
            raise ValueError(f"s must have a positive real part for a layered far field, got {s!r}")
        e = np.array([layer.stiffness for layer in self.layers], dtype=float)
        r = np.array([layer.density for layer in self.layers], dtype=float)
        if self.proportional:
            f = 1.0 + 2.0 * self.layers[0].loss * s
            w = -(s * s) / f
            return BandCoefficients(e.astype(complex), w * r, f, "w", w)
        z = np.array([layer.loss for layer in self.layers], dtype=float)
        return BandCoefficients(e * (1.0 + 2.0 * z * s), -(s * s) * r + 0j, 1.0 + 0j, "s")

    def cutoffs(self, count: int = 3) -> np.ndarray:
        """The first ``count`` cut-off frequencies ω_k (units of ω0_top) of the medium on a rigid base: the
        undamped lattice column's eigenfrequencies at κ_x = 0 (θ = 0), below the first of which no wave
        travels along the layers and only damping removes energy. Empty without a rigid base.

        >>> c = Layering((Layer(16),), base="rigid").cutoffs(2)
        >>> H = 16 * math.sqrt(3) / 2                 # the continuum layer's c_S π/(2H), c_P π/(2H):
        >>> [round(float(x), 3) for x in c], [round(v * math.pi / (2 * H), 3) for v in Layer().wave_speeds[::-1]]
        ([0.04, 0.069], [0.04, 0.069])
        """
        if not self.rigid:
            return np.zeros(0)
        from scipy.linalg import eigh

        from .greens import _layer_stiffness_cf

        K = _layer_stiffness_cf(np.zeros(1))[..., 0].real           # (2, 2, 2, 2): [r, r', a, b]
        n = self.depth
        band = self.band_layer(n)
        e = np.array([self.layers[k].stiffness for k in band])
        r = np.array([self.layers[k].density for k in band])
        A = np.zeros((n + 1, 2, n + 1, 2))
        mass = np.zeros(n + 1)
        for b in range(n):
            for i in range(2):
                for j in range(2):
                    A[b + i, :, b + j, :] += e[b] * K[i, j]
                mass[b + i] += 0.5 * r[b]
        A, M = A[:n, :, :n, :].reshape(2 * n, 2 * n), np.repeat(mass[:n], 2)
        w = eigh(A, np.diag(M), eigvals_only=True, subset_by_index=[0, min(count, 2 * n) - 1])
        return np.sqrt(np.maximum(w, 0.0))

    def fingerprint(self) -> dict:
        """What defines the medium, exactly and JSON-able (floats as repr): the key of stored kernels and fits.

        >>> lay = Layering((Layer(8), Layer(8, stiffness=4.0)), base="rigid")
        >>> Layering.from_fingerprint(lay.fingerprint()) == lay
        True
        """
        return {"base": self.base,
                "layers": [[layer.rows, repr(float(layer.density)), repr(float(layer.stiffness)),
                            repr(float(layer.damping_ratio))] for layer in self.layers]}

    @classmethod
    def from_fingerprint(cls, doc: dict) -> "Layering":
        """The medium of :meth:`fingerprint` (as read back from a file)."""
        return cls(tuple(Layer(None if rows is None else int(rows), float(r), float(e), float(z))
                         for rows, r, e, z in doc["layers"]), base=doc["base"])

    def describe(self) -> str:
        """One line, e.g. "2 layers (8, 8 rows) on a rigid base"."""
        rows = ", ".join("∞" if layer.rows is None else str(layer.rows) for layer in self.layers)
        n = len(self.layers)
        return f"{n} layer{'s' if n > 1 else ''} ({rows} rows) " + (
            "on a rigid base" if self.rigid else "over an unbounded last layer")
