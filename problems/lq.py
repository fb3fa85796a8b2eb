"""Random linear–quadratic OCP with equality constraints: the test problem whose
solution is known in closed form (one linear KKT system). With a box on the controls
(`lq_ocp(..., u_bounds=...)`) the solution for a given active set is again one linear
KKT system (`solve_lq_kkt(..., fixed=...)`)."""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from problems.ocp import OCP
from problems.state_space import VectorSpace


@dataclass
class LQData:
    A: np.ndarray
    B: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    S: np.ndarray  # cross term x'Su
    q: np.ndarray
    r: np.ndarray
    D: np.ndarray  # path constraint D x + E u = e at `path_stages`
    E: np.ndarray
    e: np.ndarray
    path_stages: list[int]
    QT: np.ndarray
    qT: np.ndarray
    G: np.ndarray  # terminal constraint G x_N = g
    g: np.ndarray
    x0: np.ndarray
    N: int


def random_lq(nx: int = 4, nu: int = 2, N: int = 10, ng: int = 1, nT: int = 2, seed: int = 0,
              path_stages: tuple[int, ...] = (3, 6), rank_deficient: bool = False) -> LQData:
    """A random convex LQ problem; ``rank_deficient`` duplicates the terminal constraint rows."""
    rng = np.random.default_rng(seed)
    A = np.eye(nx) + 0.1 * rng.standard_normal((nx, nx))
    B = rng.standard_normal((nx, nu))
    M = rng.standard_normal((nx + nu, nx + nu))
    W = M @ M.T / (nx + nu) + 0.1 * np.eye(nx + nu)
    Q, R, S = W[:nx, :nx], W[nx:, nx:], W[:nx, nx:]
    G = rng.standard_normal((nT, nx))
    g = rng.standard_normal(nT)
    if rank_deficient:
        G, g = np.vstack([G, G[:1]]), np.concatenate([g, g[:1]])
    MT = rng.standard_normal((nx, nx))
    return LQData(A=A, B=B, Q=Q, R=R, S=S, q=rng.standard_normal(nx), r=rng.standard_normal(nu),
                  D=rng.standard_normal((ng, nx)), E=rng.standard_normal((ng, nu)), e=rng.standard_normal(ng),
                  path_stages=list(path_stages), QT=MT @ MT.T / nx + 0.1 * np.eye(nx), qT=rng.standard_normal(nx),
                  G=G, g=g, x0=rng.standard_normal(nx), N=N)


def lq_ocp(data: LQData, u_bounds: tuple[np.ndarray, np.ndarray] | None = None) -> OCP:
    """The LQ problem as an implicit OCP: F(x,u,y) = A x + B u − y; ``u_bounds = (lower, upper)``
    adds the box ``lower ≤ u_t ≤ upper`` at every stage (the OCP's last ``nu`` rows)."""
    nx, nu = data.B.shape
    ng = data.D.shape[0]
    x, y, u, p = ca.SX.sym("x", nx), ca.SX.sym("y", nx), ca.SX.sym("u", nu), ca.SX.sym("p", 1)
    xT, pT = ca.SX.sym("x", nx), ca.SX.sym("pT", 0)
    cost = 0.5 * ca.bilin(data.Q, x, x) + 0.5 * ca.bilin(data.R, u, u) + ca.bilin(data.S, x, u) \
        + ca.dot(data.q, x) + ca.dot(data.r, u)
    F = ca.mtimes(data.A, x) + ca.mtimes(data.B, u) - y
    g = p * (ca.mtimes(data.D, x) + ca.mtimes(data.E, u) - data.e)
    params = np.zeros((data.N, 1))
    params[data.path_stages, 0] = 1.0
    box, box_kw = [], {}
    if u_bounds is not None:
        lo, up = (np.broadcast_to(np.asarray(b, float), (nu,)) for b in u_bounds)
        box = [u]
        box_kw = dict(n_inequality=nu, stage_lower=np.tile(lo, (data.N, 1)), stage_upper=np.tile(up, (data.N, 1)))
    return OCP(
        space=VectorSpace(nx), nu=nu, dt=1.0, x0=data.x0.copy(),
        stage_cost=ca.Function("l", [x, u, p], [cost]),
        stage_constraint=ca.Function("c", [x, u, y, p], [ca.vertcat(F, g, *box)]),
        terminal_cost=ca.Function("h", [xT, pT], [0.5 * ca.bilin(data.QT, xT, xT) + ca.dot(data.qT, xT)]),
        terminal_constraint=ca.Function("cT", [xT, pT], [ca.mtimes(data.G, xT) - data.g]),
        stage_params=params, terminal_params=np.zeros(0), n_dynamics=nx,
        constraint_labels=["dynamics"] * nx + ["path"] * ng + ["box"] * len(box and [0] * nu),
        terminal_labels=["terminal"] * len(data.g), name="lq", **box_kw,
    )


