"""The switching system: walk policy, setup policy and target policy on one terrain, per env.

`env_config` builds the system's env: the walk policy's env on the target's terrain at full
difficulty, from the paper's start distribution (0-2.2 m before the artifact, measured from the
base or from the feet: env.py's `start_x_from`), success = reaching
the goal past it; the expert motion under the PD residual is the walk gait while the default or
setup policy acts and the target's motion (its own clock, restarted at the switch) while the target
acts. `rollout` runs N episodes in one jitted batch, every step choosing each env's role with the
controller (controller.py: oracle -> setup, tau_phi -> target, tau_theta -> default) and its
action by masked selection over the stacked frozen policies.

"No Setup Policy" (the paper's baseline) is the same system whose setup slot holds the target
policy with an always-switch output: at detection it hands straight to the target.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import ml_collections
import numpy as np

from mjx_setup import actuation
from mjx_setup import controller
from mjx_setup import curriculum as curriculum_lib
from mjx_setup import env as env_lib
from mjx_setup import evaluate
from mjx_setup import networks
from mjx_setup import robot_state
from mjx_setup import terrain as terrain_lib
from mjx_setup import training

ALWAYS_SWITCH_LOGIT = 20.0
FORWARD_SPEED = robot_state.SLICES["lin_vel"].start   # the robot state's forward (heading-frame) vx


def env_config(walk_cfg: ml_collections.ConfigDict, target_cfg: ml_collections.ConfigDict,
               heading_hold=None, start_x_from: str = "base") -> ml_collections.ConfigDict:
  """The system env config from the walk and target run configs (see the module docstring), with
  the walk's heading hold `(stance, swing)` if given (else the walk run's own) and what the start
  distance measures, `start_x_from` (env.py's "base" or "feet")."""
  if walk_cfg.env.actuation.to_dict() != target_cfg.env.actuation.to_dict():
    raise ValueError(f"the walk and target policies act differently ({walk_cfg.env.actuation} vs "
                     f"{target_cfg.env.actuation}); a switching system needs one action space")
  cfg = walk_cfg.env.copy_and_resolve_references()
  cfg.terrain = target_cfg.env.terrain
  cfg.difficulty = 1.0
  cfg.start_x = terrain_lib.START_X_RANGE
  cfg.start_x_from = start_x_from
  # The paper's starts only: a walk policy fine-tuned from snapshots (its env's start_states) must
  # not carry them into the system, where half the runs would then start past the block.
  cfg.start_states, cfg.start_states_share = "", 0.0
  cfg.start_x_focus_share = 0.0
  cfg.success = "goal"
  cfg.end_on_success = True
  cfg.assist.level = 0.0
  cfg.curriculum = curriculum_lib.default_params()
  cfg.target_reference = target_cfg.env.reference.copy_and_resolve_references()
  cfg.target_reward = target_cfg.env.reward.copy_and_resolve_references()   # metrics["target_reward"]
  # The target hands back only once its motion has run its course (jump phase 1: 1.6 s after the
  # switch) as well as tau_theta. At the first tau_theta the robot is landing, still moving, and
  # the walk policy fell from there in 92% of runs (docs/history.md, "Jump target").
  cfg.handback_phase = 1.0
  if heading_hold is not None:
    cfg.heading_hold = actuation.default_heading_hold()
    cfg.heading_hold.stance, cfg.heading_hold.swing = (float(g) for g in heading_hold)
  return cfg


def target_done(env: env_lib.BipedEnv):
  """`done(sim) -> (B,) bool`: the target hands back to walk, tau_theta once the target's motion
  phase has reached the config's `handback_phase` (0: the paper's tau_theta alone)."""
  tau_theta = jax.vmap(env.tau_theta)
  after = float(env.config.get("handback_phase", 0.0))
  return lambda sim: tau_theta(sim) & (sim.phase >= after)


class Setup(NamedTuple):
  """What a system rollout needs: the stacked policies, their network apply and action head."""
  policies: controller.Policies
  apply_fn: object
  distribution: object      # Brax's tanh-normal over the raw outputs (mode, sample)
  sampled: tuple = ()       # roles (controller.DEFAULT, ...) that sample instead of the mean, or
                            # SWITCH (the setup policy's switch bit alone)


# What may sample besides the roles: the setup policy's switch bit alone, its torques the mean (a
# setup policy whose switch is a per-step hazard below 1/2 never switches under its mean).
SWITCH = len(controller.ROLES)
SAMPLED_NAMES = (*controller.ROLES, "switch")


def role_indices(names) -> tuple:
  """Indices of what samples: role names ("default"/"walk", "setup", "target") or "switch" (see
  SWITCH), checked."""
  aliases = {"walk": "default"}
  out = []
  for name in names:
    name = aliases.get(name, name)
    if name not in SAMPLED_NAMES:
      raise ValueError(f"unknown role {name!r}; expected some of {SAMPLED_NAMES} (or 'walk')")
    out.append(SAMPLED_NAMES.index(name))
  return tuple(out)


def load(walk_checkpoint, target_checkpoint, heading_hold=None, start_x_from: str = "base"):
  """(Setup, system env) of "No Setup Policy" from the walk and target policies' checkpoints
  (`heading_hold`, `start_x_from`: env_config's)."""
  (walk_norm, walk_pi, _), walk_cfg, _ = training.load_params(walk_checkpoint)
  (target_norm, target_pi, _), target_cfg, _ = training.load_params(target_checkpoint)
  for name, cfg in (("walk", walk_cfg), ("target", target_cfg)):
    if cfg.get("kind", "walk") != name:
      raise ValueError(f"{walk_checkpoint if name == 'walk' else target_checkpoint} holds a "
                       f"{cfg.get('kind', 'walk')} policy, not a {name} policy")
  setup = (target_norm, controller.with_switch_output(target_pi, ALWAYS_SWITCH_LOGIT))
  policies = controller.stack((walk_norm, controller.with_switch_output(walk_pi)), setup,
                              (target_norm, controller.with_switch_output(target_pi)))
  p = walk_cfg.ppo
  env = env_lib.BipedEnv(env_config(walk_cfg, target_cfg, heading_hold, start_x_from))
  nets = networks.make_ppo_networks(
      env.observation_size, env.action_size, training._normalizer(walk_cfg),
      policy_hidden_layer_sizes=tuple(p.policy_hidden), value_hidden_layer_sizes=tuple(p.value_hidden),
      depth_pool=int(p.depth_pool), depth_features=int(p.depth_features), switch_output=True)
  return Setup(policies, nets.policy_network.apply, nets.parametric_action_distribution), env


def initial_info(episodes: int) -> dict:
  """The per-env bookkeeping `act` keeps in state.info: role, first switch x and forward speed
  there, back to walk."""
  return {"role": jnp.full((episodes,), controller.DEFAULT, jnp.int32),
          "switch_x": jnp.full((episodes,), jnp.inf, jnp.float32),
          "switch_speed": jnp.full((episodes,), jnp.nan, jnp.float32),
          "returned": jnp.zeros((episodes,), bool)}


def switch_roles(env: env_lib.BipedEnv):
  """`switch(state, switch_logit) -> state`: the controller's role step for a batch (oracle ->
  setup, `switch_logit` > 0 -> target, `target_done` -> default) and its bookkeeping in state.info.

  Walk and setup share the gait (its clock runs on); a switch to or from the target starts the new
  motion from its beginning. Training passes the setup policy's sampled switch decision as
  `switch_logit` (+-1), evaluation its logit."""
  oracle = jax.vmap(env.oracle)
  hand_back = target_done(env)

  def switch(state, switch_logit):
    sim = state.pipeline_state
    old = state.info["role"]
    role = controller.step_roles(old, oracle(sim).detected, hand_back(sim), switch_logit)
    motion_changed = (role == controller.TARGET) != (old == controller.TARGET)
    sim = sim.replace(phase=jnp.where(motion_changed, 0.0, sim.phase))
    first_target = (role == controller.TARGET) & (state.info["switch_x"] == jnp.inf)
    speed = state.obs["state"][:, FORWARD_SPEED]     # what the switching policy saw
    info = {**state.info, "role": role,
            "switch_x": jnp.where(first_target, sim.data.qpos[:, 0], state.info["switch_x"]),
            "switch_speed": jnp.where(first_target, speed, state.info["switch_speed"]),
            "returned": state.info["returned"] | ((old == controller.TARGET)
                                                  & (role == controller.DEFAULT))}
    return state.replace(pipeline_state=sim, info=info)
  return switch


def policy_act(env: env_lib.BipedEnv, apply_fn, distribution, sampled: tuple = ()):
  """`act(policies, state, key) -> (action, state)` for evaluate.make_run: every role's network on
  the batch, the controller's role step on the setup policy's switch logit, and each env's action
  by masked selection (the policies are an argument: one compile serves any params). Actions are
  the mean, except for the `sampled` roles (a sampled setup policy also samples its switch bit; SWITCH
  samples that bit alone)."""
  switch = switch_roles(env)
  sample_switch = controller.SETUP in sampled or SWITCH in sampled
  sampled = tuple(r for r in sampled if r != SWITCH)   # the roles whose torques sample

  def step(policies, state, key):
    k_action, k_switch = jax.random.split(key)
    outputs = controller.role_outputs(apply_fn, policies, state.obs)   # (3, B, n + 1)
    logit = outputs[controller.SETUP, :, -1]
    if sample_switch:
      logit = jnp.where(jax.random.bernoulli(k_switch, jax.nn.sigmoid(logit)), 1.0, -1.0)
    state = switch(state, logit)
    role = state.info["role"]
    chosen = controller.select(outputs, role)[:, :-1]
    action = distribution.mode(chosen)
    if sampled:
      action = jnp.where(jnp.isin(role, jnp.asarray(sampled))[:, None],
                         distribution.sample(chosen, k_action), action)
    return action, state
  return step


def act(env: env_lib.BipedEnv, setup: Setup):
  """`act(state, key) -> (action, state)` for evaluate.run: `policy_act` on the setup's policies."""
  step = policy_act(env, setup.apply_fn, setup.distribution, setup.sampled)
  return lambda state, key: step(setup.policies, state, key)


def make_rollout(env: env_lib.BipedEnv, apply_fn, distribution, episodes: int, horizon: int,
                 sampled: tuple = (), record=None):
  """`rollout(policies, key) -> (Episodes, per-env dict)`, compiled once for any policies: episodes
  through the switching system; the dict says where each switched to the target (base x minus the
  artifact's start; nan if never), its forward speed there (m/s, heading frame; nan if never) and
  whether tau_theta handed back to the walk policy. `record`: see evaluate.make_run."""
  run = evaluate.make_run(env, policy_act(env, apply_fn, distribution, sampled), episodes, horizon,
                          initial_info(episodes), record)

  def rollout_with(policies, key):
    result, final = run(policies, key)
    switch = np.where(np.isfinite(final["switch_x"]), final["switch_x"] - result.artifact_x, np.nan)
    return result, {"switch_x": switch, "switch_speed": np.asarray(final["switch_speed"]),
                    "returned": final["returned"]}
  return rollout_with


def rollout(env: env_lib.BipedEnv, setup: Setup, key, episodes: int, horizon: int, record=None):
  """`make_rollout` run once on the setup's policies."""
  return make_rollout(env, setup.apply_fn, setup.distribution, episodes, horizon,
                      setup.sampled, record)(setup.policies, key)


def switch_summary(result: evaluate.Episodes, switches: dict) -> dict:
  """A system rollout's summary with where its failed runs ended, how often and where (m before the
  artifact) it switched, how often the target handed back to walk, and how often a run failed
  after that hand-back (the walk policy's share of the failures)."""
  switched = np.isfinite(switches["switch_x"])
  returned = np.asarray(switches["returned"], bool)
  return {**result.summary(), "failed_where": result.failed_where(),
          "switched": round(100.0 * float(switched.mean()), 1),
          "mean_switch_x": round(float(np.nanmean(switches["switch_x"])), 3) if switched.any() else None,
          "returned_to_walk": round(100.0 * float(returned.mean()), 1),
          "failed_after_handback": round(100.0 * float((returned & ~result.success).mean()), 1)}
