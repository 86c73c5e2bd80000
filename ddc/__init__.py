"""ddc: batched, differentiable control of robots simulated in MuJoCo MJX.

The curated public API: the shared result types here, and one submodule per method::

    ddc.nn          MLP / GRU as plain pytrees, npz save/load
    ddc.optim       (init, update) optimizers, schedules, line search, Gauss-Newton step
    ddc.rollout     lax.scan rollouts (direct, residual, recurrent, closed loop)
    ddc.costs       composable cost terms
    ddc.shooting    gradient shooting, restarts, solve_many, MPC
    ddc.models      learned dynamics: datasets, training, horizon error
    ddc.smoothing   randomized smoothing estimators and schedules
    ddc.ddp         iLQR / DDP / BoxDDP / RDDP
    ddc.envs        MJX environments (``ddc.envs.make``, ``ddc.envs.names``)
    ddc.dynamics    ``from_env`` / ``from_model``: x⁺ = f(x, u, params)
    ddc.gap         sim-to-real gap diagnosis
    ddc.parallel    batch-axis sharding over devices

Heavy subpackages (``envs``, ``dynamics``, ``gap``, ``parallel``) are imported on first use.
"""
from ddc import _xla_flags

_xla_flags.apply()

from ddc import costs, ddp, models, nn, optim, rollout, shooting, smoothing  # noqa: E402
from ddc._types import Status, Trajectory  # noqa: E402

__version__ = "0.1.0"
__all__ = ["Status", "Trajectory", "costs", "ddp", "models", "nn", "optim", "rollout", "shooting", "smoothing",
           "__version__"]