def solve_lq_kkt(data: LQData, fixed: list[tuple[int, int, float]] = ()):
    """Direct solution of the full KKT system (least-squares for a rank-deficient stack).

    Variables z = (x_1..x_N, u_0..u_{N-1}); x_0 is fixed. ``fixed``: extra equality rows
    ``u_t[i] = value`` (an active set of control bounds). Returns xs, us and the multipliers
    of dynamics, path and terminal constraints, and of the ``fixed`` rows when there are any
    (sign convention of the OCP: the Lagrangian is ``ℓ + λᵀ(u_t[i] − value)``).
    """
    nx, nu = data.B.shape
    N = data.N
    nz = N * nx + N * nu
    ix = lambda t: slice((t - 1) * nx, t * nx)  # noqa: E731  x_t, t>=1
    iu = lambda t: slice(N * nx + t * nu, N * nx + (t + 1) * nu)  # noqa: E731
    H = np.zeros((nz, nz))
    g = np.zeros(nz)
    rows, rhs = [], []
    for t in range(N):
        if t > 0:
            H[ix(t), ix(t)] += data.Q
            H[ix(t), iu(t)] += data.S
            H[iu(t), ix(t)] += data.S.T
            g[ix(t)] += data.q
        H[iu(t), iu(t)] += data.R
        g[iu(t)] += data.r + (data.S.T @ data.x0 if t == 0 else 0)
        # dynamics A x_t + B u_t - x_{t+1} = 0
        Jd = np.zeros((nx, nz))
        b = np.zeros(nx)
        if t > 0:
            Jd[:, ix(t)] = data.A
        else:
            b -= data.A @ data.x0
        Jd[:, iu(t)] = data.B
        Jd[:, ix(t + 1)] = -np.eye(nx)
        rows.append(Jd)
        rhs.append(b)
    for t in data.path_stages:
        Jp = np.zeros((len(data.e), nz))
        b = data.e.copy()
        if t > 0:
            Jp[:, ix(t)] = data.D
        else:
            b = b - data.D @ data.x0
        Jp[:, iu(t)] = data.E
        rows.append(Jp)
        rhs.append(b)
    JT = np.zeros((len(data.g), nz))
    JT[:, ix(N)] = data.G
    rows.append(JT)
    rhs.append(data.g)
    for t, i, value in fixed:
        Jf = np.zeros((1, nz))
        Jf[0, iu(t).start + i] = 1.0
        rows.append(Jf)
        rhs.append(np.array([value]))
    H[ix(N), ix(N)] += data.QT
    g[ix(N)] += data.qT
    J, b = np.vstack(rows), np.concatenate(rhs)
    m = J.shape[0]
    KKT = np.block([[H, J.T], [J, np.zeros((m, m))]])
    sol = np.linalg.lstsq(KKT, np.concatenate([-g, b]), rcond=None)[0]
    z, lam = sol[:nz], sol[nz:]
    xs = np.vstack([data.x0] + [z[ix(t)] for t in range(1, N + 1)])
    us = np.vstack([z[iu(t)] for t in range(N)])
    lam_dyn = lam[:N * nx].reshape(N, nx)
    npth = len(data.path_stages) * len(data.e)
    lam_path = lam[N * nx:N * nx + npth].reshape(len(data.path_stages), len(data.e))
    nT = len(data.g)
    lamT = lam[N * nx + npth:N * nx + npth + nT]
    if fixed:
        # [H Jᵀ; J 0][z; λ] = [−g; b] is ∇f + Jᵀλ = 0: λ multiplies (J z − b), here u_t[i] − value
        return xs, us, lam_dyn, lam_path, lamT, lam[N * nx + npth + nT:]
    return xs, us, lam_dyn, lam_path, lamT
