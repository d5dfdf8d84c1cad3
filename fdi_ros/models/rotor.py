"""The rotor-bearing system of the second seed: a Timoshenko-beam finite-element rotor.

Implements ``ROTOR.md``: a solid steel shaft (D = 12.65 mm, 0.85 m) of 10 Timoshenko beam
elements (shear with the Cowper coefficient κ = 6(1+ν)/(7+6ν), rotary inertia, gyroscopic
matrix), 11 nodes with 4 DOF each ``[y, z, θ_y, θ_z]`` (x axial, y horizontal, z vertical,
θ_y/θ_z small rotations about y/z, so ``θ_z = ∂y/∂x`` and ``θ_y = −∂z/∂x``), rigid disks at
nodes 4 and 8, bearings (springs and dampers on y, z) at nodes 2 and 10 and modal damping
``C = M·Φ·diag(2ζω)·Φᵀ·M`` (Φ: all mass-normalised modes of the undamped, non-rotating
model with bearings). The equations ``M q̈ + (C + Ω G) q̇ + K q = F(t)`` are assembled once;
the speed Ω is a parameter. :class:`RotorModel` is the :class:`StateSpaceModel` form with
states ``x = [q; q̇]``, exogenous parameters ``p = θ = [m·e·cos φ, m·e·sin φ]`` (the unbalance
at node 4) and the *known input* ``u = Ω²·[cos Ωt, sin Ωt]``, so ``f(x, u, p)`` is time-
invariant in form and the force ``F_y = θ_c u_0 − θ_s u_1``, ``F_z = θ_s u_0 + θ_c u_1`` is
bilinear (linear in θ for a known u). Because the fastest mode is tens of kHz, explicit
integrators are unusable at Δt = 1e-4 s; :meth:`RotorModel.discretize` gives the exact
discretisation (matrix exponential; the harmonic forcing integrated exactly over the step).
Optional Guyan reduction (static condensation of the rotations) halves the state; its
frequency error is stated in :func:`guyan_error` and ``docs/ROTOR.md``.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace

import numpy as np
from scipy.linalg import eigh, expm

from .base import StateSpaceModel

DOF_LABELS = ("y", "z", "ty", "tz")

#: measured translational DOF sets used by the study (none at the bearing or disk nodes)
MEASURED_SETS = {
    2: ("n6_y", "n6_z"),
    4: ("n3_y", "n3_z", "n9_y", "n9_z"),
    6: ("n3_y", "n3_z", "n6_y", "n6_z", "n9_y", "n9_z"),
    10: ("n3_y", "n3_z", "n5_y", "n5_z", "n6_y", "n6_z", "n7_y", "n7_z", "n9_y", "n9_z"),
}


@dataclass(frozen=True)
class RotorParams:
    """Physical parameters (ROTOR.md; SI units; node numbers 1-based as in the thesis)."""

    x_nodes: tuple = (0.0, 0.06, 0.138, 0.243, 0.348, 0.425, 0.502, 0.607, 0.712, 0.79, 0.85)
    D: float = 0.01265            # shaft diameter [m]
    E: float = 2.1e11             # Young's modulus [Pa] (assumed)
    nu: float = 0.3               # Poisson's ratio (assumed)
    rho: float = 7850.0           # density [kg/m³] (assumed)
    disk_nodes: tuple = (4, 8)
    disk_m: float = 1.409         # [kg]
    disk_Ip: float = 0.00276077   # polar moment of inertia [kg·m²]
    disk_Id: float = 0.00140680   # diametral moment of inertia [kg·m²]
    bearing_nodes: tuple = (2, 10)
    k_y: tuple = (5e7, 5e7)       # horizontal stiffness per bearing [N/m]
    k_z: tuple = (1e8, 1e8)       # vertical stiffness per bearing [N/m]
    c_y: tuple = (500.0, 500.0)   # horizontal damping per bearing [N·s/m] (assumed)
    c_z: tuple = (500.0, 500.0)   # vertical damping per bearing [N·s/m] (assumed)
    zeta: float = 0.01            # modal damping ratio of every mode
    rpm: float = 1000.0           # speed Ω [rev/min]
    unbalance_node: int = 4
    me: float = 0.0025 * 0.063    # unbalance m·e [kg·m]
    phase_deg: float = 0.0        # unbalance phase φ [deg]

    @property
    def Omega(self) -> float:
        return self.rpm * 2.0 * np.pi / 60.0

    @property
    def theta(self) -> np.ndarray:
        """θ = [m·e·cos φ, m·e·sin φ] of these parameters."""
        ph = np.deg2rad(self.phase_deg)
        return np.array([self.me * np.cos(ph), self.me * np.sin(ph)])

    def with_(self, **kw) -> "RotorParams":
        return replace(self, **kw)

    def as_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict | None) -> "RotorParams":
        d = dict(d or {})
        known = {f.name: f for f in fields(cls)}
        unknown = sorted(set(d) - set(known))
        if unknown:
            raise ValueError(f"unknown rotor parameter(s) {unknown}; known: {sorted(known)}")
        out = {}
        for k, v in d.items():
            default = getattr(cls, k)
            if isinstance(default, tuple):
                if isinstance(v, (int, float)) and not isinstance(v, bool) and k in ("k_y", "k_z", "c_y", "c_z"):
                    v = [v] * len(default)
                if not isinstance(v, (list, tuple)) or not all(
                        isinstance(a, (int, float)) and not isinstance(a, bool) and np.isfinite(a) for a in v):
                    raise ValueError(f"rotor parameter {k!r} must be a list of finite numbers, got {v!r}")
                out[k] = tuple(int(a) if k.endswith("nodes") else float(a) for a in v)
            else:
                if not isinstance(v, (int, float)) or isinstance(v, bool) or not np.isfinite(v):
                    raise ValueError(f"rotor parameter {k!r} must be a finite number, got {v!r}")
                out[k] = int(v) if k == "unbalance_node" else float(v)
        p = cls(**out)
        n = len(p.x_nodes)
        for k in ("k_y", "k_z", "c_y", "c_z"):
            if len(getattr(p, k)) != len(p.bearing_nodes):
                raise ValueError(f"rotor parameter {k!r} needs one value per bearing ({len(p.bearing_nodes)})")
        for nd in (*p.disk_nodes, *p.bearing_nodes, p.unbalance_node):
            if not 1 <= nd <= n:
                raise ValueError(f"rotor node {nd} outside 1..{n}")
        return p


# ------------------------------------------------------------------------------ elements
def cowper_circular(nu: float) -> float:
    """Cowper's shear coefficient of a solid circular section, κ = 6(1+ν)/(7+6ν)."""
    return 6.0 * (1.0 + nu) / (7.0 + 6.0 * nu)


