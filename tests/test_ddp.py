"""iLQR / DDP / BoxDDP / RDDP and the box QP: optimality against Riccati and Clarabel references."""
import numpy as np
import jax
import jax.numpy as jnp
import pytest
import qpsolvers

from ddc import ddp, smoothing as sm
from ddc._types import Status
from ddc.qp import box_qp

# ----------------------------------------------------------------------------- LQ problem
NX, NU, T = 4, 2, 20


TRACES = {"lq_dyn": 0}


def lq_dyn(x, u, p):
    TRACES["lq_dyn"] += 1  # Python side effect: runs only while tracing
    return p["A"] @ x + p["B"] @ u + p["c"]


def lq_cost(x, u, t, p):
    d = x - p["ref"][t]
    return 0.5 * d @ p["Q"] @ d + 0.5 * u @ p["R"] @ u


def lq_term(x, p):
    d = x - p["ref"][-1]
    return 0.5 * d @ p["Qf"] @ d


def lq_params(seed=0):
    rng = np.random.default_rng(seed)
    return dict(A=np.eye(NX) + 0.1 * rng.standard_normal((NX, NX)), B=rng.standard_normal((NX, NU)),
                c=0.1 * rng.standard_normal(NX), Q=np.diag(rng.uniform(0.5, 2, NX)), R=np.diag(rng.uniform(0.1, 1, NU)),
                Qf=5 * np.eye(NX), ref=rng.standard_normal((T + 1, NX)))


LQ = ddp.Problem(lq_dyn, lq_cost, lq_term, T)
X0 = np.array([0.5, -1.0, 0.3, 0.8])


def riccati(p, x0):
    """Finite-horizon affine LQR in numpy: u_t = K_t x_t + kff_t, V_t(x) = ½xᵀP_t x + p_tᵀx + const."""
    A, B, c, Q, R, Qf, ref = (p[k] for k in ("A", "B", "c", "Q", "R", "Qf", "ref"))
    P, pv = Qf, -Qf @ ref[T]
    Ks, kff, Ps, ps = [None] * T, [None] * T, [None] * (T + 1), [None] * (T + 1)
    Ps[T], ps[T] = P, pv
    for t in reversed(range(T)):
        Quu, Qux = R + B.T @ P @ B, B.T @ P @ A
        Qxx, Qx, Qu = Q + A.T @ P @ A, -Q @ ref[t] + A.T @ (P @ c + pv), B.T @ (P @ c + pv)
        K, k = -np.linalg.solve(Quu, Qux), -np.linalg.solve(Quu, Qu)
        P, pv = Qxx + Qux.T @ K, Qx + Qux.T @ k
        P = 0.5 * (P + P.T)
        Ks[t], kff[t], Ps[t], ps[t] = K, k, P, pv
    X, U = [x0], []
    for t in range(T):
        U.append(Ks[t] @ X[-1] + kff[t])
        X.append(A @ X[-1] + B @ U[-1] + c)
    X = np.array(X)
    return X, np.array(U), np.array(Ks), np.array(Ps), np.array([Ps[t] @ X[t] + ps[t] for t in range(T + 1)])


def stacked_qp(p, x0):
    """The LQ as a QP in the stacked controls: X = G U + h, cost ½UᵀPU + qᵀU + const."""
    A, B, c, Q, R, Qf, ref = (p[k] for k in ("A", "B", "c", "Q", "R", "Qf", "ref"))
    G = np.zeros(((T + 1) * NX, T * NU))
    h = np.zeros((T + 1) * NX)
    h[:NX] = x0
    for t in range(T):
        G[(t + 1) * NX:(t + 2) * NX] = A @ G[t * NX:(t + 1) * NX]
        G[(t + 1) * NX:(t + 2) * NX, t * NU:(t + 1) * NU] = B
        h[(t + 1) * NX:(t + 2) * NX] = A @ h[t * NX:(t + 1) * NX] + c
    W = np.kron(np.eye(T + 1), Q)
    W[T * NX:, T * NX:] = Qf
    Rb = np.kron(np.eye(T), R)
    P = G.T @ W @ G + Rb
    q = G.T @ W @ (h - ref.reshape(-1))
    return 0.5 * (P + P.T), q


