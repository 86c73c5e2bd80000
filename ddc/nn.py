r"""Plain-pytree neural networks (no flax): an MLP, a GRU cell with a linear readout, and
pickle-free ``.npz`` (de)serialization of arbitrary pytrees.

Specs are frozen dataclasses (hashable, so they can be static arguments of ``jax.jit``);
parameters are nested dicts/lists of ``jnp`` arrays, so they work with ``jax.grad``, ``jax.vmap``,
``ddc.optim`` and :func:`save`/:func:`load` directly.

Shapes: an MLP maps ``x [..., sizes[0]] -> y [..., sizes[-1]]`` (leading batch dims broadcast);
a GRU maps ``(h [H], x [input_size]) -> (h' [H], y [output_size])`` for one step; use
:meth:`GRU.unroll` (``lax.scan``) for a sequence and ``jax.vmap`` for a batch.
"""
from __future__ import annotations

import json
import os
import stat
import tempfile
from dataclasses import dataclass
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ddc._checks import check_choice, check_positive_int
from ddc._types import Array, PyTree

__all__ = ["ACTIVATIONS", "INITS", "MLP", "GRU", "save", "load", "load_metadata", "count_params",
           "get_activation"]

ACTIVATIONS: dict[str, Callable[[Array], Array]] = {
    "tanh": jnp.tanh,
    "relu": jax.nn.relu,
    "gelu": jax.nn.gelu,
    "silu": jax.nn.silu,
    "identity": lambda x: x,
}

# Weight std for a [fan_in, fan_out] matrix: lecun N(0, 1/fan_in) (LeCun et al. 1998),
# glorot N(0, 2/(fan_in+fan_out)) (Glorot & Bengio 2010), he N(0, 2/fan_in) (He et al. 2015).
INITS = ("lecun", "glorot", "he")


def get_activation(name: str) -> Callable[[Array], Array]:
    """The activation called ``name`` (one of :data:`ACTIVATIONS`); ``ValueError`` otherwise."""
    check_choice("activation", name, ACTIVATIONS)
    return ACTIVATIONS[name]


def _std(init: str, fan_in: int, fan_out: int) -> float:
    if init == "lecun":
        return (1.0 / fan_in) ** 0.5
    if init == "glorot":
        return (2.0 / (fan_in + fan_out)) ** 0.5
    return (2.0 / fan_in) ** 0.5


def _dtype(dtype):
    return jnp.result_type(float) if dtype is None else jnp.dtype(dtype)


def _check_last(name: str, x, size: int, what: str):
    shape = jnp.shape(x)
    if len(shape) == 0 or shape[-1] != size:
        raise ValueError(f"{name} must have last dimension {size} ({what}), got shape {tuple(shape)}")


@dataclass(frozen=True)
class MLP:
    r"""Multilayer perceptron :math:`y = W_L \sigma(\cdots \sigma(W_1 x + b_1)\cdots) + b_L`.

    Args:
      sizes: layer widths ``(in, h_1, ..., out)``, at least two entries.
      activation: hidden activation, one of :data:`ACTIVATIONS`.
      final_activation: activation on the output (default ``"identity"``).
      weight_init: weight init, one of :data:`INITS` (biases are zero).
      out_scale: multiplies the last layer's initial weights (e.g. ``0.1`` for residual models so the
        initial prediction is near zero).
      dtype: parameter dtype (``None``: default float, float64 under ``jax_enable_x64``).

    Params: ``{"layers": [{"w": [n_i, n_{i+1}], "b": [n_{i+1}]}, ...]}``.
    """

    sizes: tuple = (1, 1)
    activation: str = "tanh"
    final_activation: str = "identity"
    weight_init: str = "lecun"
    out_scale: float = 1.0
    dtype: Any = None

    def __post_init__(self):
        sizes = tuple(self.sizes) if isinstance(self.sizes, (list, tuple)) else self.sizes
        if not isinstance(sizes, tuple) or len(sizes) < 2:
            raise ValueError(f"sizes must be a tuple (in, ..., out) with at least 2 entries, got {self.sizes!r}")
        for i, s in enumerate(sizes):
            check_positive_int(f"sizes[{i}]", s)
        object.__setattr__(self, "sizes", tuple(int(s) for s in sizes))
        check_choice("activation", self.activation, ACTIVATIONS)
        check_choice("final_activation", self.final_activation, ACTIVATIONS)
        check_choice("weight_init", self.weight_init, INITS)

    @property
    def in_size(self) -> int:
        return self.sizes[0]

    @property
    def out_size(self) -> int:
        return self.sizes[-1]

    def init(self, key: Array) -> PyTree:
        """Parameters ``{"layers": [...]}`` drawn with ``key``."""
        dt = _dtype(self.dtype)
        keys = jax.random.split(key, len(self.sizes) - 1)
        layers = []
        n = len(self.sizes) - 1
        for i, (k, a, b) in enumerate(zip(keys, self.sizes[:-1], self.sizes[1:])):
            std = _std(self.weight_init, a, b) * (self.out_scale if i == n - 1 else 1.0)
            layers.append({"w": std * jax.random.normal(k, (a, b), dt), "b": jnp.zeros((b,), dt)})
        return {"layers": layers}

    def apply(self, params: PyTree, x: Array) -> Array:
        """``y [..., out] = MLP(x [..., in])``."""
        _check_last("x", x, self.in_size, "MLP input size sizes[0]")
        act = ACTIVATIONS[self.activation]
        layers = params["layers"]
        for i, layer in enumerate(layers):
            x = x @ layer["w"] + layer["b"]
            if i < len(layers) - 1:
                x = act(x)
        return ACTIVATIONS[self.final_activation](x)