def _plane_matrices(L, E, G, A, I, rho, kappa):
    """Timoshenko element of one bending plane in ``[w1, ψ1, w2, ψ2]`` (ψ = slope-like
    rotation), interdependent interpolation (Friswell et al., *Dynamics of Rotating
    Machines*, §5.4): stiffness K, translational mass M_T and rotary inertia M_R."""
    Phi = 12.0 * E * I / (kappa * G * A * L * L)
    k = E * I / (L ** 3 * (1.0 + Phi))
    K = k * np.array([
        [12.0, 6 * L, -12.0, 6 * L],
        [6 * L, (4 + Phi) * L * L, -6 * L, (2 - Phi) * L * L],
        [-12.0, -6 * L, 12.0, -6 * L],
        [6 * L, (2 - Phi) * L * L, -6 * L, (4 + Phi) * L * L],
    ])
    m1 = 312 + 588 * Phi + 280 * Phi ** 2
    m2 = (44 + 77 * Phi + 35 * Phi ** 2) * L
    m3 = 108 + 252 * Phi + 140 * Phi ** 2
    m4 = -(26 + 63 * Phi + 35 * Phi ** 2) * L
    m5 = (8 + 14 * Phi + 7 * Phi ** 2) * L * L
    m6 = -(6 + 14 * Phi + 7 * Phi ** 2) * L * L
    MT = rho * A * L / (840.0 * (1 + Phi) ** 2) * np.array([
        [m1, m2, m3, m4], [m2, m5, -m4, m6], [m3, -m4, m1, -m2], [m4, m6, -m2, m5]])
    m7 = 36.0
    m8 = (3 - 15 * Phi) * L
    m9 = (4 + 5 * Phi + 10 * Phi ** 2) * L * L
    m10 = (-1 - 5 * Phi + 5 * Phi ** 2) * L * L
    MR = rho * I / (30.0 * L * (1 + Phi) ** 2) * np.array([
        [m7, m8, -m7, m8], [m8, m9, -m8, m10], [-m7, -m8, m7, -m8], [m8, m10, -m8, m9]])
    return K, MT, MR


