r"""Scale the batch axis over every local (or global) device with JAX's own sharding.

Everything batched in ddc is ``vmap`` over a leading axis ``B``. This module splits that axis over
a 1-D device mesh, :math:`B = n \cdot b`, so each of the ``n`` devices runs ``b`` problems, and
lets XLA do the rest: one jitted program per call, no Python loop over devices or chunks, no
threads, no host round trip inside the computation. It uses only ``jax.sharding``
(``Mesh``, ``NamedSharding``, ``PartitionSpec``), ``jax.shard_map``, ``jax.lax.psum``/``pmean`` and
``jax.distributed``. The same code runs on one device (a mesh of size 1).

Building blocks (generic, reused by every batched workload)
------------------------------------------------------------
* :func:`batch_mesh` — a 1-D :class:`jax.sharding.Mesh` named ``"batch"``.
* :func:`shard_batch` / :func:`replicate` / :func:`unpad` — place a pytree with its leading axis
  split (``PartitionSpec(axis)``) or copied (``PartitionSpec()``) over the mesh.
  :func:`shard_batch` pads the leading axis to a multiple of the device count by repeating the
  last row (a valid example, so padded lanes never produce NaN), and returns the padding ``p``;
  ``unpad(out, p)`` drops the last ``p`` rows of every leaf.
* :func:`sharded_vmap` — ``vmap(fn)`` run with the batch split over the mesh, either by
  ``jit`` with input/output shardings (``method="jit"``, XLA's SPMD partitioner splits the batch)
  or by ``shard_map`` (``method="shard_map"``: each device runs ``vmap(fn)`` on its own ``b``
  rows; a ``lax.while_loop`` inside then stops per device, not when the slowest of all ``B``
  problems is done). Optionally one PRNG key is split into per-example keys
  :math:`k_i = \mathrm{split}(k, B)_i`, independent of the device count.
* :func:`batch_reduce` — :math:`\sum_{i<B} g(a_i)` (or the mean) with the batch sharded, a local
  sum per device and one ``psum``; padded rows are masked out. (Gauss-Newton normal equations
  :math:`\sum_w J_w^\top J_w` of the gap fits are this form.)
* :func:`data_parallel_train_step` — one optimizer step with the batch sharded and the
  parameters replicated: per-device gradient, ``lax.pmean`` all-reduce, identical update on
  every device.

Workloads
---------
* :func:`solve_many_sharded` (:func:`shooting_solve_many`, :func:`ddp_solve_many`) — the same
  arguments as ``ddc.shooting.solve_many`` / ``ddc.ddp.solve_many`` (iLQR, DDP, BoxDDP, RDDP)
  plus ``mesh``; results equal the single-device ones (same per-problem PRNG keys).
* :func:`rollout_many` — batched ``ddc.rollout.rollout`` of any dynamics (pure JAX or
  ``ddc.dynamics.from_env`` MJX environments).
* :func:`train_data_parallel` — ``ddc.models.train`` with data parallelism: the same sampled
  global batch as the single-device loop, split over devices, gradients all-reduced.

Several hosts: call :func:`initialize_distributed` first in every process, then build
``batch_mesh()`` (it spans ``jax.devices()``, all processes' devices). See ``docs/parallel.md``.

Padding and shapes
------------------
Sharding needs ``B`` divisible by the device count ``n`` (uneven shardings are not supported by
``jit``). The wrappers pad to :math:`B' = n\lceil B/n\rceil` and, by default, return outputs trimmed
back to ``B``. A trimmed output of a padded batch is no longer evenly shardable, so XLA keeps it
replicated (a device-side copy, never a host one); choose ``B`` a multiple of ``n`` (or use
``ShardedFn.padded``) to keep results sharded for the next sharded call.
"""
from __future__ import annotations

import os
from functools import partial
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

from ddc import optim
from ddc._checks import check_choice, check_finite, check_positive_int
from ddc._types import Array, PyTree, Status

__all__ = [
    "batch_mesh", "n_shards", "batch_sharding", "replicated_sharding",
    "shard_batch", "replicate", "unpad", "to_host",
    "ShardedFn", "sharded_vmap", "batch_reduce",
    "solve_many_sharded", "shooting_solve_many", "ddp_solve_many", "rollout_many",
    "data_parallel_train_step", "train_data_parallel",
    "initialize_distributed", "device_info",
]

METHODS = ("jit", "shard_map")
DEFAULT_AXIS = "batch"


# =========================================================================== mesh and placement

def batch_mesh(devices=None, axis: str = DEFAULT_AXIS) -> Mesh:
    """A 1-D mesh ``Mesh(devices, (axis,))`` over which the batch axis is split.

    Args:
      devices: ``None`` for every device of every process (``jax.devices()``); an int ``n`` for
        the first ``n`` of them (scaling studies); or a sequence of ``jax.Device``.
      axis: the mesh axis name used in every ``PartitionSpec`` of this module.
    """
    if not isinstance(axis, str) or not axis:
        raise ValueError(f"axis must be a non-empty string, got {axis!r}")
    all_devs = jax.devices()
    if devices is None:
        devs = list(all_devs)
    elif isinstance(devices, (int, np.integer)) and not isinstance(devices, bool):
        if not 1 <= int(devices) <= len(all_devs):
            raise ValueError(f"devices={devices} must be between 1 and the {len(all_devs)} available device(s)")
        devs = list(all_devs[: int(devices)])
    else:
        devs = list(devices)
        if not devs:
            raise ValueError("devices must not be empty")
        if not all(isinstance(d, jax.Device) for d in devs):
            raise ValueError(f"devices must be jax.Device objects, an int, or None; got {devices!r}")
        if len(set(devs)) != len(devs):
            raise ValueError(f"devices contains duplicates: {devs}")
    return Mesh(np.array(devs, dtype=object), (axis,))


