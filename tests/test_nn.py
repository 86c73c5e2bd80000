"""ddc.nn: gradients, GRU equations, initialization, pickle-free npz round trips, errors."""
import os
import stat
import zipfile

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from ddc import nn, optim
from ddc.rollout import rollout


@pytest.fixture(scope="module")
def mlp():
    spec = nn.MLP((3, 16, 16, 2), activation="tanh")
    return spec, spec.init(jax.random.PRNGKey(0))


@pytest.fixture(scope="module")
def gru():
    spec = nn.GRU(3, 5, 2)
    return spec, spec.init(jax.random.PRNGKey(1))


@pytest.mark.parametrize("act", ["tanh", "gelu", "silu", "relu"])
def test_mlp_check_grads(act):
    spec = nn.MLP((3, 8, 2), activation=act)
    p = spec.init(jax.random.PRNGKey(2))
    x = jnp.array([[0.3, -0.7, 1.1], [0.2, 0.5, -0.4]])
    # relu is only piecewise smooth: first order, away from kinks (random inputs, measure-zero risk).
    # jit: check_grads evaluates f many times; op-by-op dispatch is slow on a shared CPU.
    check_grads(jax.jit(spec.apply), (p, x), order=2 if act == "tanh" else 1, modes=("fwd", "rev"),
                atol=1e-5, rtol=1e-5)


def test_gru_check_grads(gru):
    spec, p = gru
    h = jnp.linspace(-0.5, 0.5, 5)
    x = jnp.array([0.2, -1.0, 0.7])
    check_grads(jax.jit(spec.apply), (p, h, x), order=1, modes=("fwd", "rev"), atol=1e-5, rtol=1e-5)
    xs = jnp.sin(jnp.arange(12.0)).reshape(4, 3)
    check_grads(jax.jit(lambda p, h: spec.unroll(p, h, xs)), (p, h), order=1, modes=("rev",), atol=1e-5, rtol=1e-5)


def test_rollout_check_grads_analytic_dynamics():
    def f(x, u, th):
        return jnp.array([x[0] + th["dt"] * x[1], x[1] + th["dt"] * (-th["k"] * jnp.sin(x[0]) + u[0])])

    th = {"dt": jnp.array(0.1), "k": jnp.array(2.0)}
    x0 = jnp.array([0.4, -0.2])
    U = jnp.cos(jnp.arange(6.0))[:, None]
    check_grads(jax.jit(lambda x0, U, th: rollout(f, x0, U, th)), (x0, U, th), order=1, modes=("fwd", "rev"),
                atol=1e-6, rtol=1e-6)
    # and the residual form
    check_grads(jax.jit(lambda x0, U: rollout(lambda x, u, p: 0.1 * jnp.tanh(x + u), x0, U, residual=True)),
                (x0, U), order=1, modes=("rev",), atol=1e-6, rtol=1e-6)


def test_grad_vmap_commutes(mlp):
    spec, p = mlp
    X = jax.random.normal(jax.random.PRNGKey(3), (7, 3))
    Y = jax.random.normal(jax.random.PRNGKey(4), (7, 2))
    loss = lambda p, x, y: jnp.sum((spec.apply(p, x) - y) ** 2)
    g_of_vmap = jax.jit(jax.grad(lambda p: jnp.sum(jax.vmap(loss, (None, 0, 0))(p, X, Y))))(p)
    vmap_of_g = jax.jit(jax.vmap(jax.grad(loss), (None, 0, 0)))(p, X, Y)
    summed = jax.tree_util.tree_map(lambda a: a.sum(0), vmap_of_g)
    for a, b in zip(jax.tree_util.tree_leaves(g_of_vmap), jax.tree_util.tree_leaves(summed)):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-14)
    # batched apply == vmapped apply
    np.testing.assert_allclose(spec.apply(p, X), jax.vmap(spec.apply, (None, 0))(p, X), rtol=1e-13)


def _sigmoid(a):
    return 1.0 / (1.0 + np.exp(-a))