# node-DOF order [y1, z1, θy1, θz1, y2, z2, θy2, θz2] → plane coordinates
_T1 = np.zeros((4, 8))   # x–y plane: [y1, θz1, y2, θz2]
_T2 = np.zeros((4, 8))   # x–z plane: [z1, −θy1, z2, −θy2]
for _r, (_c, _s) in enumerate([(0, 1), (3, 1), (4, 1), (7, 1)]):
    _T1[_r, _c] = _s
for _r, (_c, _s) in enumerate([(1, 1), (2, -1), (5, 1), (6, -1)]):
    _T2[_r, _c] = _s


def timoshenko_element(L, D, E, nu, rho, kappa=None):
    """8×8 ``(M, K, G)`` of a solid circular Timoshenko shaft element in node-DOF order
    ``[y1, z1, θy1, θz1, y2, z2, θy2, θz2]``. ``G`` is the gyroscopic matrix per unit
    speed (skew-symmetric; the term is ``Ω·G·q̇``), ``G = ρJ∫(N_θyᵀN_θz − N_θzᵀN_θy)`` with
    J = 2I, i.e. twice the rotary-inertia matrix coupling the planes."""
    A = np.pi * D * D / 4.0
    I = np.pi * D ** 4 / 64.0
    Gs = E / (2.0 * (1.0 + nu))
    kappa = cowper_circular(nu) if kappa is None else kappa
    K, MT, MR = _plane_matrices(L, E, Gs, A, I, rho, kappa)
    M4 = MT + MR
    Ke = _T1.T @ K @ _T1 + _T2.T @ K @ _T2
    Me = _T1.T @ M4 @ _T1 + _T2.T @ M4 @ _T2
    # θ_z = N_ψ q1 and θ_y = −N_ψ q2  ⇒  G = T1ᵀ(2MR)T2 − T2ᵀ(2MR)T1 (see module docstring)
    Ge = _T1.T @ (2.0 * MR) @ _T2 - _T2.T @ (2.0 * MR) @ _T1
    return Me, Ke, Ge


def assemble_shaft(x_nodes, D, E, nu, rho, kappa=None):
    """Global ``(M, K, G)`` of a uniform shaft through ``x_nodes`` (4 DOF per node)."""
    x = np.asarray(x_nodes, float)
    n = 4 * x.size
    M = np.zeros((n, n)); K = np.zeros((n, n)); G = np.zeros((n, n))
    for e in range(x.size - 1):
        Me, Ke, Ge = timoshenko_element(x[e + 1] - x[e], D, E, nu, rho, kappa)
        s = slice(4 * e, 4 * e + 8)
        M[s, s] += Me; K[s, s] += Ke; G[s, s] += Ge
    return M, K, G


def add_disk(M, G, node0: int, m: float, Id: float, Ip: float) -> None:
    """Rigid disk at 0-based ``node0``: mass on y, z; Id on θ_y, θ_z; Ip in G (in place).
    Disk gyroscopics: ``M_y = Id θ̈_y + Ip Ω θ̇_z``, ``M_z = Id θ̈_z − Ip Ω θ̇_y``."""
    i = 4 * node0
    M[i, i] += m; M[i + 1, i + 1] += m; M[i + 2, i + 2] += Id; M[i + 3, i + 3] += Id
    G[i + 2, i + 3] += Ip
    G[i + 3, i + 2] -= Ip


def modal_damping(M, K, zeta, n_modes: int | None = None):
    """``C = M·Φ·diag(2ζω)·Φᵀ·M`` with Φ the mass-normalised modes of (K, M) (ROTOR.md);
    all modes unless ``n_modes`` is given. Returns ``(C, ω)`` (ω in rad/s, ascending)."""
    w2, Phi = eigh(K, M)
    w = np.sqrt(np.maximum(w2, 0.0))
    if n_modes is not None:
        Phi, w = Phi[:, :n_modes], w[:n_modes]
    MPhi = M @ Phi
    C = (MPhi * (2.0 * zeta * w)) @ MPhi.T
    return 0.5 * (C + C.T), w


@dataclass
class RotorMatrices:
    """Second-order matrices ``M q̈ + (C + Ω G) q̇ + K q = B_f·[F_y, F_z]`` of one rotor."""

    M: np.ndarray
    K: np.ndarray
    C: np.ndarray
    G: np.ndarray
    Bf: np.ndarray            # ndof × 2: unbalance force [F_y, F_z] at the unbalance node
    dof_names: tuple
    omega_undamped: np.ndarray = field(default=None)   # non-rotating undamped ω [rad/s]
    reduction: str | None = None

    @property
    def ndof(self) -> int:
        return self.M.shape[0]


