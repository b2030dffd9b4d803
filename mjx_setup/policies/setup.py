"""A setup policy and the frozen policies it is stacked with: its networks (the walk's, plus the
switch logit tau_phi), its untrained params (initialised from the walk), the walk and target padded
to its outputs, the system env it acts in, and loading a trained one for evaluation and export.
Setup training (training/setup_ppo.py) builds on these.
"""
from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import ml_collections

from mjx_setup.policies import checkpoints
from mjx_setup.policies import controller
from mjx_setup.policies import networks
from mjx_setup.policies import saved
from mjx_setup.policies import system
from mjx_setup.sim import env as env_lib


class Frozen(NamedTuple):
  """The frozen parts: walk and target policies (switch column padded) and the target's value."""
  walk: Any             # (normalizer, policy params)
  target: Any           # (normalizer, policy params)
  target_value: Any     # (normalizer, value params)


class Networks(NamedTuple):
  setup: Any               # PPONetworks with the switch output (all stacked roles share it)
  target_value_apply: Any  # the target's value network apply


def check_switch_prob(prob: float, name: str) -> None:
  """A switch output's constant probability per step must be in (0, 0.5): at 0 PPO could never
  sample a switch, and from 0.5 the deterministic policy would switch at once."""
  if not 0.0 < prob < 0.5:
    raise ValueError(f"{name} must be in (0, 0.5), got {prob}")


def switch_logit(prob: float) -> float:
  return math.log(prob) - math.log1p(-prob)


def with_switch_prob(policy_params, prob: float):
  """Setup-policy params whose switch output is a constant `prob` per step in every state (its
  kernel column zeroed, its bias the logit of `prob`); the torque outputs are untouched. Used on a
  resumed run (`reset_switch_prob`): a policy trained while it (almost) never switched, such as one
  that learned where to stand, then explores switching from where it now goes."""
  check_switch_prob(prob, "reset_switch_prob")
  layer = networks.output_layer(policy_params)
  return networks.with_output_layer(policy_params, layer["kernel"].at[:, -1].set(0.0),
                                    layer["bias"].at[-1].set(switch_logit(prob)))


def system_env_config(cfg, walk_cfg, target_cfg, heading_hold=None,
                      start_x_from=None) -> ml_collections.ConfigDict:
  """The setup policy's system env: system.env_config with the walk's heading hold (`heading_hold`,
  else the run's), the run's `start_x_from` unless given, and its gait action if `gait_control`
  (scaling what `gait_scales` names)."""
  hold = heading_hold if heading_hold is not None else tuple(cfg.get("heading_hold", (0.0, 0.0)))
  env_cfg = system.env_config(walk_cfg, target_cfg, hold,
                              start_x_from or cfg.get("start_x_from", "base"))
  env_cfg.gait_amplitude_action = bool(cfg.get("gait_control", False))
  env_cfg.gait_action_scales = cfg.get("gait_scales", "swing")
  return env_cfg


def frozen_outputs(cfg, params, logit: float = controller.NEVER_SWITCH_LOGIT):
  """A walk or target policy's params padded to the setup policy's outputs: the gait action's
  (if `gait_control`) and the switch logit."""
  if cfg.get("gait_control", False):
    params = controller.with_gait_output(params)
  return controller.with_switch_output(params, logit)


def make_networks(system_env, walk_cfg, target_cfg) -> Networks:
  w = walk_cfg.ppo
  setup = networks.make_ppo_networks(
      system_env.observation_size, system_env.action_size, saved.observation_normalizer(walk_cfg),
      policy_hidden_layer_sizes=tuple(w.policy_hidden), value_hidden_layer_sizes=tuple(w.value_hidden),
      depth_pool=int(w.depth_pool), depth_features=int(w.depth_features), switch_output=True)
  target = saved.network_factory(target_cfg.ppo)(
      system_env.observation_size, system_env.action_size,
      preprocess_observations_fn=saved.observation_normalizer(target_cfg))
  return Networks(setup, target.value_network.apply)


def initial_params(cfg, nets: Networks, walk_params, key):
  """(normalizer, policy, value) of an untrained setup policy: the walk policy's normalizer; the
  walk policy's params (or random ones) plus a switch output of bias `init_switch_prob` (and the
  gait action's, `gait_control`); a fresh value network."""
  walk_norm, walk_policy, _ = walk_params
  k_policy, k_value = jax.random.split(key)
  if cfg.init == "walk":
    policy = frozen_outputs(cfg, walk_policy, switch_logit(cfg.init_switch_prob))
  else:
    fresh = nets.setup.policy_network.init(k_policy)
    last = networks.output_layer(fresh)   # drop the switch column, then add it as for walk
    policy = controller.with_switch_output(
        networks.with_output_layer(fresh, last["kernel"][:, :-1], last["bias"][:-1]),
        switch_logit(cfg.init_switch_prob))
  return walk_norm, policy, nets.setup.value_network.init(k_value)


def load_frozen(cfg):
  """(Frozen, walk params, walk config, target config, their manifests) from the run config's
  walk and target checkpoints."""
  walk_params, walk_cfg, walk_manifest = saved.load_params(cfg.walk_checkpoint)
  target_params, target_cfg, target_manifest = saved.load_params(cfg.target_checkpoint)
  for path, got, want in ((cfg.walk_checkpoint, walk_cfg, "walk"),
                          (cfg.target_checkpoint, target_cfg, "target")):
    if got.get("kind", "walk") != want:
      raise ValueError(f"{path} holds a {got.get('kind', 'walk')} policy, not a {want} policy")
  if target_cfg.env.terrain != cfg.terrain:
    raise ValueError(f"{cfg.target_checkpoint} is a target policy for {target_cfg.env.terrain!r}, "
                     f"not {cfg.terrain!r}")
  frozen = Frozen(walk=(walk_params[0], frozen_outputs(cfg, walk_params[1])),
                  target=(target_params[0], frozen_outputs(cfg, target_params[1])),
                  target_value=(target_params[0], target_params[2]))
  return frozen, walk_params, walk_cfg, target_cfg, dict(walk=walk_manifest, target=target_manifest)


def load(walk_checkpoint, target_checkpoint, setup_checkpoint, heading_hold=None,
         start_x_from=None):
  """(system.Setup with the trained setup policy, system env) for evaluation (`heading_hold`,
  `start_x_from`: system_env_config's)."""
  manifest = checkpoints.read_manifest(setup_checkpoint)
  cfg = ml_collections.ConfigDict(manifest["config"])
  if cfg.get("kind") != "setup":
    raise ValueError(f"{setup_checkpoint} holds a {cfg.get('kind', 'walk')} policy, not a setup policy")
  cfg.walk_checkpoint, cfg.target_checkpoint = str(walk_checkpoint), str(target_checkpoint)
  frozen, walk_params, walk_cfg, target_cfg, _ = load_frozen(cfg)
  system_env = env_lib.BipedEnv(system_env_config(cfg, walk_cfg, target_cfg, heading_hold,
                                                  start_x_from))
  nets = make_networks(system_env, walk_cfg, target_cfg)
  like = initial_params(cfg, nets, walk_params, jax.random.PRNGKey(0))
  normalizer, policy, _ = checkpoints.load(setup_checkpoint, like=like)
  policies = controller.stack(frozen.walk, (normalizer, policy), frozen.target)
  return system.Setup(policies, nets.setup.policy_network.apply,
                      nets.setup.parametric_action_distribution), system_env