@pytest.fixture(scope="module")
def lq_ilqr():
    p = lq_params()
    cfg = ddp.DDPConfig(method="ilqr", mu_init=0.0)
    return p, ddp.solve(LQ, ddp.ProblemData(jnp.asarray(X0), p), jnp.zeros((T, NU)), cfg)


def test_lq_one_iteration_is_riccati(lq_ilqr):
    p, r = lq_ilqr
    X, U, K, P, Vx = riccati(p, X0)
    assert int(r.status) == Status.CONVERGED and int(r.n_iter) == 1
    for name, a, b in (("X", r.X, X), ("U", r.U, U), ("K", r.K, K), ("V_xx", r.V_xx, P), ("V_x", r.V_x, Vx)):
        np.testing.assert_allclose(np.asarray(a), b, atol=1e-8, rtol=0, err_msg=name)
    np.testing.assert_allclose(np.asarray(r.k), 0.0, atol=1e-8)  # at the optimum: no feedforward left
    assert float(r.qu_norm) < 1e-10
    h = np.asarray(r.cost_history)
    assert h[0] > h[1] and np.isnan(h[2:]).all()


def test_ddp_equals_ilqr_on_linear_system(lq_ilqr):
    p, r = lq_ilqr
    r2 = ddp.solve(LQ, ddp.ProblemData(jnp.asarray(X0), p), jnp.zeros((T, NU)), ddp.DDPConfig(method="ddp"))
    assert int(r2.n_iter) == 1 and int(r2.status) == Status.CONVERGED
    for a, b in ((r.X, r2.X), (r.U, r2.U), (r.K, r2.K), (r.V_xx, r2.V_xx)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-10)


def test_no_retrace_on_new_arrays(lq_ilqr):
    """New x0 / params / U0 arrays of the same shapes reuse the compiled solve (trace counter)."""
    n = TRACES["lq_dyn"]
    assert n > 0
    cfg = ddp.DDPConfig(method="ilqr", mu_init=0.0)  # equal to the fixture's config, a new instance
    for seed in (1, 2):
        r = ddp.solve(LQ, ddp.ProblemData(jnp.asarray(X0 * seed), lq_params(seed)), jnp.ones((T, NU)), cfg)
        jax.block_until_ready(r)
        assert int(r.status) == Status.CONVERGED
    assert TRACES["lq_dyn"] == n, "solve retraced for new x0/params arrays"


def test_solve_many_equals_per_problem(lq_ilqr):
    p0, _ = lq_ilqr
    ps = [lq_params(0), lq_params(0), lq_params(0)]
    ps[1]["Q"] = ps[1]["Q"] * 3.0
    ps[2]["ref"] = ps[2]["ref"] + 1.0
    x0s = np.stack([X0, -X0, 2 * X0])
    batched = jax.tree_util.tree_map(lambda *a: np.stack(a), *ps)
    cfg = ddp.DDPConfig(method="ilqr", mu_init=0.0)
    many = ddp.solve_many(LQ, ddp.ProblemData(jnp.asarray(x0s), batched), jnp.zeros((T, NU)), cfg)
    assert many.U.shape == (3, T, NU) and many.V_xx.shape == (3, T + 1, NX, NX)
    for i in range(3):
        one = ddp.solve(LQ, ddp.ProblemData(jnp.asarray(x0s[i]), ps[i]), jnp.zeros((T, NU)), cfg)
        for a, b in zip(jax.tree_util.tree_leaves(one), jax.tree_util.tree_leaves(jax.tree_util.tree_map(lambda l: l[i], many))):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-9, equal_nan=True)