def build_matrices(params: RotorParams | None = None, reduction: str | None = None) -> RotorMatrices:
    """Assemble M, K, C (modal + bearings), G and the force map once (speed-free).

    ``reduction="guyan"`` statically condenses the rotations onto the translations
    (``q = T q_t``, ``T = [I; −K_rr⁻¹K_rt]``) before the modal damping is formed on the
    reduced (M, K); the gyroscopic and bearing terms are transformed with T.
    """
    q = params or RotorParams()
    n_nodes = len(q.x_nodes)
    M, K, G = assemble_shaft(q.x_nodes, q.D, q.E, q.nu, q.rho)
    for nd in q.disk_nodes:
        add_disk(M, G, nd - 1, q.disk_m, q.disk_Id, q.disk_Ip)
    Cb = np.zeros_like(M)
    for j, nd in enumerate(q.bearing_nodes):
        i = 4 * (nd - 1)
        K[i, i] += q.k_y[j]; K[i + 1, i + 1] += q.k_z[j]
        Cb[i, i] += q.c_y[j]; Cb[i + 1, i + 1] += q.c_z[j]
    ndof = 4 * n_nodes
    Bf = np.zeros((ndof, 2))
    iu = 4 * (q.unbalance_node - 1)
    Bf[iu, 0] = 1.0; Bf[iu + 1, 1] = 1.0
    names = tuple(f"n{k + 1}_{lab}" for k in range(n_nodes) for lab in DOF_LABELS)
    if reduction is None:
        Cm, w = modal_damping(M, K, q.zeta)
        return RotorMatrices(M, K, Cm + Cb, G, Bf, names, w, None)
    if reduction != "guyan":
        raise ValueError(f"unknown reduction {reduction!r}; use None or 'guyan'")
    t_idx = np.array([4 * k + j for k in range(n_nodes) for j in (0, 1)])
    r_idx = np.array([4 * k + j for k in range(n_nodes) for j in (2, 3)])
    T = np.zeros((ndof, t_idx.size))
    T[t_idx, np.arange(t_idx.size)] = 1.0
    T[r_idx, :] = -np.linalg.solve(K[np.ix_(r_idx, r_idx)], K[np.ix_(r_idx, t_idx)])
    Mr, Kr, Gr, Cbr = (T.T @ X @ T for X in (M, K, G, Cb))
    Mr = 0.5 * (Mr + Mr.T); Kr = 0.5 * (Kr + Kr.T); Gr = 0.5 * (Gr - Gr.T)
    Cm, w = modal_damping(Mr, Kr, q.zeta)
    return RotorMatrices(Mr, Kr, Cm + Cbr, Gr, T.T @ Bf, tuple(names[i] for i in t_idx), w, "guyan")


def rotor_input(t, rpm: float = 1000.0) -> np.ndarray:
    """Known input ``u = Ω²·[cos Ωt, sin Ωt]`` at time(s) ``t`` (shape (..., 2))."""
    Om = rpm * 2.0 * np.pi / 60.0
    t = np.asarray(t, float)
    return (Om * Om) * np.stack([np.cos(Om * t), np.sin(Om * t)], axis=-1)


def _cmul(p, u):
    """[F_y, F_z] = complex product (θ_c + iθ_s)(u_0 + iu_1), batched."""
    return np.stack([p[..., 0] * u[..., 0] - p[..., 1] * u[..., 1],
                     p[..., 1] * u[..., 0] + p[..., 0] * u[..., 1]], axis=-1)


def _force(p, u):
    """[F_y, F_z] of one θ (2,) and one u (2,) (the unbatched :func:`_cmul`)."""
    return np.array([p[0] * u[0] - p[1] * u[1], p[1] * u[0] + p[0] * u[1]])


def _cmat(v):
    """2×2 matrix of multiplication by (v_0 + i v_1)."""
    return np.array([[v[0], -v[1]], [v[1], v[0]]])