@dataclass(frozen=True)
class GRU:
    r"""Gated recurrent unit (Cho et al. 2014, eqs. 5-8) with a linear readout.

    .. math::
        z &= \sigma(W_z x + U_z h + b_z)             &\text{(update gate)}\\
        r &= \sigma(W_r x + U_r h + b_r)             &\text{(reset gate)}\\
        \tilde h &= \tanh(W_h x + U_h (r \odot h) + b_h) \\
        h' &= z \odot h + (1 - z) \odot \tilde h \\
        y &= W_o h' + b_o

    Shapes: ``x [input_size]``, ``h [hidden_size]``, ``y [output_size]``.
    Init: input weights per ``weight_init`` (:data:`INITS`), recurrent weights orthogonal, biases zero,
    readout scaled by ``out_scale``.

    Params: ``{"wx": [in, 3H], "wh": [H, 2H], "uh": [H, H], "b": [3H], "wo": [H, out], "bo": [out]}``
    with gate blocks ordered ``(z, r, h̃)``.
    """

    input_size: int = 1
    hidden_size: int = 1
    output_size: int = 1
    weight_init: str = "lecun"
    out_scale: float = 1.0
    dtype: Any = None

    def __post_init__(self):
        check_positive_int("input_size", self.input_size)
        check_positive_int("hidden_size", self.hidden_size)
        check_positive_int("output_size", self.output_size)
        check_choice("weight_init", self.weight_init, INITS)

    def init(self, key: Array) -> PyTree:
        """Parameters (see the class docstring) drawn with ``key``."""
        dt = _dtype(self.dtype)
        I, H, O = self.input_size, self.hidden_size, self.output_size
        k1, k2, k3, k4 = jax.random.split(key, 4)
        orth = jax.nn.initializers.orthogonal()
        wh = jnp.concatenate([orth(k, (H, H), dt) for k in jax.random.split(k2, 2)], axis=1)
        return {
            "wx": _std(self.weight_init, I, H) * jax.random.normal(k1, (I, 3 * H), dt),
            "wh": wh,
            "uh": orth(k3, (H, H), dt),
            "b": jnp.zeros((3 * H,), dt),
            "wo": self.out_scale * _std(self.weight_init, H, O) * jax.random.normal(k4, (H, O), dt),
            "bo": jnp.zeros((O,), dt),
        }

    def initial_state(self) -> Array:
        """``h0 = 0 [hidden_size]``."""
        return jnp.zeros((self.hidden_size,), _dtype(self.dtype))

    def cell(self, params: PyTree, h: Array, x: Array) -> Array:
        """The recurrence only: ``h' [H]`` (no readout)."""
        H = self.hidden_size
        gx = x @ params["wx"] + params["b"]
        gh = h @ params["wh"]
        z = jax.nn.sigmoid(gx[..., :H] + gh[..., :H])
        r = jax.nn.sigmoid(gx[..., H:2 * H] + gh[..., H:])
        ht = jnp.tanh(gx[..., 2 * H:] + (r * h) @ params["uh"])
        return z * h + (1.0 - z) * ht

    def readout(self, params: PyTree, h: Array) -> Array:
        return h @ params["wo"] + params["bo"]

    def apply(self, params: PyTree, h: Array, x: Array) -> tuple[Array, Array]:
        """One step: ``(h [H], x [in]) -> (h' [H], y [out])``."""
        _check_last("x", x, self.input_size, "GRU input_size")
        _check_last("h", h, self.hidden_size, "GRU hidden_size")
        h = self.cell(params, h, x)
        return h, self.readout(params, h)

    def unroll(self, params: PyTree, h0: Array, xs: Array) -> tuple[Array, Array]:
        """Run over a sequence with ``lax.scan``: ``xs [T, in] -> (h_T [H], ys [T, out])``."""
        if jnp.ndim(xs) != 2:
            raise ValueError(f"xs must have shape [T, {self.input_size}] (vmap for batches), got {jnp.shape(xs)}")
        _check_last("xs", xs, self.input_size, "GRU input_size")
        _check_last("h0", h0, self.hidden_size, "GRU hidden_size")
        return lax.scan(lambda h, x: self.apply(params, h, x), h0, xs)