_DEFAULT_MESH: dict = {}


def _mesh(mesh: Mesh | None, axis: str) -> Mesh:
    if mesh is None:
        key = (axis, tuple(jax.devices()))
        if key not in _DEFAULT_MESH:
            _DEFAULT_MESH[key] = batch_mesh(None, axis)
        return _DEFAULT_MESH[key]
    if not isinstance(mesh, Mesh):
        raise ValueError(f"mesh must be a jax.sharding.Mesh (see batch_mesh), got {type(mesh).__name__}")
    if axis not in mesh.axis_names:
        raise ValueError(f"axis={axis!r} is not an axis of the mesh, whose axes are {mesh.axis_names}")
    return mesh


def n_shards(mesh: Mesh | None = None, axis: str = DEFAULT_AXIS) -> int:
    """Number of devices along ``axis`` (the factor the batch must be a multiple of)."""
    return int(_mesh(mesh, axis).shape[axis])


def batch_sharding(mesh: Mesh | None = None, axis: str = DEFAULT_AXIS) -> NamedSharding:
    """``NamedSharding(mesh, P(axis))``: leading axis split over the mesh."""
    return NamedSharding(_mesh(mesh, axis), P(axis))


def replicated_sharding(mesh: Mesh | None = None, axis: str = DEFAULT_AXIS) -> NamedSharding:
    """``NamedSharding(mesh, P())``: a full copy on every device of the mesh."""
    return NamedSharding(_mesh(mesh, axis), P())


def _is_host(x) -> bool:
    return not isinstance(x, jax.Array)


def _put(x, sharding: NamedSharding):
    """Place one leaf; host data that must span several processes is cut per device."""
    if isinstance(x, jax.Array) and x.sharding == sharding:
        return x
    if jax.process_count() > 1 and not sharding.is_fully_addressable and (
            _is_host(x) or x.is_fully_addressable):
        # Several processes: this process's data (the same global value everywhere) is cut into
        # the rows of its own devices; nothing is sent between processes.
        a = np.asarray(x)
        return jax.make_array_from_callback(a.shape, sharding, lambda idx: a[idx])
    return jax.device_put(x, sharding)


def _leading(x) -> int:
    shp = np.shape(x)
    if not shp:
        raise ValueError("a batched leaf is a scalar; batched leaves need a leading axis")
    return int(shp[0])


def _pad_leaf(x, pad: int):
    if pad == 0:
        return x
    if _is_host(x):
        a = np.asarray(x)
        return np.concatenate([a, np.repeat(a[-1:], pad, axis=0)], axis=0)
    return jnp.concatenate([x, jnp.repeat(x[-1:], pad, axis=0)], axis=0)


def _batch_size(named_leaves: list[tuple[str, Any]], what: str) -> int:
    sizes = {}
    for name, leaf in named_leaves:
        try:
            sizes[name] = _leading(leaf)
        except ValueError:
            raise ValueError(f"{what}: batched leaf {name} is a scalar (shape ()); batched leaves need a "
                             f"leading batch axis") from None
    if not sizes:
        raise ValueError(f"{what}: nothing is batched (no leaf has a batch axis)")
    if len(set(sizes.values())) != 1:
        raise ValueError(f"{what}: batched leaves disagree on the leading (batch) size: {sizes}")
    B = next(iter(sizes.values()))
    if B == 0:
        raise ValueError(f"{what}: the batch is empty (leading size 0)")
    return B


def _named_leaves(tree, prefix: str) -> list[tuple[str, Any]]:
    flat, _ = jax.tree_util.tree_flatten_with_path(tree)
    return [(prefix + jax.tree_util.keystr(p), l) for p, l in flat]


def shard_batch(tree: PyTree, mesh: Mesh | None = None, axis: str = DEFAULT_AXIS, *,
                pad: bool = True) -> tuple[PyTree, int]:
    r"""Split the leading axis of every leaf of ``tree`` over the mesh.

    Every leaf must have the same leading size ``B``. With ``pad=True`` it is padded to
    :math:`B' = n\lceil B/n\rceil` (``n`` = :func:`n_shards`) by repeating the last row;
    with ``pad=False`` a ``B`` not divisible by ``n`` raises ``ValueError``.

    Returns:
      ``(sharded_tree, p)`` with ``p = B' - B`` rows of padding; ``unpad(result, p)`` removes them
      from anything computed row by row from ``sharded_tree``.

    Host (numpy) leaves are padded on the host and copied straight to their devices; device
    arrays are padded on device. Leaves already placed with this sharding are returned as they
    are (no copy). With several processes, host leaves must hold the same global batch in every
    process; each process places only its own devices' rows.
    """
    m = _mesh(mesh, axis)
    n = int(m.shape[axis])
    B = _batch_size(_named_leaves(tree, "tree"), "shard_batch")
    p = (-B) % n
    if p and not pad:
        raise ValueError(f"shard_batch: the batch size {B} is not a multiple of the {n} device(s) of mesh axis "
                         f"{axis!r}; use a batch of {B + p} (or pad=True)")
    sh = NamedSharding(m, P(axis))
    return jax.tree_util.tree_map(lambda l: _put(_pad_leaf(l, p), sh), tree), p


def replicate(tree: PyTree, mesh: Mesh | None = None, axis: str = DEFAULT_AXIS) -> PyTree:
    """A full copy of every leaf on every device of the mesh (``PartitionSpec()``)."""
    sh = NamedSharding(_mesh(mesh, axis), P())
    return jax.tree_util.tree_map(lambda l: _put(l, sh), tree)


@partial(jax.jit, static_argnums=1)
def _trim(tree, n):
    return jax.tree_util.tree_map(lambda l: l[:n], tree)