@dataclass
class RotorDiscretization:
    """Exact discrete model over Δt at constant speed: ``x⁺ = Φ x + Γ·F_k`` where
    ``F_k = (θ_known + p) ⊗ u_k`` is the force phasor at the start of the step.

    ``forcing="exact"``: Γ integrates the *rotating* force ``F(t_k+s) = R(Ωs)F_k`` exactly
    (augmented exponential with the generator ΩJ), so the discrete model reproduces the
    continuous solution to round-off. ``forcing="zoh"``: the force is held over the step.
    """

    Phi: np.ndarray
    Gamma: np.ndarray
    dt: float
    theta_known: np.ndarray
    forcing: str = "exact"

    def step(self, x, u, p):
        x = np.asarray(x, float)
        F = _cmul(self.theta_known + np.asarray(p, float)[..., :2], np.asarray(u, float))
        return x @ self.Phi.T + F @ self.Gamma.T

    def jacobians(self, x, u, p):
        """``(Φ, ∂x⁺/∂p, ∂x⁺/∂u)`` (exact: the step is linear in x and in p)."""
        th = self.theta_known + np.asarray(p, float)[:2]
        return self.Phi, self.Gamma @ _cmat(np.asarray(u, float)), self.Gamma @ _cmat(th)


class BearingDiscretization:
    """Discrete model over Δt of a rotor whose bearing stiffnesses are parameters:
    ``k_j = k_j⁰·(1 + δ_j)`` on both radial directions of bearing j, ``p = [θ_c, θ_s, δ_1, …]``.

    The exact map ``E(δ) = exp(M(δ)Δt)`` of the augmented generator ``M = [[A(δ), B_w],
    [0, ΩJ]]`` (Φ and Γ, as :meth:`RotorModel.discretize`) depends on δ through a matrix
    exponential. Per bearing j it is tabulated on a grid of δ_j (spacing ``grid``, the
    other bearings nominal; computed when first needed, one exponential per grid point,
    cached) and interpolated linearly within the grid cell; the bearings' effects are
    superposed, ``E(δ) ≈ E(0) + Σ_j (E_j(δ_j) − E(0))``. So the map is exact at δ = 0 (a
    filter estimating δ reproduces the plain rotor filter's prediction while δ̂ = 0) and
    at every grid point of a single bearing's change; in between the error is
    ≤ grid²/8·|∂²E/∂δ²| (second order), and the cross-bearing terms (both bearings changed
    at once) are neglected. ``jacobians`` returns the exact derivatives of this map:
    ``∂x⁺/∂δ_j = S_j x + T_j F`` with the cell's slopes ``(S_j, T_j) = ΔE_j/grid``."""

    def __init__(self, model: "RotorModel", dt: float, forcing: str, grid: float = 0.02):
        if not grid > 0:
            raise ValueError(f"bearing grid must be > 0, got {grid!r}")
        self.model = model
        self.dt = float(dt)
        self.forcing = forcing
        self.grid = float(grid)
        self.theta_known = model.theta_known
        nb = model.n_bearing_params
        self._nodes = [dict() for _ in range(nb)]
        self._cells: dict = {}
        self._memo = (None, None)
        self.Phi, self.Gamma = self._exact(np.zeros(nb))
        for j in range(nb):
            self._nodes[j][0] = (self.Phi, self.Gamma)

    def _exact(self, delta):
        nx = self.model.nx
        E = expm(self.model._augmented_generator(delta, self.forcing) * self.dt)
        return E[:nx, :nx], E[:nx, nx:]

    @property
    def grid_points(self) -> int:
        """Number of exponentials computed so far (all bearings)."""
        return sum(len(n) for n in self._nodes)

    def _node(self, j: int, g: int):
        d = self._nodes[j].get(g)
        if d is None:
            delta = np.zeros(len(self._nodes))
            delta[j] = g * self.grid
            d = self._nodes[j][g] = self._exact(delta)
        return d

    def _cell(self, j: int, g: int):
        """Cell [g, g+1]·grid of bearing j: offsets (E_j(g) − E(0)) and slopes, cached."""
        c = self._cells.get((j, g))
        if c is None:
            Pa, Ga = self._node(j, g)
            Pb, Gb = self._node(j, g + 1)
            c = self._cells[(j, g)] = (Pa - self.Phi, Ga - self.Gamma,
                                       (Pb - Pa) / self.grid, (Gb - Ga) / self.grid)
        return c

    def matrices(self, p):
        """``(Φ(δ), Γ(δ), [∂Φ/∂δ_j], [∂Γ/∂δ_j])`` of the interpolated map at p's δ (the
        last result is kept: ``step`` and ``jacobians`` at the same δ compute it once)."""
        delta = np.asarray(p, float)[2:]
        key = delta.tobytes()
        if key == self._memo[0]:
            return self._memo[1]
        Phi, Gam = self.Phi, self.Gamma
        dPhi, dGam = [], []
        for j in range(delta.size):
            dj = float(delta[j])
            g = math.floor(dj / self.grid)
            oP, oG, sP, sG = self._cell(j, g)
            dPhi.append(sP)
            dGam.append(sG)
            if dj != 0.0:
                w = dj - g * self.grid
                Phi = Phi + oP + w * sP
                Gam = Gam + oG + w * sG
        out = (Phi, Gam, dPhi, dGam)
        self._memo = (key, out)
        return out

    def step(self, x, u, p):
        x = np.asarray(x, float)
        p = np.asarray(p, float)
        if x.ndim == 1:
            Phi, Gam, _, _ = self.matrices(p)
            return Phi @ x + Gam @ _force(self.theta_known + p[:2], np.asarray(u, float))
        if p.ndim > 1 and p.shape[-1] > 2:
            return self._step_rows(x, np.asarray(u, float), p)
        Phi, Gam, _, _ = self.matrices(p if p.ndim == 1 else p[0])
        F = _cmul(self.theta_known + p[..., :2], np.asarray(u, float))
        return x @ Phi.T + F @ Gam.T

    def _step_rows(self, x, u, p):
        """Batched step (the UKF's sigma points) with bearing parameters: each row has its
        own δ, so its own interpolated map (as :meth:`matrices`); rows in the same cell of a
        bearing's grid share one product."""
        F = _cmul(self.theta_known + p[:, :2], u)
        out = x @ self.Phi.T + F @ self.Gamma.T
        delta = p[:, 2:]
        for j in range(delta.shape[1]):
            dj = delta[:, j]
            g = np.floor(dj / self.grid).astype(int)
            moved = dj != 0.0
            for gv in np.unique(g[moved]):
                rows = np.flatnonzero(moved & (g == gv))
                oP, oG, sP, sG = self._cell(j, int(gv))
                w = (dj[rows] - gv * self.grid)[:, None]
                xr, Fr = x[rows], F[rows]
                out[rows] += xr @ oP.T + Fr @ oG.T + w * (xr @ sP.T + Fr @ sG.T)
        return out

    def jacobians(self, x, u, p):
        x = np.asarray(x, float)
        p = np.asarray(p, float)
        u = np.asarray(u, float)
        Phi, Gam, dPhi, dGam = self.matrices(p)
        th = self.theta_known + p[:2]
        F = _force(th, u)
        Bp = np.empty((Phi.shape[0], 2 + len(dPhi)))
        Bp[:, :2] = Gam @ _cmat(u)
        for j, (dp, dg) in enumerate(zip(dPhi, dGam)):
            Bp[:, 2 + j] = dp @ x + dg @ F
        return Phi, Bp, Gam @ _cmat(th)