# --------------------------------------------------------------------------- utilities

def count_params(params: PyTree) -> int:
    """Total number of scalar parameters in the pytree."""
    return int(sum(np.size(l) for l in jax.tree_util.tree_leaves(params)))


# --------------------------------------------------------------------------- save / load

_TREE_KEY = "__tree__"
_META_KEY = "__metadata__"
_FORMAT = "ddc.nn/1"


def _encode(node, leaves: list) -> dict:
    """JSON description of ``node``'s structure; array leaves are appended to ``leaves``."""
    if node is None:
        return {"t": "none"}
    if isinstance(node, dict):
        keys = list(node.keys())
        for k in keys:
            if not isinstance(k, (str, int)) or isinstance(k, bool):
                raise ValueError(f"params dict keys must be str or int to be saved, got {k!r}")
        return {"t": "dict", "k": [[type(k).__name__, k] for k in keys], "v": [_encode(node[k], leaves) for k in keys]}
    if isinstance(node, tuple) and hasattr(node, "_fields"):
        return {"t": "namedtuple", "name": type(node).__name__, "f": list(node._fields),
                "v": [_encode(v, leaves) for v in node]}
    if isinstance(node, (list, tuple)):
        return {"t": type(node).__name__, "v": [_encode(v, leaves) for v in node]}
    if isinstance(node, str):
        return {"t": "str", "v": node}
    if isinstance(node, (bool, int, float)) and not isinstance(node, np.generic):
        return {"t": "py", "kind": type(node).__name__, "v": node}  # json writes NaN/Infinity and reads them back
    if hasattr(node, "dtype") and hasattr(node, "shape"):
        if jnp.issubdtype(node.dtype, jax.dtypes.prng_key):
            raise ValueError("typed PRNG keys cannot be saved; store jax.random.key_data(key) instead")
        arr = np.asarray(node)
        i = len(leaves)
        dt = arr.dtype
        if dt.kind == "V" or dt.kind == "O":
            if dt.kind == "O":
                raise ValueError("object arrays cannot be saved without pickle")
            # ml_dtypes (bfloat16, float8...) are not native numpy: store the raw bits.
            leaves.append(np.ascontiguousarray(arr).view(f"u{dt.itemsize}"))
            return {"t": "array", "i": i, "dtype": dt.name, "raw": True}
        leaves.append(arr)
        return {"t": "array", "i": i, "dtype": dt.str}
    raise ValueError(f"cannot save a leaf of type {type(node).__name__}; expected arrays, dict/list/tuple, "
                     "None, str or Python scalars")


def _decode(spec: dict, files) -> Any:
    t = spec["t"]
    if t == "none":
        return None
    if t == "dict":
        return {(int(k) if kt == "int" else k): _decode(v, files) for (kt, k), v in zip(spec["k"], spec["v"])}
    if t == "list":
        return [_decode(v, files) for v in spec["v"]]
    if t == "tuple":
        return tuple(_decode(v, files) for v in spec["v"])
    if t == "namedtuple":
        from collections import namedtuple
        cls = namedtuple(spec["name"], spec["f"])
        return cls(*[_decode(v, files) for v in spec["v"]])
    if t == "str":
        return spec["v"]
    if t == "py":
        kind, v = spec["kind"], spec["v"]
        return {"bool": bool, "int": int, "float": float}[kind](v)
    if t == "array":
        a = files[f"leaf_{spec['i']}"]
        if spec.get("raw"):
            a = a.view(jnp.dtype(spec["dtype"]))
        elif a.dtype.str != spec["dtype"]:
            a = a.astype(np.dtype(spec["dtype"]))
        return a
    raise ValueError(f"unknown node type {t!r} in saved tree (file written by a newer ddc?)")