def unpad(tree: PyTree, pad: int) -> PyTree:
    """Drop the last ``pad`` rows of every leaf (undo :func:`shard_batch` padding), on device."""
    if isinstance(pad, bool) or not isinstance(pad, (int, np.integer)) or pad < 0:
        raise ValueError(f"pad must be a non-negative int (from shard_batch), got {pad!r}")
    if pad == 0:
        return tree
    leaves = jax.tree_util.tree_leaves(tree)
    if not leaves:
        return tree
    B = _leading(leaves[0])
    if pad > B:
        raise ValueError(f"pad={pad} exceeds the leading size {B}")
    return _trim(tree, B - int(pad))


def to_host(tree: PyTree) -> PyTree:
    """numpy copies of a (possibly multi-process) sharded result: ``jax.device_get`` on one
    process, ``multihost_utils.process_allgather`` (the full global array in every process) on
    several."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils
        return multihost_utils.process_allgather(tree, tiled=True)
    return jax.device_get(tree)


# =========================================================================== sharded vmap

def _check_axes_leaf(a, where):
    if a is None or (isinstance(a, (int, np.integer)) and not isinstance(a, bool) and int(a) == 0):
        return
    raise ValueError(f"{where}: in_axes entries must be 0 (batched on the leading axis) or None (shared), "
                     f"got {a!r}")


def _norm_in_axes(in_axes, nargs: int) -> tuple:
    if in_axes is None or isinstance(in_axes, (int, np.integer)):
        _check_axes_leaf(in_axes, "in_axes")
        return (in_axes,) * nargs
    if isinstance(in_axes, list):
        in_axes = tuple(in_axes)
    if not isinstance(in_axes, tuple) or len(in_axes) != nargs:
        raise ValueError(f"in_axes must be 0, None, or a tuple with one entry (pytree prefix) per positional "
                         f"argument ({nargs}), got {in_axes!r}")
    for i, a in enumerate(in_axes):
        for leaf in jax.tree_util.tree_leaves(a, is_leaf=lambda x: x is None):
            _check_axes_leaf(leaf, f"in_axes[{i}]")
    return in_axes


def _is_none(x):
    return x is None


def _pair_prefix(prefix, tree, where):
    """[(axis, subtree)] for every leaf of the ``prefix`` (an in_axes tree) and the matching subtree."""
    out = []
    try:
        jax.tree_util.tree_map(lambda a, sub: out.append((a, sub)), prefix, tree, is_leaf=_is_none)
    except ValueError as e:
        raise ValueError(f"{where}: in_axes {prefix!r} is not a pytree prefix of the argument: {e}") from None
    return out


def _map_prefix(fn, prefix, tree):
    """``tree`` with ``fn(axis, leaf)`` applied to every leaf, ``axis`` from the in_axes prefix."""
    return jax.tree_util.tree_map(lambda a, sub: jax.tree_util.tree_map(lambda l: fn(a, l), sub),
                                  prefix, tree, is_leaf=_is_none)


def _axes_key(axes):
    leaves, treedef = jax.tree_util.tree_flatten(axes, is_leaf=_is_none)
    return treedef, tuple(leaves)


def _specs(prefix, axis):
    return jax.tree_util.tree_map(lambda a: P() if a is None else P(axis), prefix, is_leaf=_is_none)


def _example_keys(key, B: int, Bp: int):
    """``split(key, B)`` padded to ``Bp`` rows: example ``i`` gets the same key on any mesh."""
    keys = jax.random.split(key, B)
    if Bp > B:
        keys = jnp.concatenate([keys, jnp.repeat(keys[-1:], Bp - B, axis=0)], axis=0)
    return keys


class ShardedFn:
    """``vmap(fn, in_axes)`` with the batch split over a mesh (see :func:`sharded_vmap`).

    ``f(*args, key=None)`` pads, places, runs one jitted program and returns outputs trimmed to
    ``B`` rows; ``f.padded(*args, key=None)`` returns ``(sharded_padded_outputs, pad)`` instead;
    ``f.lower(*args, key=None)`` returns the ``jax.stages.Lowered`` program (for HLO checks).
    """

    def __init__(self, fn: Callable, mesh: Mesh | None, in_axes, axis: str, method: str,
                 per_example_key: bool, nargs: int | None):
        if not callable(fn):
            raise ValueError(f"fn must be callable, got {fn!r}")
        check_choice("method", method, METHODS)
        self.fn = fn
        self.axis = axis
        self.mesh = _mesh(mesh, axis)
        self.method = method
        self.per_example_key = bool(per_example_key)
        self._raw_axes = in_axes
        self._nargs = nargs
        self._jitted: dict = {}

    @property
    def n_shards(self) -> int:
        return int(self.mesh.shape[self.axis])

    def _axes(self, nargs):
        return _norm_in_axes(self._raw_axes, nargs)

    def _build(self, axes: tuple):
        fn, axis, mesh, keyed, n = self.fn, self.axis, self.mesh, self.per_example_key, self.n_shards
        v = jax.vmap(fn, in_axes=((0,) if keyed else ()) + axes)

        def call_keys(keys, args):
            return v(keys, *args) if keyed else v(*args)

        if self.method == "jit":
            def run(B, Bp, key, *args):
                return call_keys(_example_keys(key, B, Bp) if keyed else None, args)

            return jax.jit(run, static_argnums=(0, 1), out_shardings=NamedSharding(mesh, P(axis)))

        specs = tuple(_specs(a, axis) for a in axes)

        def run_sm(B, Bp, key, *args):
            def local(key, *args):
                keys = None
                if keyed:
                    b = Bp // n
                    keys = lax.dynamic_slice_in_dim(_example_keys(key, B, Bp), lax.axis_index(axis) * b, b)
                return call_keys(keys, args)

            # check_vma=False: solver code (lax.cond/while over mixed batched and shared values) is not
            # written with shard_map's varying-axis types; every output is per-device data anyway.
            return jax.shard_map(local, mesh=mesh, in_specs=(P(),) + specs, out_specs=P(axis),
                                 check_vma=False)(key, *args)

        return jax.jit(run_sm, static_argnums=(0, 1))

    def _prepare(self, args, key, batch_size):
        if self._nargs is not None and len(args) != self._nargs:
            raise ValueError(f"expected {self._nargs} positional argument(s), got {len(args)}")
        axes = self._axes(len(args))
        batched = []
        for i, (a, arg) in enumerate(zip(axes, args)):
            for ax, sub in _pair_prefix(a, arg, f"argument {i}"):
                if ax is not None:
                    batched += _named_leaves(sub, f"args[{i}]")
        if batched:
            B = _batch_size(batched, "sharded_vmap")
            if batch_size is not None and batch_size != B:
                raise ValueError(f"batch_size={batch_size} disagrees with the batched arguments' leading size {B}")
        elif batch_size is not None and self.per_example_key:  # only the per-example keys are batched
            check_positive_int("batch_size", batch_size)
            B = int(batch_size)
        else:
            raise ValueError("sharded_vmap: no argument is batched; batch some with in_axes=0 (or, with "
                             "per_example_key=True, pass batch_size)")
        if self.per_example_key and key is None:
            raise ValueError("key (one jax PRNG key, split into one key per example) is required: this "
                             "function was built with per_example_key=True")
        if not self.per_example_key and key is not None:
            raise ValueError("key was given but the function was built with per_example_key=False")
        n = self.n_shards
        pad = (-B) % n
        bs, rs = NamedSharding(self.mesh, P(self.axis)), NamedSharding(self.mesh, P())
        placed = tuple(_map_prefix(lambda ax, l: _put(_pad_leaf(l, pad), bs) if ax is not None else _put(l, rs),
                                   a, arg) for a, arg in zip(axes, args))
        k = _put(key, rs) if key is not None else None
        ck = _axes_key(axes)
        if ck not in self._jitted:
            self._jitted[ck] = self._build(axes)
        return self._jitted[ck], B, B + pad, k, placed, pad

    def padded(self, *args, key=None, batch_size: int | None = None):
        """``(outputs with B' = B + pad rows, sharded P(axis)), pad)``."""
        f, B, Bp, k, placed, pad = self._prepare(args, key, batch_size)
        return f(B, Bp, k, *placed), pad

    def __call__(self, *args, key=None, batch_size: int | None = None):
        out, pad = self.padded(*args, key=key, batch_size=batch_size)
        return unpad(out, pad)

    def lower(self, *args, key=None, batch_size: int | None = None):
        f, B, Bp, k, placed, _ = self._prepare(args, key, batch_size)
        return f.lower(B, Bp, k, *placed)


def sharded_vmap(fn: Callable, mesh: Mesh | None = None, in_axes=0, *, axis: str = DEFAULT_AXIS,
                 method: str = "jit", per_example_key: bool = False, nargs: int | None = None) -> ShardedFn:
    r"""``vmap(fn, in_axes)`` with its batch axis split over ``mesh``, as one jitted program.

    Args:
      fn: the per-example function (unbatched arguments and results).
      mesh: from :func:`batch_mesh`; ``None`` = all devices.
      in_axes: ``0`` (every argument batched on its leading axis), ``None`` (shared), or a tuple
        with one pytree prefix of ``0``/``None`` per positional argument (like ``jax.vmap``; only
        the leading axis can be batched). Batched leaves are split over the mesh
        (``PartitionSpec(axis)``); shared ones are replicated (``PartitionSpec()``).
      axis: mesh axis name.
      method: ``"jit"``: ``jit(vmap(fn))`` on inputs placed with their shardings and
        ``out_shardings = P(axis)``; XLA partitions the batch (a ``while_loop`` predicate over the
        batch becomes a per-iteration all-reduce, so all devices iterate until the slowest example
        anywhere is done). ``"shard_map"``: ``shard_map(vmap(fn))``; each device runs its own
        ``b = B'/n`` examples independently (no collective at all).
      per_example_key: call as ``f(*args, key=k)``; ``fn`` then receives ``fn(k_i, *args_i)`` with
        :math:`k_i = \mathrm{split}(k, B)_i` — the same keys as ``vmap`` over ``split(k, B)`` on one
        device, whatever the device count or padding.
      nargs: optional expected number of positional arguments (clearer errors).

    Returns:
      a :class:`ShardedFn`. Results have a leading axis ``B``; they stay sharded ``P(axis)`` when
      ``B`` is a multiple of the device count (see the module docstring on padding).
    """
    return ShardedFn(fn, mesh, in_axes, axis, method, per_example_key, nargs)


def batch_reduce(fn: Callable, mesh: Mesh | None = None, in_axes=0, *, reduce: str = "sum",
                 axis: str = DEFAULT_AXIS) -> Callable:
    r"""``g(*args) = \sum_{i<B} fn(args_i)`` (``reduce="mean"``: divided by ``B``), batch sharded.

    Each device sums ``fn`` over its rows (padded rows masked to zero) and one ``lax.psum`` adds
    the partial sums; the result (any pytree of arrays, e.g. ``(JᵀJ, Jᵀr, Σr²)`` of a
    Gauss-Newton step) is replicated on every device. ``in_axes`` as in :func:`sharded_vmap`.
    """
    check_choice("reduce", reduce, ("sum", "mean"))
    m = _mesh(mesh, axis)

    def masked(mask_i, *args_i):
        out = fn(*args_i)
        return jax.tree_util.tree_map(lambda o: jnp.where(mask_i, o, jnp.zeros_like(o)), out)

    built: dict = {}

    def call(*args):
        axes = _norm_in_axes(in_axes, len(args))
        batched = []
        for i, (a, arg) in enumerate(zip(axes, args)):
            for ax, sub in _pair_prefix(a, arg, f"argument {i}"):
                if ax is not None:
                    batched += _named_leaves(sub, f"args[{i}]")
        B = _batch_size(batched, "batch_reduce")
        n = int(m.shape[axis])
        pad = (-B) % n
        mask = np.arange(B + pad) < B
        bs, rs = NamedSharding(m, P(axis)), NamedSharding(m, P())
        placed = tuple(_map_prefix(lambda ax, l: _put(_pad_leaf(l, pad), bs) if ax is not None else _put(l, rs),
                                   a, arg) for a, arg in zip(axes, args))
        ck = _axes_key(axes)
        if ck not in built:
            specs = tuple(_specs(a, axis) for a in axes)
            v = jax.vmap(masked, in_axes=(0,) + axes)

            def local(B, mask, *a):
                s = jax.tree_util.tree_map(lambda o: jnp.sum(o, axis=0), v(mask, *a))
                s = lax.psum(s, axis)
                return jax.tree_util.tree_map(lambda o: o / B, s) if reduce == "mean" else s

            built[ck] = jax.jit(lambda B, mask, *a: jax.shard_map(
                partial(local, B), mesh=m, in_specs=(P(axis),) + specs, out_specs=P(), check_vma=False)(mask, *a),
                static_argnums=0)
        return built[ck](B, _put(mask, bs), *placed)

    return call


# =========================================================================== solvers

_CACHE: dict = {}


def _cached(key, make):
    try:
        hash(key)
    except TypeError:
        return make()
    if key not in _CACHE:
        _CACHE[key] = make()
    return _CACHE[key]


def _host_finite(name, tree):
    for path, leaf in jax.tree_util.tree_flatten_with_path(tree)[0]:
        if _is_host(leaf):
            check_finite(name + jax.tree_util.keystr(path), leaf)


_SHOOT_FIELDS = ("x0", "params", "cost_params", "u_low", "u_high")


def _shooting_axes(in_axes) -> tuple:
    if in_axes is None:
        in_axes = ("x0",)
    if isinstance(in_axes, str):
        in_axes = (in_axes,)
    items = dict(in_axes) if isinstance(in_axes, dict) else {n: 0 for n in in_axes}
    bad = [n for n in items if n not in _SHOOT_FIELDS]
    if bad:
        raise ValueError(f"in_axes names unknown problem fields {bad}; expected some of {_SHOOT_FIELDS}")
    for n, a in items.items():
        _check_axes_leaf(a, f"in_axes[{n!r}]")
    return tuple((n, items.get(n)) for n in _SHOOT_FIELDS)


def _shooting_one(dynamics, cost, residual, config, keyed, *args):
    from ddc import shooting
    if keyed:
        key, fields, U0 = args
    else:
        (fields, U0), key = args, None
    p = shooting.Problem(dynamics, cost, residual=residual, **fields)
    return shooting.solve(p, U0, config, key)


def shooting_solve_many(problem, U0, config=None, key=None, in_axes=("x0",), *, mesh: Mesh | None = None,
                        axis: str = DEFAULT_AXIS, method: str = "jit"):
    """``ddc.shooting.solve_many`` with the problem batch split over ``mesh``.

    Same arguments and result (:class:`ddc.shooting.ShootingResult`, leading axis ``B``) as
    ``ddc.shooting.solve_many``; each problem runs ``ddc.shooting.solve`` with the same restart key
    ``split(key, B)[i]``, so results equal the single-device ones.
    """
    from ddc import shooting
    if config is None:
        config = shooting.ShootingConfig()
    if not isinstance(problem, shooting.Problem):
        raise ValueError(f"problem must be a ddc.shooting.Problem, got {type(problem).__name__}")
    if not isinstance(config, shooting.ShootingConfig):
        raise ValueError(f"config must be a ShootingConfig, got {type(config).__name__}")
    axes = _shooting_axes(in_axes)
    fields = {n: getattr(problem, n) for n in _SHOOT_FIELDS}
    f_axes = {n: a for n, a in axes}
    u_axis = 0 if np.ndim(U0) == 3 else None
    if np.ndim(U0) not in (2, 3):
        raise ValueError(f"U0 must be [T, nu] (shared) or [B, T, nu], got shape {np.shape(U0)}")
    keyed = config.restarts > 1
    if keyed and key is None:
        raise ValueError(f"key (a jax.random key) is required when config.restarts={config.restarts} > 1")
    _host_finite("problem.x0", problem.x0)
    _host_finite("U0", U0)
    m = _mesh(mesh, axis)
    sfn = _cached(("shooting", problem.dynamics, problem.cost, problem.residual, config, axes, u_axis, m, axis,
                   method),
                  lambda: sharded_vmap(partial(_shooting_one, problem.dynamics, problem.cost, problem.residual,
                                               config, keyed), m, (f_axes, u_axis), axis=axis, method=method,
                                       per_example_key=keyed))
    return sfn(fields, jnp.asarray(U0, jnp.result_type(U0, float)) if not _is_host(U0) else np.asarray(U0, float),
               key=key if keyed else None)


def _ddp_one(problem, config, key, data, U0):
    from ddc import ddp
    return ddp.solve(problem, data, U0, config, key)


def ddp_solve_many(problem, data, U0, config=None, key=None, *, batch_params: bool = True,
                   mesh: Mesh | None = None, axis: str = DEFAULT_AXIS, method: str = "jit"):
    """``ddc.ddp.solve_many`` (iLQR / DDP / BoxDDP / RDDP) with the batch split over ``mesh``.

    Same arguments and result (:class:`ddc.ddp.DDPResult`, leading axis ``B``): ``data.x0
    [B, nx]``; ``data.params`` batched on every leaf if ``batch_params``; bounds ``[B, T, nu]``
    batched, lower-rank bounds shared; ``U0 [B, T, nu]`` or ``[T, nu]``. Problem ``i`` gets the
    key ``split(key, B)[i]`` (default ``key = PRNGKey(0)``), exactly as in ``ddp.solve_many``.
    ``method="shard_map"`` lets each device stop its ``while_loop`` when its own problems are done.
    """
    from ddc import ddp
    if config is None:
        config = ddp.DDPConfig()
    if not isinstance(problem, ddp.Problem):
        raise TypeError(f"problem must be a ddc.ddp.Problem, got {type(problem).__name__}")
    if not isinstance(config, ddp.DDPConfig):
        raise TypeError(f"config must be a ddc.ddp.DDPConfig, got {type(config).__name__}")
    if not isinstance(data, ddp.ProblemData):
        raise TypeError(f"data must be a ddc.ddp.ProblemData, got {type(data).__name__}")
    if np.ndim(data.x0) != 2:
        raise ValueError(f"data.x0 must be [B, nx] for a batched solve, got shape {np.shape(data.x0)}")
    if np.ndim(U0) not in (2, 3):
        raise ValueError(f"U0 must be [T, nu] (shared) or [B, T, nu], got shape {np.shape(U0)}")
    if (data.u_lower is None) != (data.u_upper is None):
        raise ValueError("data.u_lower and data.u_upper must be given together (use ±inf for an open side)")
    b_bounds = data.u_lower is not None and np.ndim(data.u_lower) == 3
    if data.u_lower is not None and (np.ndim(data.u_lower) == 3) != (np.ndim(data.u_upper) == 3):
        raise ValueError("data.u_lower and data.u_upper must both be batched [B, T, nu] or both shared")
    axes = ddp.ProblemData(0, 0 if batch_params else None, 0 if b_bounds else None, 0 if b_bounds else None)
    u_axis = 0 if np.ndim(U0) == 3 else None
    _host_finite("data.x0", data.x0)
    _host_finite("U0", U0)
    key = jax.random.PRNGKey(0) if key is None else key
    m = _mesh(mesh, axis)
    sfn = _cached(("ddp", problem, config, axes, u_axis, m, axis, method),
                  lambda: sharded_vmap(partial(_ddp_one, problem, config), m, (axes, u_axis), axis=axis,
                                       method=method, per_example_key=True))
    return sfn(data, U0, key=key)


def solve_many_sharded(problem, *args, mesh: Mesh | None = None, axis: str = DEFAULT_AXIS, method: str = "jit",
                       **kwargs):
    """Dispatch on the problem type: :func:`shooting_solve_many` for a ``ddc.shooting.Problem``
    (``problem, U0, config, key, in_axes``), :func:`ddp_solve_many` for a ``ddc.ddp.Problem``
    (``problem, data, U0, config, key, batch_params=``)."""
    from ddc import ddp, shooting
    if isinstance(problem, shooting.Problem):
        return shooting_solve_many(problem, *args, mesh=mesh, axis=axis, method=method, **kwargs)
    if isinstance(problem, ddp.Problem):
        return ddp_solve_many(problem, *args, mesh=mesh, axis=axis, method=method, **kwargs)
    raise TypeError(f"problem must be a ddc.shooting.Problem or a ddc.ddp.Problem, got {type(problem).__name__}")


# =========================================================================== rollouts

def _rollout_one(dynamics, residual, x0, U, params):
    from ddc.rollout import rollout
    return rollout(dynamics, x0, U, params, residual=residual)


def rollout_many(dynamics, x0, U, params: PyTree = None, *, residual: bool = False, batch_params: bool = False,
                 mesh: Mesh | None = None, axis: str = DEFAULT_AXIS, method: str = "jit") -> Array:
    """Batched open-loop rollouts ``X [B, T+1, nx]`` of ``ddc.rollout.rollout``, batch sharded.

    Args:
      dynamics: ``f(x, u, params) -> x_next`` (static: pass the same function object each call),
        e.g. ``ddc.dynamics.from_env(ddc.envs.make("pendulum"))`` for MJX rollouts.
      x0: ``[B, nx]``.
      U: ``[B, T, nu]`` or ``[T, nu]`` (shared).
      params: shared pytree, or batched on axis 0 of every leaf if ``batch_params``.
    """
    if not callable(dynamics):
        raise ValueError("dynamics must be callable f(x, u, params)")
    if np.ndim(x0) != 2:
        raise ValueError(f"x0 must be [B, nx], got shape {np.shape(x0)}")
    if np.ndim(U) not in (2, 3):
        raise ValueError(f"U must be [T, nu] (shared) or [B, T, nu], got shape {np.shape(U)}")
    axes = (0, 0 if np.ndim(U) == 3 else None, 0 if batch_params else None)
    m = _mesh(mesh, axis)
    sfn = _cached(("rollout", dynamics, bool(residual), axes, m, axis, method),
                  lambda: sharded_vmap(partial(_rollout_one, dynamics, bool(residual)), m, axes, axis=axis,
                                       method=method))
    return sfn(x0, U, params)


# =========================================================================== data-parallel training

def _pmean_tree(tree, axis):
    def one(x):
        x = jnp.asarray(x)
        return lax.pmean(x, axis) if jnp.issubdtype(x.dtype, jnp.inexact) else lax.psum(x, axis)
    return jax.tree_util.tree_map(one, tree)


def data_parallel_train_step(loss_fn: Callable, optimizer: optim.Optimizer, mesh: Mesh | None = None, *,
                             axis: str = DEFAULT_AXIS, has_aux: bool = False, donate: bool = False) -> Callable:
    r"""One data-parallel step: ``step(params, opt_state, batch) -> (params, opt_state, loss[, aux])``.

    The batch (a pytree, leading axis ``B``) is split over the ``n`` devices, ``params`` and
    ``opt_state`` are replicated. Each device computes :math:`g_d = \nabla_\theta L(\theta, b_d)`
    on its ``B/n`` rows, ``lax.pmean`` all-reduces :math:`g = \frac1n\sum_d g_d`, and every device
    applies the same update ``optimizer.update(g, state, params)``. When ``loss_fn`` is a mean over
    the batch rows (plus terms of ``params`` alone), :math:`g` is exactly the full-batch gradient.

    Args:
      loss_fn: ``loss_fn(params, batch) -> scalar`` (or ``(scalar, aux)`` with ``has_aux``;
        float leaves of ``aux`` are averaged over devices, integer leaves summed).
      optimizer: a ``ddc.optim`` optimizer.
      donate: donate the ``params``/``opt_state`` buffers (saves memory in long loops).

    ``B`` must be a multiple of the device count (``ValueError`` otherwise; padding would bias the
    mean). Inputs are placed with :func:`replicate` / :func:`shard_batch` if they are not already.
    """
    if not callable(loss_fn):
        raise ValueError("loss_fn must be callable loss_fn(params, batch)")
    if not (hasattr(optimizer, "init") and hasattr(optimizer, "update")):
        raise ValueError("optimizer must be a ddc.optim.Optimizer (init, update)")
    m = _mesh(mesh, axis)
    n = int(m.shape[axis])

    def local(params, opt_state, batch):
        out, g = jax.value_and_grad(loss_fn, has_aux=has_aux)(params, batch)
        g = lax.pmean(g, axis)
        updates, opt_state = optimizer.update(g, opt_state, params)
        params = optim.apply_updates(params, updates)
        if has_aux:
            loss, aux = out
            return params, opt_state, lax.pmean(loss, axis), _pmean_tree(aux, axis)
        return params, opt_state, lax.pmean(out, axis)

    # check_vma=False: user losses may hold lax.cond/scan over mixed values; the outputs are
    # replicated by construction (pmean-ed gradient, identical update everywhere).
    sm = jax.shard_map(local, mesh=m, in_specs=(P(), P(), P(axis)), out_specs=P(), check_vma=False)
    jitted = jax.jit(sm, donate_argnums=(0, 1) if donate else ())

    def step(params, opt_state, batch):
        B = _batch_size(_named_leaves(batch, "batch"), "data_parallel_train_step")
        if B % n:
            raise ValueError(f"data_parallel_train_step: the batch size {B} is not a multiple of the {n} device(s); "
                             f"use a batch of {B + (-B) % n} or {B - B % n}")
        params, opt_state = replicate((params, opt_state), m, axis)
        batch, _ = shard_batch(batch, m, axis, pad=False)
        return jitted(params, opt_state, batch)

    step.jitted = jitted
    step.mesh = m
    return step


def train_data_parallel(model, dataset, config=None, key=None, *, init_params: PyTree | None = None,
                        mesh: Mesh | None = None, axis: str = DEFAULT_AXIS):
    r"""``ddc.models.train`` with data parallelism over ``mesh``.

    The same algorithm as ``ddc.models.train`` (split, windows, normalization stats, initial
    params, optimizer and schedule, one ``lax.scan`` chunk per ``config.chunk_size`` steps,
    validation loss, best params, early stopping) and the same sampled global batch at every step:
    ``idx = randint(k_t, (batch_size,), 0, M)``. Device ``d`` of ``n`` takes rows
    ``idx[d b:(d+1) b]``, ``b = batch_size / n``, computes the gradient of the multi-step loss on
    them, and ``lax.pmean`` all-reduces it, so the result equals the single-device ``train`` up to
    floating-point summation order.

    The training windows are replicated on every device (the sampled indices point anywhere);
    they must fit in one device's memory. No checkpointing (use ``ddc.models.train`` for
    resumable jobs). ``config.batch_size`` must be a multiple of the device count.

    Returns a ``ddc.models.TrainResult``.
    """
    from tqdm.auto import tqdm

    from ddc import models
    if config is None:
        config = models.TrainConfig()
    cfg = config
    params, key, Xw, Uw, Xv, Uv = models._train_setup(model, dataset, cfg, key, init_params)
    m = _mesh(mesh, axis)
    n = int(m.shape[axis])
    if cfg.batch_size % n:
        raise ValueError(f"config.batch_size={cfg.batch_size} must be a multiple of the {n} device(s) of the mesh")
    opt, lr_fn = models._make_optimizer(cfg)
    b = cfg.batch_size // n
    M = int(Xw.shape[0])

    def chunk(l2, net, norm, opt_state, key, Xw, Uw):
        d = lax.axis_index(axis)

        def loss_fn(net, xb, ub):
            data = models.multi_step_loss(model, {"net": net, "norm": norm}, xb, ub, cfg.warmup)
            return data + l2 * models.l2_penalty(net), data

        def step(carry, _):
            net, st, key = carry
            key, k = jax.random.split(key)
            idx = jax.random.randint(k, (cfg.batch_size,), 0, M)
            mine = lax.dynamic_slice_in_dim(idx, d * b, b)
            (_, data), g = jax.value_and_grad(loss_fn, has_aux=True)(net, Xw[mine], Uw[mine])
            g = lax.pmean(g, axis)
            upd, st = opt.update(g, st, net)
            return (optim.apply_updates(net, upd), st, key), lax.pmean(data, axis)

        (net, opt_state, key), losses = lax.scan(step, (net, opt_state, key), None, length=cfg.chunk_size)
        return net, opt_state, key, losses

    run_chunk = jax.jit(jax.shard_map(chunk, mesh=m, in_specs=P(), out_specs=P(), check_vma=False))
    eval_loss = jax.jit(lambda p, X, U: models.multi_step_loss(model, p, X, U, cfg.warmup))

    rep = lambda t: replicate(t, m, axis)
    net, norm = rep(params["net"]), rep(params["norm"])
    opt_state = rep(opt.init(params["net"]))
    key = rep(key)
    Xw, Uw, Xv, Uv = rep((jnp.asarray(Xw), jnp.asarray(Uw), jnp.asarray(Xv), jnp.asarray(Uv)))
    l2 = rep(jnp.asarray(cfg.l2, dtype=jnp.result_type(float)))
    step = 0
    tr = models._Tracker(best_net=net)
    with tqdm(total=cfg.n_chunks, disable=not cfg.progress, desc=f"train x{n}", leave=False) as bar:
        while not tr.done and step < cfg.total_steps:
            lr_now = float(lr_fn(step))
            net_new, st_new, key_new, losses = run_chunk(l2, net, norm, opt_state, key, Xw, Uw)
            losses = np.asarray(losses)
            if not np.all(np.isfinite(losses)):
                tr.status, tr.done = int(Status.NONFINITE), True
                break
            net, opt_state, key = net_new, st_new, key_new
            step += cfg.chunk_size
            val = float(eval_loss({"net": net, "norm": norm}, Xv, Uv))
            tr.record(cfg, step, net, float(losses.mean()), val, lr_now)
            bar.update(1)
            bar.set_postfix(train=f"{tr.hist['train_loss'][-1]:.3g}", val=f"{val:.3g}")
    return tr.result(cfg, net, norm, step)


# =========================================================================== several hosts

_ENV = {
    "coordinator_address": ("DDC_COORDINATOR_ADDRESS", "JAX_COORDINATOR_ADDRESS"),
    "num_processes": ("DDC_NUM_PROCESSES", "JAX_NUM_PROCESSES"),
    "process_id": ("DDC_PROCESS_ID", "JAX_PROCESS_ID"),
    "local_device_ids": ("DDC_LOCAL_DEVICE_IDS", "JAX_LOCAL_DEVICE_IDS"),
}
_CLUSTER_HINTS = ("SLURM_JOB_ID", "OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "TPU_WORKER_HOSTNAMES")


def _env(name):
    for var in _ENV[name]:
        v = os.environ.get(var)
        if v not in (None, ""):
            return var, v
    return None, None


def initialize_distributed(coordinator_address: str | None = None, num_processes: int | None = None,
                           process_id: int | None = None, local_device_ids: Sequence[int] | None = None,
                           **kwargs) -> dict:
    """Join a multi-process (multi-host) JAX job; a no-op returning the device info when alone.

    Call it first, before any other JAX work, in every process. Arguments left ``None`` come from
    the environment: ``DDC_COORDINATOR_ADDRESS`` (``host:port`` of process 0, reachable by all),
    ``DDC_NUM_PROCESSES``, ``DDC_PROCESS_ID`` (``0 .. N-1``), ``DDC_LOCAL_DEVICE_IDS`` (e.g.
    ``"0,1"``), or the same names with the ``JAX_`` prefix. If none of these is set and a cluster
    launcher is detected (Slurm, Open MPI, PMI, Cloud TPU), ``jax.distributed.initialize()``
    auto-detects everything. Otherwise (a single process) nothing is initialized.
    Extra ``kwargs`` go to ``jax.distributed.initialize`` (e.g. ``initialization_timeout``).

    Returns :func:`device_info` after joining.
    """
    given = dict(coordinator_address=coordinator_address, num_processes=num_processes, process_id=process_id,
                 local_device_ids=local_device_ids)
    for name in given:
        if given[name] is None:
            var, v = _env(name)
            if v is not None:
                try:
                    given[name] = v if name == "coordinator_address" else (
                        [int(s) for s in v.split(",")] if name == "local_device_ids" else int(v))
                except ValueError:
                    raise ValueError(f"environment variable {var}={v!r} is not valid for {name}") from None
    if jax.distributed.is_initialized():
        return device_info()
    explicit = any(v is not None for v in given.values())
    if not explicit and not any(h in os.environ for h in _CLUSTER_HINTS):
        return device_info()  # one process: nothing to join
    if explicit:
        missing = [k for k in ("coordinator_address", "num_processes", "process_id") if given[k] is None]
        if missing and not any(h in os.environ for h in _CLUSTER_HINTS):
            raise ValueError(f"initialize_distributed: {missing} not given (arguments or DDC_*/JAX_* environment "
                             f"variables) and no cluster launcher detected to infer them")
        if given["num_processes"] is not None and given["process_id"] is not None and not (
                0 <= given["process_id"] < given["num_processes"]):
            raise ValueError(f"process_id={given['process_id']} must be in [0, num_processes={given['num_processes']})")
    jax.distributed.initialize(**{k: v for k, v in given.items() if v is not None}, **kwargs)
    return device_info()


def device_info() -> dict:
    """What this process sees: backend, process index/count, local and global devices."""
    devs = jax.devices()
    return {
        "backend": jax.default_backend(),
        "process_index": int(jax.process_index()),
        "process_count": int(jax.process_count()),
        "local_device_count": int(jax.local_device_count()),
        "device_count": int(jax.device_count()),
        "device_kind": devs[0].device_kind if devs else None,
        "devices": [str(d) for d in devs],
    }