# ----------------------------------------------------------------------------- BoxDDP
def test_boxddp_matches_clarabel_qp():
    p = lq_params()
    lo, hi = -0.3 * np.ones(NU), np.array([0.3, 0.5])
    r = ddp.solve(LQ, ddp.ProblemData(jnp.asarray(X0), p, lo, hi), jnp.zeros((T, NU)), ddp.DDPConfig(max_iter=50))
    assert int(r.status) == Status.CONVERGED
    U = np.asarray(r.U)
    assert np.all(U >= lo - 1e-12) and np.all(U <= hi + 1e-12)
    P, q = stacked_qp(p, X0)
    Uref = qpsolvers.solve_qp(P, q, lb=np.tile(lo, T), ub=np.tile(hi, T), solver="clarabel",
                              tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
    np.testing.assert_allclose(U.reshape(-1), Uref, atol=1e-6)
    n_active = np.sum((U <= lo + 1e-9) | (U >= hi - 1e-9))
    assert n_active >= 5, "the bounds must actually bind for this test to mean anything"
    # gains are zero on clamped rows
    K = np.asarray(r.K)
    clamped = (U <= lo + 1e-12) | (U >= hi - 1e-12)
    assert np.all(np.abs(K[clamped]) == 0.0)


def _random_box_qps(n_prob=24, n=5, seed=0):
    rng = np.random.default_rng(seed)
    Hs, gs, los, his = [], [], [], []
    for _ in range(n_prob):
        L = rng.standard_normal((n, n))
        Hs.append(L @ L.T + 0.1 * np.eye(n))
        gs.append(3 * rng.standard_normal(n))
        lo = -rng.uniform(0.1, 1.0, n)
        hi = rng.uniform(0.1, 1.0, n)
        lo[rng.random(n) < 0.2] = -np.inf  # some open sides
        los.append(lo)
        his.append(hi)
    return map(np.array, (Hs, gs, los, his))


def test_box_qp_vs_clarabel():
    H, g, lo, hi = _random_box_qps()
    x0 = np.random.default_rng(1).standard_normal(g.shape)
    res = jax.jit(jax.vmap(lambda H, g, l, u, x: box_qp(H, g, l, u, x)))(H, g, lo, hi, x0)
    assert np.all(np.asarray(res.status) == Status.CONVERGED)
    for i in range(g.shape[0]):
        ref = qpsolvers.solve_qp(H[i], g[i], lb=lo[i], ub=hi[i], solver="clarabel",
                                 tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
        np.testing.assert_allclose(np.asarray(res.x[i]), ref, atol=1e-6, err_msg=f"problem {i}")
        x = np.asarray(res.x[i])
        grad = g[i] + H[i] @ x
        free = np.asarray(res.free[i])
        np.testing.assert_allclose(grad[free], 0.0, atol=1e-7)  # stationarity on the free set
        assert np.all(x >= lo[i]) and np.all(x <= hi[i])


# ----------------------------------------------------------------------------- nonlinear: pendulum
DT = 0.05
T_P = 60


def pend_dyn(x, u, p):
    acc = (u[0] - p["b"] * x[1] - p["m"] * 9.81 * p["l"] * jnp.sin(x[0])) / (p["m"] * p["l"] ** 2)
    w = x[1] + DT * acc
    return jnp.array([x[0] + DT * w, w])


def pend_cost(x, u, t, p):
    return 1e-2 * DT * u @ u


def pend_term(x, p):
    return 10.0 * ((x[0] - jnp.pi) ** 2 + 0.1 * x[1] ** 2)


PEND = ddp.Problem(pend_dyn, pend_cost, pend_term, T_P)
PEND_P = dict(m=1.0, l=1.0, b=0.1)


def test_pendulum_ilqr_and_ddp_converge():
    data = ddp.ProblemData(jnp.zeros(2), PEND_P)
    out = {}
    for m in ("ilqr", "ddp"):
        r = ddp.solve(PEND, data, jnp.zeros((T_P, 1)), ddp.DDPConfig(method=m, max_iter=200, tol_qu=1e-6))
        assert int(r.status) == Status.CONVERGED, (m, Status.name(r.status))
        assert float(r.qu_norm) <= 1e-6
        h = np.asarray(r.cost_history)[: int(r.n_iter) + 1]
        assert np.all(np.diff(h) <= 1e-12), "deterministic DDP must never increase the cost"
        assert abs(float(r.X[-1, 0]) - np.pi) < 0.05
        out[m] = r
    assert float(out["ddp"].cost) <= float(out["ilqr"].cost) + 1e-6
    assert int(out["ddp"].n_iter) < int(out["ilqr"].n_iter)  # second order pays off near the solution


# ----------------------------------------------------------------------------- RDDP: deadzone actuator
T_D = 30


def dz_dyn(x, u, p):
    """Double integrator driven through a deadzone a = sign(u) max(|u| - c, 0): ∂f/∂u = 0 for |u| < c."""
    a = jnp.sign(u[0]) * jnp.maximum(jnp.abs(u[0]) - p["c"], 0.0)
    v = x[1] + 0.1 * a
    return jnp.array([x[0] + 0.1 * v, v])


def dz_cost(x, u, t, p):
    return 0.01 * u @ u


def dz_term(x, p):
    return 10.0 * ((x[0] - 1.0) ** 2 + x[1] ** 2)


DZ = ddp.Problem(dz_dyn, dz_cost, dz_term, T_D)
DZ_DATA = ddp.ProblemData(jnp.zeros(2), dict(c=1.0))
RDDP_CFG = ddp.DDPConfig(max_iter=200, smoothing=ddp.SmoothingConfig(
    num_samples=4, estimator="first_order", max_level_iter=20,
    schedule=sm.AdaptiveSchedule(eps_init=1.0, eps_min=1 / 64, alpha_init=1e-1, alpha_min=1e-1 / 64)))


def test_rddp_escapes_deadzone_where_ilqr_is_stuck():
    U0 = jnp.zeros((T_D, 1))
    stuck = ddp.solve(DZ, DZ_DATA, U0, ddp.DDPConfig())
    assert float(stuck.qu_norm) == 0.0 and int(stuck.n_iter) == 0  # zero gradient: no progress at all
    np.testing.assert_array_equal(np.asarray(stuck.U), 0.0)
    np.testing.assert_array_equal(np.asarray(stuck.X[-1]), 0.0)
    # iLQR started inside the active region of the actuator: a (local) reference
    ref = ddp.solve(DZ, DZ_DATA, 2.0 * jnp.ones((T_D, 1)), ddp.DDPConfig())
    assert int(ref.status) == Status.CONVERGED

    r = ddp.solve(DZ, DZ_DATA, U0, RDDP_CFG, key=jax.random.PRNGKey(0))
    n = int(r.n_iter)
    assert np.isfinite(float(r.true_cost))
    assert abs(float(r.X[-1, 0]) - 1.0) < 0.05, f"RDDP final position {float(r.X[-1, 0])}"
    # true (unsmoothed) cost of the RDDP controls: 30x below the start, no worse than the iLQR reference
    assert float(r.true_cost) < float(stuck.cost) / 30
    assert float(r.true_cost) <= float(ref.cost) * 1.02, (float(r.true_cost), float(ref.cost))
    eps = np.asarray(r.eps_history)[: n + 1]
    assert np.all(np.diff(eps) <= 0.0), "ε must be non-increasing"
    assert eps[-1] == pytest.approx(1 / 64) and eps[0] == 1.0
    assert np.isnan(np.asarray(r.eps_history)[n + 1:]).all()


def nan_dz_dyn(x, u, p):
    """The deadzone plant, NaN where |u| > 1.6 (as MJX can be through a contact)."""
    return jnp.where(jnp.abs(u[0]) > 1.6, jnp.nan, dz_dyn(x, u, p))


@pytest.mark.parametrize("eps_init", [0.5, 1.0])
def test_rddp_returns_finite_iterate_when_smoothed_dynamics_turn_nan(eps_init):
    """Noise pushes some samples of u + εZ past 1.6, so f_ε turns NaN: during the iterations
    (ε = 0.5; re-rolls under fresh samples) or already at U0 (ε = 1). The result must still hold
    the last finite controls and a finite trajectory (a NaN U once came back with status 2)."""
    cfg = ddp.DDPConfig(max_iter=60, smoothing=ddp.SmoothingConfig(
        num_samples=4, estimator="first_order", max_level_iter=20,
        schedule=sm.AdaptiveSchedule(eps_init=eps_init, eps_min=1 / 64, alpha_init=1e-1, alpha_min=1e-1 / 64)))
    prob = ddp.Problem(nan_dz_dyn, dz_cost, dz_term, T_D)
    for s in range(3):
        r = ddp.solve(prob, DZ_DATA, jnp.zeros((T_D, 1)), cfg, key=jax.random.PRNGKey(s))
        assert np.isfinite(np.asarray(r.U)).all() and np.isfinite(np.asarray(r.X)).all(), int(r.status)
        if eps_init == 1.0:  # NaN at the start: nothing to improve on, reported as such
            assert int(r.status) == Status.NONFINITE and int(r.n_iter) == 0
            assert np.isfinite(float(r.true_cost))
            np.testing.assert_array_equal(np.asarray(r.U), 0.0)


# ----------------------------------------------------------------------------- bad input
def test_bad_input():
    data = ddp.ProblemData(jnp.asarray(X0), lq_params())
    with pytest.raises(ValueError, match="horizon"):
        ddp.Problem(lq_dyn, lq_cost, lq_term, 0)
    with pytest.raises(ValueError, match="horizon"):
        ddp.Problem(lq_dyn, lq_cost, lq_term, -3)
    with pytest.raises(ValueError, match="method"):
        ddp.DDPConfig(method="newton")
    with pytest.raises(ValueError, match="estimator"):
        ddp.SmoothingConfig(estimator="third_order")
    with pytest.raises(ValueError, match="noise"):
        ddp.SmoothingConfig(noise="cauchy")
    with pytest.raises(ValueError, match="method='ilqr'"):
        ddp.DDPConfig(method="ddp", smoothing=ddp.SmoothingConfig())
    with pytest.raises(ValueError, match="line_search"):
        ddp.DDPConfig(line_search=(1.0, 2.0))
    with pytest.raises(ValueError, match="data.x0"):
        ddp.solve(LQ, data._replace(x0=jnp.zeros((2, NX))), jnp.zeros((T, NU)))
    with pytest.raises(ValueError, match="U0"):
        ddp.solve(LQ, data, jnp.zeros((T + 1, NU)))
    with pytest.raises(ValueError, match="U0"):
        ddp.solve(LQ, data, jnp.zeros((T,)))
    with pytest.raises(ValueError, match="together"):
        ddp.solve(LQ, data._replace(u_lower=-1.0), jnp.zeros((T, NU)))
    with pytest.raises(ValueError, match="u_lower must be <="):
        ddp.solve(LQ, data._replace(u_lower=1.0, u_upper=-1.0), jnp.zeros((T, NU)))
    with pytest.raises(ValueError, match="u_upper"):
        ddp.solve(LQ, data._replace(u_lower=-1.0, u_upper=jnp.ones(NU + 1)), jnp.zeros((T, NU)))
    with pytest.raises(ValueError, match="state shape"):
        ddp.solve(ddp.Problem(lambda x, u, p: x[:2], lq_cost, lq_term, T), data, jnp.zeros((T, NU)))
    with pytest.raises(ValueError, match="scalar"):
        ddp.solve(ddp.Problem(lq_dyn, lambda x, u, t, p: x, lq_term, T), data, jnp.zeros((T, NU)))
    with pytest.raises(ValueError, match="non-finite"):
        ddp.solve(LQ, data._replace(x0=jnp.full(NX, jnp.nan)), jnp.zeros((T, NU)))
    with pytest.raises(TypeError, match="DDPConfig"):
        ddp.solve(LQ, data, jnp.zeros((T, NU)), {"method": "ilqr"})
    with pytest.raises(ValueError, match="batch"):
        ddp.solve_many(LQ, ddp.ProblemData(jnp.zeros((3, NX)), lq_params()), jnp.zeros((T, NU)))
