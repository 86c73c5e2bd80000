"""BraxAdapter: brax's wrappers (vmap / episode / auto-reset) accept it, actions are rescaled
onto the env bounds, and (slow) tiny PPO and APG runs train end to end with finite metrics.

The pendulum here uses one Euler step per control step (h = 0.05 s): these tests check the
interface, and the cheaper physics keeps brax's compiles short on the CPU box.
"""
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.envs.base import Env as BraxEnv
from brax.envs.wrappers import training as brax_training

import ddc.envs as envs
from ddc.envs.brax_adapter import BraxAdapter


def cheap_pendulum(**kw):
    return envs.make("pendulum", integrator="Euler", n_substeps=1, timestep=0.05, **kw)


def test_interface_and_action_rescaling():
    env = cheap_pendulum()
    b = BraxAdapter(env)
    assert isinstance(b, BraxEnv)
    assert b.observation_size == env.obs_size == 3 and b.action_size == 1 and b.backend == "mjx"
    assert b.dt == env.dt
    np.testing.assert_allclose(b.to_env_action(jnp.array([-1.0])), env.action_low)
    np.testing.assert_allclose(b.to_env_action(jnp.array([1.0])), env.action_high)
    raw = BraxAdapter(env, rescale_actions=False)
    np.testing.assert_allclose(raw.to_env_action(jnp.array([0.7])), [0.7])
    assert not hasattr(b, "sys")  # brax's randomization looks for a System; we have none
    with pytest.raises(TypeError, match="ddc.envs.base.Env"):
        BraxAdapter(object())


def test_brax_training_wrappers_autoreset():
    env = cheap_pendulum(reset_noise=0.1)
    episode = 3
    wrapped = brax_training.wrap(BraxAdapter(env, metrics_fn=lambda s: {"cos": s.obs[0]}),
                                 episode_length=episode)

    @jax.jit
    def run(key):
        s = wrapped.reset(jax.random.split(key, 2))
        acts = jnp.ones((episode + 1, 2, 1)) * jnp.array([[0.5], [-0.5]])

        def body(s, a):
            s = wrapped.step(s, a)
            return s, (s.obs, s.done, s.info["steps"], s.pipeline_state.info["step"], s.reward)

        return s, jax.lax.scan(body, s, acts)[1]

    s0, (obs, done, steps, ddc_steps, reward) = run(jax.random.PRNGKey(0))
    assert obs.shape == (episode + 1, 2, 3) and reward.shape == (episode + 1, 2)
    assert np.all(np.isfinite(np.asarray(obs))) and np.all(np.isfinite(np.asarray(reward)))
    # done at the episode end; the auto-reset swaps in the first state, including ddc's info.
    np.testing.assert_array_equal(np.asarray(done[:, 0]), [0, 0, 1, 0])
    np.testing.assert_array_equal(np.asarray(ddc_steps[:, 0]), [1, 2, 0, 1])
    np.testing.assert_allclose(np.asarray(obs[episode - 1]), np.asarray(s0.obs), rtol=1e-12)
    assert "cos" in s0.metrics and "episode_metrics" in s0.info


@pytest.mark.slow  # ~55 s of brax compiles on the CI box; the wrappers test above keeps the interface in `make test`
def test_ppo_tiny_run_end_to_end():
    from brax.training.agents.ppo import networks as ppo_networks
    from brax.training.agents.ppo import train as ppo

    env = BraxAdapter(cheap_pendulum(reset_noise=0.5))
    nets = functools.partial(ppo_networks.make_ppo_networks, policy_hidden_layer_sizes=(8,),
                             value_hidden_layer_sizes=(8,))
    make_policy, params, metrics = ppo.train(
        environment=env, num_timesteps=64, episode_length=16, num_envs=4, batch_size=4,
        num_minibatches=2, unroll_length=4, num_updates_per_batch=1, num_evals=1, run_evals=False,
        network_factory=nets, seed=0)
    assert metrics, "ppo.train returned no metrics"
    for k, v in metrics.items():
        assert np.all(np.isfinite(np.asarray(v))), f"metric {k} = {v}"
    policy = make_policy(params, deterministic=True)
    a, _ = policy(jnp.zeros((1, 3)), jax.random.PRNGKey(0))
    assert a.shape == (1, 1) and np.all(np.abs(np.asarray(a)) <= 1.0)


@pytest.mark.slow
def test_apg_tiny_run_end_to_end():
    from brax.training.agents.apg import networks as apg_networks
    from brax.training.agents.apg import train as apg

    env = BraxAdapter(cheap_pendulum(mode="differentiable", reset_noise=0.5))
    nets = functools.partial(apg_networks.make_apg_networks, hidden_layer_sizes=(8,))
    make_policy, params, metrics = apg.train(
        environment=env, episode_length=8, policy_updates=2, horizon_length=4, num_envs=2,
        num_evals=2, num_eval_envs=2, network_factory=nets, seed=0)
    for k, v in metrics.items():
        assert np.all(np.isfinite(np.asarray(v))), f"metric {k} = {v}"
