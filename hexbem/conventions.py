"""The conventions of hexbem: units, indexing, the assembly rule, structure, checks and the paper's errata.

Facts and conventions that every part of hexbem shares; docstrings, case files and the README cite
them as "hexbem.conventions §n". Equation numbers are those of the paper, J.S. Hoving, K.N. van Dalen,
A.V. Metrikine, "A boundary method for the dynamic response of discrete lattices". Read this page with
``python -m pydoc hexbem.conventions``.

## 1. Units

Internally everything is dimensionless, as in the paper (Section 3):

| quantity | unit |
| --- | --- |
| length | interparticle distance ℓ |
| time | 1/ω0, with ω0 = sqrt(3 K_e / M) the particle frequency |
| mass | M, the mass of an interior particle |
| force | M ω0² ℓ = 3 K_e ℓ |

So an interior bond has stiffness 1/3 and damping (2/3)ζ, with
ζ = C_e / C_crit and C_crit = (2/3) M ω0; in the Laplace domain a bond acts as
(1 + 2ζs)/3 (Eqs. 9–10).

The paper's soil (ρ = 2000 kg/m³, E = 20 MPa, ν = 1/4, ℓ = 0.2 m, thickness
h = 1 m) maps to lattice parameters like this. A triangular lattice with
nearest-neighbour springs has λ = μ = √3 K_e / (4h), which gives ν = 1/4 in
plane strain and E = 2.5 μ:

- M = ρ h (√3/2) ℓ² = 69.28 kg
- K_e = 8 E h / (5√3) = 18.48 MN/m
- ω0 = 894.4 rad/s
- force unit = 11.08 MN, so F̂ = 0.1 MN is 0.00902 and 1 MN is 0.0902
- long-wave speeds in units of ℓω0: c_P = sqrt(3/8) = 0.612, c_S = sqrt(1/8) = 0.354

Inputs and outputs that a user sees carry their units explicitly: either
dimensional (SI) or marked dimensionless.

## 2. Indexing and orientation

- A particle is (m, n) with m + n even. Its position is x = m/2, z = n·√3/2.
- n ≥ 0 is the half-plane and n = 0 its free surface. z points into the
  medium, so a load with positive z pushes into the ground.
- The six neighbours of a particle are (m±2, n) and (m±1, n±1).
- A near field of dimension N is the half-hexagon with corners (−2N, 0),
  (−N, N), (N, N) and (2N, 0). It has (N+1)(2N+1) − N(N+1)/2 particles:
  117 for N = 8 and 247 for N = 12.
- The interface Γ has 3N + 1 particles. Their **canonical order** is a walk
  from the left surface particle (−2N, 0) down the left slope (−2N+k, k),
  along the bottom (−N+2k, N), and up the right slope (N+k, N−k), ending at
  (2N, 0). Degrees of freedom interleave as [x0, z0, x1, z1, …] in that order.
  Every matrix on Γ (g_u, g_R, χ, β) uses this order.

## 3. One assembly rule: triangles

The medium is a set of triangles, each spanned by three mutual neighbours. A
triangle gives M/6 to each of its vertices and half a bond (K_e/2, C_e/2) to
each of its edges. The near field is the triangles inside Γ, and the far field
is the triangles outside it. This one rule reproduces everything the paper
states or implies:

- interior particles have mass 1 and interior bonds full stiffness;
- surface particles have mass 1/2 and surface bonds half stiffness. This holds
  in the far-field half-plane as well: the Appendix's φ for the left surface
  particle has far-field mass 1/3 and a half-stiffness surface bond;
- near-field masses on Γ are 1/6 at (±2N, 0), 1/3 at the corners (±N, N) and
  1/2 elsewhere (Section 4.2). The far field owns the rest of each particle;
- bonds along Γ are split half to the near field and half to the far field.

Near field plus far field is then exactly the homogeneous half-plane. This is
why the Laplace-domain BKV response must equal the half-plane Green's function
to rounding error (Figs. 7–8), not just to plotting accuracy.

## 4. Structure that helps

- **Correspondence principle.** The Laplace parameter enters the viscoelastic
  lattice only through w = −s²/(1+2ζs) and an overall factor 1 + 2ζs:
  g_u(s) = G0(w)/(1+2ζs), g_R(s) = R0(w), χ(s) = (1+2ζs)·χ0(w) and
  β(s) = β0(w)/(1+2ζs). Here G0, R0, χ0 and β0 belong to the undamped lattice
  at frequency squared w. β0 is the Γ-block of the resolvent of a symmetric
  positive operator (the far field's), so it is a matrix Stieltjes function
  of w. It is singular only on that operator's spectrum: the bulk band
  [0, w_max], plus any isolated eigenvalues of modes localised at the surface
  or at Γ. β(s) is analytic outside the image of that spectrum, a curve in
  Re s ≤ 0 through s = 0, roughly Re s ≈ −ζ (Im s)². Any inverse-Laplace
  contour must keep all of that curve to its left.
- **High-frequency limit.** s²β(s) → M_F⁻¹ as s → ∞, where M_F is the diagonal
  of the far-field masses on Γ: 3, 2, 1.5, … So β(0) = 0 and
  β̇(0) = M_F⁻¹, and the convolution kernel in Eq. (46) is
  β̈(t) = L⁻¹[s²β(s) − β̇(0)], which is smooth (no Dirac).
- **Low-frequency limit.** The static 2-D half-plane is logarithmic (Flamant).
  β(s) therefore has a log-type branch point at s = 0 and the kernels have
  slowly decaying algebraic tails. Do not truncate history; resolve small s.
- **Reciprocity.** g_u for source i and receiver j is the transpose of g_u for
  source j and receiver i. χ and β are complex-symmetric.
- **Cost, for planning.** These figures were measured here.
  - The κ_x integrand is periodic and analytic away from the spectrum, so the
    trapezoid rule converges geometrically. 256 points give about 1e-14 for
    Re s ≥ 0.25. Near the origin many more are needed: about 1000 for 1e-10
    and 2000 for 1e-15 at s = 0.02 + 0.05i.
  - Per κ_x the half-plane is a block-tridiagonal chain in n. Closing it below
    the last needed row with the decaying modes (|λ| < 1) avoids the growing
    exponentials entirely.
  - A vectorised χ(s) for N = 8 at 256 points then costs about 10 ms.

## 5. Independent checks available to tests

- **Brute-force half-plane.** For Re s ≳ 0.2 a truncated lattice of a few
  dozen rows with fixed edges converges exponentially to the half-plane: the
  error falls like exp(−Re(s)·distance/c_P). Assemble it with the triangle
  rule and solve (Ms² + Cs + K)u = P with a sparse LU. That gives g_u. The
  Schur complement of the far-field triangles onto the Γ dofs gives χ(s). On
  the imaginary axis this check needs a very large lattice at low frequency;
  use Re s > 0 there.
- **Big-lattice time reference.** A plain lattice with fixed edges placed so
  far away that no reflection returns before t_end is, until then, the exact
  half-plane. At c_P = 0.612, edges 45 rows away stay silent at the origin
  until t ≈ 100. The same idea, with the nonlinear near field embedded, is the
  reference for the nonlinear runs.
- **Energy balance.** Input work = kinetic + stored energy + viscous,
  frictional and lock dissipation + energy radiated through Γ (the work of the
  interface forces).
- **mpmath** at 30+ digits for inverse transforms of test functions and of a
  few kernel entries. mpmath's own de Hoog uses a remainder term that differs
  from de Hoog, Knight & Stokes (1982) at low order; use its Talbot at high
  precision as the referee, or check the remainder yourself.

## 6. Errata and gaps in the paper

Errata:

- Eq. (31) lists R_x twice. It means both surface reactions R_x and R_z vanish.
- Eq. (38)'s lock term has cos α_j; it should be sin α_j.
- Section 3.4 says "Eqs. (20) to (23)"; it means Eqs. (21)–(24).
- Eq. (44) writes C_Γ s + K_Γ acting on ũ. These are the boundary particles'
  rows of the near-field damping and stiffness matrices, acting on all
  near-field displacements.
- Eq. (46) is Eq. (45) differentiated twice. Any formulation is fine that is
  index-1 for IDA and reproduces u_Γ = −β * f.

The paper leaves these open. Choose a default, document it, and make it a case
parameter:

- the pulse's duration: one full sine period of Ω_F = 0.5, i.e. 4π, is the
  default reading of "single-sinus";
- the Bingham damping C_f;
- the lock stiffness K_l ("several times" K_e);
- where the weak cluster is;
- the random seed;
- which particles are perturbed: interior only, never Γ;
- what an element released from lock below d_min does when its particles approach
  again. The paper's lock is "the inelastic collision of two particles … rigid until
  their relative motion is reversed", and its rules (lock at d ≤ d_min, release at
  ė ≥ 0) say nothing about a second collision below d_min. A model that never
  re-locks there lets particles pass through each other. One that re-locks with
  Eq. (41)'s K_l(e + Δd) creates energy by a force jump. Whatever rule is chosen must
  be the same at every restart of the integration, and must keep the energy balance.

Figures to reproduce, by number:

- Fig. 7: the pulse and u(0,0) in the Laplace domain, s = iΩ.
- Fig. 8: u(8,4) in the Laplace domain.
- Fig. 9: u(8,4) in time: the half-plane by inverse Laplace against the BKV
  lattice in time.
- Figs. 11–12: N = 8 against N = 12 at 1 MN and 2 MN, for (0,0) and (8,4).
- Fig. 13: the final deformed lattices, with the elements that had events
  highlighted.
- Fig. 14: total energy in time.
- The paper's counts for comparison (its own lattice): 18 elements with
  events, 50 events in all (19 into lock, 19 lock→stick, 6 stick→slip,
  6 slip→stick).

## 7. Layered media (hexbem.layers)

The paper's Section 5 names the alternative to the half-plane, a finite far field with a fixed
bottom. hexbem's layered medium follows the triangle rule of §3 to the letter:

- layers are listed from the surface down; the band of triangles between rows n and n + 1
  belongs to the layer that holds that band, so a particle on an interface row takes half its
  mass from each side and an element along it half its stiffness and damping from each side;
- the top layer sets the units of §1; a layer is carried as r = ρ/ρ_top, e = E/E_top and its
  own damping ratio ζ (its C_e over its own C_crit), so its half bond acts as
  (e/6)(1 + 2ζ′s) with ζ′ = ζ √(r/e);
- the correspondence principle of §4 holds only when ζ′ is the same in every layer (equal
  C_e/K_e). Equal damping *ratios* in layers of different stiffness are not proportional;
  then β(s) is computed in s directly, for Re s > 0 (the Bromwich line), where every
  layered medium's Green's function is defined;
- a rigid base fixes the row under the last layer; Γ must lie above it. Without a base the
  last layer extends without end and closes the chain by its decaying modes, as the
  half-plane does;
- a near field may cross interfaces: its triangles carry their layers exactly as the far
  field's (hexbem.lattice.layered_near_field); the Bingham friction threshold is one value
  for every layer (the case gives one strength);
- the modal (recursive) far field needs the correspondence principle, so proportional
  damping (equal ζ′); a non-proportionally damped layered far field is served by the direct
  kernel only, and `kernel = "recursive"` is refused there with the layers' ζ′.
"""