def _umask() -> int:
    """The process umask, read without setting it: ``os.umask`` can only be read by setting it,
    and a file another thread creates in between would get the temporary mask."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    return _UMASK_AT_IMPORT


_UMASK_AT_IMPORT = os.umask(0o022)
os.umask(_UMASK_AT_IMPORT)


def save(path, params: PyTree, *, metadata: dict | None = None) -> None:
    """Write ``params`` (nested dict/list/tuple/NamedTuple of arrays, ``None``, str, Python scalars)
    to ``path`` as ``.npz`` with no pickle.

    Each array leaf is stored as ``leaf_<i>``; the tree structure (container types, dict keys in
    insertion order, dtypes) is a JSON string in ``__tree__``. ``metadata`` (JSON-serializable) is
    stored alongside and read back by :func:`load_metadata`. The file is written atomically (temp file
    + rename), so a crash mid-write never leaves a truncated checkpoint; it gets the mode of the file it
    replaces, or of a new file under the process umask. ``path`` is used verbatim
    (no ``.npz`` is appended).
    """
    leaves: list = []
    tree = _encode(params, leaves)
    arrays = {f"leaf_{i}": a for i, a in enumerate(leaves)}
    arrays[_TREE_KEY] = np.array(json.dumps({"format": _FORMAT, "tree": tree}))
    if metadata is not None:
        try:
            arrays[_META_KEY] = np.array(json.dumps(metadata))
        except TypeError as e:
            raise ValueError(f"metadata must be JSON-serializable: {e}") from None
    path = os.fspath(path)
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    # mkstemp creates the file 0600; give it the mode that open() would (or the replaced file's),
    # so a checkpoint is as readable as the results written beside it
    mode = stat.S_IMODE(os.stat(path).st_mode) if os.path.exists(path) else 0o666 & ~_umask()
    fd, tmp = tempfile.mkstemp(dir=d, prefix=".tmp_", suffix=".npz")
    try:
        if hasattr(os, "fchmod"):  # POSIX
            os.fchmod(fd, mode)
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **arrays)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def _open(path):
    path = os.fspath(path)
    if not os.path.exists(path):
        raise FileNotFoundError(f"path={path!r} does not exist")
    return np.load(path, allow_pickle=False)


def load(path, like: PyTree | None = None) -> PyTree:
    """Read a pytree written by :func:`save` (``allow_pickle=False``); arrays come back as numpy
    arrays with their saved dtype and shape.

    If ``like`` is given, the leaves are put into ``like``'s tree structure (so NamedTuple classes such
    as optimizer states come back as the real classes) after checking that the leaf count and each
    leaf's shape match. Without ``like``, NamedTuples come back as look-alike namedtuples.
    """
    with _open(path) as files:
        if _TREE_KEY not in files:
            raise ValueError(f"path={os.fspath(path)!r} is not a ddc.nn.save file (no {_TREE_KEY} entry)")
        header = json.loads(str(files[_TREE_KEY][()]))
        tree = _decode(header["tree"], files)
    if like is None:
        return tree
    got = jax.tree_util.tree_leaves(tree)
    want, treedef = jax.tree_util.tree_flatten(like)
    if len(got) != len(want):
        raise ValueError(f"saved tree at {os.fspath(path)!r} has {len(got)} leaves, `like` has {len(want)}")
    for i, (g, w) in enumerate(zip(got, want)):
        if np.shape(g) != np.shape(w):
            raise ValueError(f"leaf {i} of the saved tree has shape {np.shape(g)}, `like` has {np.shape(w)}")
    return jax.tree_util.tree_unflatten(treedef, got)


def load_metadata(path) -> dict | None:
    """The ``metadata`` dict stored by :func:`save` (``None`` if there was none)."""
    with _open(path) as files:
        if _META_KEY not in files:
            return None
        return json.loads(str(files[_META_KEY][()]))