def test_gru_matches_cho_equations_in_numpy(gru):
    spec, p = gru
    P = {k: np.asarray(v) for k, v in p.items()}
    H = spec.hidden_size
    rng = np.random.default_rng(0)
    h0 = rng.normal(size=H)
    h = h0
    xs = rng.normal(size=(6, 3))
    hs, ys = [], []
    for x in xs:
        Wz, Wr, Wh = P["wx"][:, :H], P["wx"][:, H:2 * H], P["wx"][:, 2 * H:]
        Uz, Ur = P["wh"][:, :H], P["wh"][:, H:]
        bz, br, bh = P["b"][:H], P["b"][H:2 * H], P["b"][2 * H:]
        z = _sigmoid(x @ Wz + h @ Uz + bz)
        r = _sigmoid(x @ Wr + h @ Ur + br)
        ht = np.tanh(x @ Wh + (r * h) @ P["uh"] + bh)
        h = z * h + (1 - z) * ht
        hs.append(h)
        ys.append(h @ P["wo"] + P["bo"])
    hT, Y = spec.unroll(p, jnp.asarray(h0), jnp.asarray(xs))
    np.testing.assert_allclose(Y, np.array(ys), rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(hT, hs[-1], rtol=1e-12, atol=1e-13)
    h1, y1 = spec.apply(p, jnp.asarray(h0), jnp.asarray(xs[0]))
    np.testing.assert_allclose(y1, ys[0], rtol=1e-12)
    np.testing.assert_allclose(h1, hs[0], rtol=1e-12)
    assert spec.initial_state().shape == (H,) and not np.any(np.asarray(spec.initial_state()))


def test_initialization_statistics():
    spec = nn.MLP((400, 300, 5), activation="relu", weight_init="lecun")
    p = spec.init(jax.random.PRNGKey(5))
    w0 = np.asarray(p["layers"][0]["w"])
    assert w0.std() == pytest.approx(1 / np.sqrt(400), rel=0.02)
    assert abs(w0.mean()) < 5 * w0.std() / np.sqrt(w0.size)
    assert not np.any(np.asarray(p["layers"][0]["b"])) and not np.any(np.asarray(p["layers"][1]["b"]))
    g = nn.MLP((400, 300, 5), weight_init="glorot", out_scale=0.1).init(jax.random.PRNGKey(6))
    assert np.asarray(g["layers"][0]["w"]).std() == pytest.approx(np.sqrt(2 / 700), rel=0.02)
    assert np.asarray(g["layers"][1]["w"]).std() == pytest.approx(0.1 * np.sqrt(2 / 305), rel=0.1)
    r = nn.GRU(4, 32, 3).init(jax.random.PRNGKey(7))
    uz = np.asarray(r["wh"][:, :32])
    np.testing.assert_allclose(uz.T @ uz, np.eye(32), atol=1e-10)  # orthogonal recurrent weights
    # different keys -> different params; same key -> same params
    a, b = spec.init(jax.random.PRNGKey(0)), spec.init(jax.random.PRNGKey(0))
    np.testing.assert_array_equal(a["layers"][0]["w"], b["layers"][0]["w"])
    assert not np.allclose(a["layers"][0]["w"], p["layers"][0]["w"])


def test_specs_are_hashable_static_args(mlp):
    spec, p = mlp
    assert hash(spec) == hash(nn.MLP((3, 16, 16, 2), activation="tanh"))
    assert nn.MLP([3, 16, 16, 2]) == nn.MLP((3, 16, 16, 2))  # lists are normalized to tuples
    f = jax.jit(lambda s, p, x: s.apply(p, x), static_argnums=0)
    np.testing.assert_allclose(f(spec, p, jnp.ones(3)), spec.apply(p, jnp.ones(3)), rtol=1e-13)


def test_count_params(mlp, gru):
    assert nn.count_params(mlp[1]) == 3 * 16 + 16 + 16 * 16 + 16 + 16 * 2 + 2
    I, H, O = 3, 5, 2
    assert nn.count_params(gru[1]) == I * 3 * H + H * 2 * H + H * H + 3 * H + H * O + O


def _tree():
    return {
        "f64": np.linspace(0, 1, 5),
        "nested": [{"i8": np.arange(-3, 3, dtype=np.int8), "u16": np.array([1, 65535], dtype=np.uint16)},
                   (jnp.ones((2, 3), jnp.float32), np.array(True), None)],
        "bf16": jnp.array([1.5, -2.25], jnp.bfloat16),
        "f16": np.array([[0.1]], dtype=np.float16),
        "i64": np.array(2 ** 40, dtype=np.int64),
        "empty": np.zeros((0, 4)),
        "c128": np.array([1 + 2j]),
        "scalars": {"n": 3, "x": 2.5, "flag": False, "name": "adam"},
        "tuple_of_tuple": ((np.int32(7),),),
    }


def _assert_same(a, b, path="root"):
    assert type(a) is type(b), f"{path}: {type(a)} vs {type(b)}"
    if isinstance(a, dict):
        assert list(a.keys()) == list(b.keys()), path
        for k in a:
            _assert_same(a[k], b[k], f"{path}[{k!r}]")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_same(x, y, f"{path}[{i}]")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape, f"{path}: {a.dtype}{a.shape} vs {b.dtype}{b.shape}"
        np.testing.assert_array_equal(a, b)
    else:
        assert a == b, path


def _np_tree(t):
    # What load returns: numpy arrays in place of jax arrays / numpy scalars.
    if isinstance(t, dict):
        return {k: _np_tree(v) for k, v in t.items()}
    if isinstance(t, (list, tuple)):
        return type(t)(_np_tree(v) for v in t)
    if hasattr(t, "dtype"):
        return np.asarray(t)
    return t


def test_npz_round_trip_exact(tmp_path):
    t = _tree()
    path = tmp_path / "params.npz"
    nn.save(path, t, metadata={"model": "MLP", "sizes": [3, 2]})
    back = nn.load(path)
    _assert_same(_np_tree(t), back)
    assert back["bf16"].dtype == jnp.bfloat16
    assert nn.load_metadata(path) == {"model": "MLP", "sizes": [3, 2]}
    # The file opens with allow_pickle=False and holds no object arrays.
    with np.load(path, allow_pickle=False) as z:
        for k in z.files:
            assert z[k].dtype.kind != "O", k
    with zipfile.ZipFile(path) as zf:
        assert all(n.endswith(".npy") for n in zf.namelist())


def test_npz_round_trip_optimizer_state_with_like(tmp_path, mlp):
    spec, p = mlp
    st = optim.chain(optim.clip_by_global_norm(1.0), optim.adam(1e-3)).init(p)
    path = tmp_path / "opt.npz"
    nn.save(path, {"params": p, "opt": st})
    back = nn.load(path, like={"params": p, "opt": st})
    assert type(back["opt"][1]) is optim.AdamState
    assert jax.tree_util.tree_structure(back) == jax.tree_util.tree_structure({"params": p, "opt": st})
    loose = nn.load(path)  # without `like`: a look-alike namedtuple with the same fields
    assert loose["opt"][1]._fields == ("count", "mu", "nu")
    with pytest.raises(ValueError, match="shape"):
        nn.load(path, like={"params": nn.MLP((3, 16, 12, 2)).init(jax.random.PRNGKey(0)), "opt": st})


def test_save_gives_the_file_the_umask_mode_or_the_replaced_files(tmp_path):
    old = os.umask(0o022)  # mkstemp's own 0600 differs from both modes below
    try:
        path = tmp_path / "ck.npz"
        nn.save(path, {"a": np.ones(2)})
        assert stat.S_IMODE(os.stat(path).st_mode) == 0o644
        os.chmod(path, 0o640)
        nn.save(path, {"a": np.zeros(2)})
        assert stat.S_IMODE(os.stat(path).st_mode) == 0o640
        np.testing.assert_array_equal(nn.load(path)["a"], np.zeros(2))
        assert [p.name for p in tmp_path.iterdir()] == ["ck.npz"]  # no temp file left
    finally:
        os.umask(old)


def test_save_rejects_unsaveable_leaves_and_load_checks_file(tmp_path):
    with pytest.raises(ValueError, match="leaf of type"):
        nn.save(tmp_path / "x.npz", {"f": lambda x: x})
    with pytest.raises(ValueError, match="object arrays"):
        nn.save(tmp_path / "x.npz", {"o": np.array([{}], dtype=object)})
    with pytest.raises(FileNotFoundError, match="path="):
        nn.load(tmp_path / "missing.npz")
    np.savez(tmp_path / "plain.npz", a=np.ones(2))
    with pytest.raises(ValueError, match="not a ddc.nn.save file"):
        nn.load(tmp_path / "plain.npz")


@pytest.mark.parametrize("make,arg", [
    (lambda: nn.MLP((3, 2), activation="swish"), "activation"),
    (lambda: nn.MLP((3, 2), final_activation="softmax"), "final_activation"),
    (lambda: nn.MLP((3, 2), weight_init="xavier"), "weight_init"),
    (lambda: nn.MLP((3,)), "sizes"),
    (lambda: nn.MLP((3, 0, 2)), r"sizes\[1\]"),
    (lambda: nn.GRU(0, 4, 2), "input_size"),
    (lambda: nn.GRU(3, -1, 2), "hidden_size"),
    (lambda: nn.get_activation("elu"), "activation"),
])
def test_bad_specs_name_the_argument(make, arg):
    with pytest.raises(ValueError, match=arg):
        make()


def test_bad_inputs_name_the_argument(mlp, gru):
    spec, p = mlp
    with pytest.raises(ValueError, match="x must have last dimension 3"):
        spec.apply(p, jnp.ones(4))
    g, q = gru
    with pytest.raises(ValueError, match="h must have last dimension 5"):
        g.apply(q, jnp.ones(4), jnp.ones(3))
    with pytest.raises(ValueError, match="xs must have shape"):
        g.unroll(q, g.initial_state(), jnp.ones(3))