class RotorModel(StateSpaceModel):
    """State-space rotor ``dx/dt = A x + B_w·F``, ``x = [q; q̇]``, ``F = θ ⊗ u`` (bilinear).

    ``p = θ = [θ_c, θ_s]`` is the unbalance *added* to ``theta_known`` (default 0): the EKF
    holds non-estimated parameters at zero, so a non-augmented filter of the modelled
    (20 %) model gets ``theta_known = 0.2·θ_true`` and the simulator passes the true θ in p.
    ``u = Ω²[cos Ωt, sin Ωt]`` (:func:`rotor_input`). ``measured`` names the displacement
    DOFs in ``y`` (default the 4-DOF set of the study, nodes 3 and 9).

    ``bearing_params`` (bearing node numbers, e.g. ``(2, 10)``): append one parameter per
    bearing, ``kb_n<node>`` = δ, the relative change of that bearing's radial stiffnesses
    (``k = k⁰(1 + δ)`` on y and z; δ = −0.7 is a 70 % drop), so an augmented filter can
    estimate a bearing stiffness fault. The force ``−δ·K_b·q`` is bilinear in (δ, q); the
    discretisation is :class:`BearingDiscretization`. Without them the model is unchanged.
    """

    input_names = ("u_c", "u_s")
    param_names = ("theta_c", "theta_s")

    def __init__(self, params: RotorParams | None = None, measured=None, reduction: str | None = None,
                 theta_known=(0.0, 0.0), matrices: RotorMatrices | None = None, bearing_params=(),
                 bearing_grid: float = 0.02):
        self.params = params or RotorParams()
        self.mats = matrices or build_matrices(self.params, reduction)
        mt = self.mats
        n = mt.ndof
        self.ndof = n
        self.dof_names = mt.dof_names
        self.state_names = tuple(mt.dof_names) + tuple(nm + "_dot" for nm in mt.dof_names)
        measured = tuple(MEASURED_SETS[4] if measured is None else measured)
        bad = [m for m in measured if m not in mt.dof_names]
        if bad:
            raise ValueError(f"measured DOF(s) {bad} not in the model; choose from {list(mt.dof_names)}")
        self.output_names = measured
        self.meas_idx = np.array([mt.dof_names.index(m) for m in measured], int)
        self.theta_known = np.asarray(theta_known, float).reshape(2)
        self.Omega = self.params.Omega
        Minv = np.linalg.inv(mt.M)
        A = np.zeros((2 * n, 2 * n))
        A[:n, n:] = np.eye(n)
        A[n:, :n] = -Minv @ mt.K
        A[n:, n:] = -Minv @ (mt.C + self.Omega * mt.G)
        self.A = A
        self.Bw = np.vstack([np.zeros((n, 2)), Minv @ mt.Bf])
        self.Cx = np.zeros((len(measured), 2 * n))
        self.Cx[np.arange(len(measured)), self.meas_idx] = 1.0
        self._disc: dict = {}
        self.bearing_params = tuple(int(b) for b in bearing_params)
        self.bearing_grid = float(bearing_grid)
        self._dA = []
        for nd in self.bearing_params:
            if nd not in self.params.bearing_nodes:
                raise ValueError(f"bearing_params: node {nd} is not a bearing node "
                                 f"{list(self.params.bearing_nodes)}")
            j = self.params.bearing_nodes.index(nd)
            Kb = np.zeros((n, n))
            iy, iz = mt.dof_names.index(f"n{nd}_y"), mt.dof_names.index(f"n{nd}_z")
            Kb[iy, iy] = self.params.k_y[j]
            Kb[iz, iz] = self.params.k_z[j]
            dA = np.zeros((2 * n, 2 * n))
            dA[n:, :n] = -Minv @ Kb          # ∂A/∂δ_j
            self._dA.append(dA)
        if self.bearing_params:
            self.param_names = RotorModel.param_names + tuple(f"kb_n{nd}" for nd in self.bearing_params)

    @property
    def n_bearing_params(self) -> int:
        return len(self.bearing_params)

    def _A(self, p) -> np.ndarray:
        if not self.bearing_params:
            return self.A
        delta = np.asarray(p, float)[2:]
        return self.A + sum(d * dA for d, dA in zip(delta, self._dA))

    def _augmented_generator(self, delta, forcing: str) -> np.ndarray:
        nx = self.nx
        Maug = np.zeros((nx + 2, nx + 2))
        Maug[:nx, :nx] = self.A + sum(d * dA for d, dA in zip(delta, self._dA))
        Maug[:nx, nx:] = self.Bw
        if forcing == "exact":
            Maug[nx:, nx:] = self.Omega * np.array([[0.0, -1.0], [1.0, 0.0]])
        elif forcing != "zoh":
            raise ValueError(f"forcing must be 'exact' or 'zoh', not {forcing!r}")
        return Maug

    # ------------------------------------------------------------------ interface
    def f(self, x, u, p):
        x = np.asarray(x, float)
        p = np.asarray(p, float)
        F = _cmul(self.theta_known + p[..., :2], np.asarray(u, float))
        out = x @ self.A.T + F @ self.Bw.T
        for j, dA in enumerate(self._dA):
            out = out + p[..., 2 + j, None] * (x @ dA.T)
        return out

    def jacobians(self, x, u, p):
        p = np.asarray(p, float)
        th = self.theta_known + p[:2]
        Bp = self.Bw @ _cmat(np.asarray(u, float))
        if self._dA:
            x = np.asarray(x, float)
            Bp = np.column_stack([Bp, *[dA @ x for dA in self._dA]])
        return self._A(p), Bp, self.Bw @ _cmat(th)

    def h(self, x, p):
        return np.asarray(x, float)[..., self.meas_idx]

    def h_jacobians(self, x, p):
        return self.Cx, np.zeros((self.ny, self.np_))

    # ------------------------------------------------------------------ discretisation
    #: default forcing of :meth:`discretize` ("exact": rotating force; "zoh": held)
    forcing: str = "exact"

    def discretize(self, dt: float, forcing: str | None = None) -> RotorDiscretization:
        """Exact discretisation over ``dt`` (cached per (dt, forcing)); see
        :class:`RotorDiscretization`. One (nx+2)² matrix exponential."""
        forcing = self.forcing if forcing is None else forcing
        dt = float(f"{float(dt):.9g}")   # stamps jitter in the last bits: one entry per real Δt
        key = (dt, forcing)
        d = self._disc.get(key)
        if d is not None:
            return d
        if self.bearing_params:
            d = self._disc[key] = BearingDiscretization(self, dt, forcing, self.bearing_grid)
            return d
        nx = self.nx
        Maug = np.zeros((nx + 2, nx + 2))
        Maug[:nx, :nx] = self.A
        Maug[:nx, nx:] = self.Bw
        if forcing == "exact":
            Maug[nx:, nx:] = self.Omega * np.array([[0.0, -1.0], [1.0, 0.0]])
        elif forcing != "zoh":
            raise ValueError(f"forcing must be 'exact' or 'zoh', not {forcing!r}")
        E = expm(Maug * dt)
        d = RotorDiscretization(E[:nx, :nx], E[:nx, nx:], float(dt), self.theta_known, forcing)
        self._disc[key] = d
        return d

    def with_theta_known(self, theta_known) -> "RotorModel":
        """Same matrices, another known unbalance (no re-assembly)."""
        return RotorModel(self.params, self.output_names, self.mats.reduction, theta_known, self.mats,
                          self.bearing_params, self.bearing_grid)

    def dof(self, name: str) -> int:
        return self.dof_names.index(name)


def build_from_dict(plant: dict | None = None) -> RotorModel:
    """Model factory for the estimator configuration (``model: rotor``, ``plant: {...}``).

    Keys: any :class:`RotorParams` field, plus ``measured`` (list of DOF names, e.g.
    ``[n3_y, n3_z, n9_y, n9_z]``), ``reduction`` (``none``/``guyan``), ``theta_known``
    ([θ_c, θ_s], the unbalance the model always applies) and ``unbalance_fraction``
    (shortcut: ``theta_known = fraction·θ(params)``, e.g. 0.2 for the modelled model) and
    ``bearing_params`` (bearing node numbers, e.g. ``[10]``: parameters ``kb_n10`` …, the
    relative bearing stiffness change, see :class:`RotorModel`) with ``bearing_grid`` (the
    δ spacing of the tabulated discretisation, default 0.02; :class:`BearingDiscretization`).
    """
    d = dict(plant or {})
    measured = d.pop("measured", None)
    red = d.pop("reduction", None)
    red = None if red in (None, "none", "") else red
    tk = d.pop("theta_known", None)
    frac = d.pop("unbalance_fraction", None)
    bp = d.pop("bearing_params", ())
    grid = d.pop("bearing_grid", 0.02)
    if isinstance(grid, bool) or not isinstance(grid, (int, float)) or not grid > 0:
        raise ValueError(f"bearing_grid: expected a number > 0, got {grid!r}")
    if isinstance(bp, (int, float)) and not isinstance(bp, bool):
        bp = [bp]
    if not isinstance(bp, (list, tuple)) or not all(isinstance(b, int) and not isinstance(b, bool) for b in bp):
        raise ValueError(f"bearing_params: expected a list of bearing node numbers, got {bp!r}")
    params = RotorParams.from_dict(d)
    if tk is not None and frac is not None:
        raise ValueError("give either theta_known or unbalance_fraction, not both")
    if frac is not None:
        tk = float(frac) * params.theta
    if measured is not None and (isinstance(measured, str) or not all(isinstance(m, str) for m in measured)):
        raise ValueError(f"measured: expected a list of DOF names, got {measured!r}")
    return RotorModel(params, measured, red, (0.0, 0.0) if tk is None else tk, bearing_params=bp, bearing_grid=grid)


def guyan_error(params: RotorParams | None = None, n_modes: int = 6) -> np.ndarray:
    """Relative error of the Guyan-reduced model's lowest non-rotating undamped
    frequencies against the full model (positive = reduced model stiffer)."""
    full = build_matrices(params).omega_undamped[:n_modes]
    red = build_matrices(params, "guyan").omega_undamped[:n_modes]
    return red / full - 1.0
