"""The switching system: walk policy, setup policy and target policy on one terrain, per env
(evaluation/sequence.py builds the same system over several artifacts, one pair of policies each).

`env_config` builds the system's env: the walk policy's env on the target's terrain at full
difficulty, from the paper's start distribution (0-2.2 m before the artifact, measured from the
base or from the feet: env_config.py's `start_x_from`), success = reaching the goal past it; the
expert motion under the PD residual is the walk gait while the default or setup policy acts and
the target's motion (its own clock, restarted at the switch) while the target acts.
`policy_act` is one control step of the system: each env's role chosen by the controller
(controller.py: oracle -> setup, tau_phi -> target, tau_theta -> default) and its action by masked
selection over the stacked frozen policies; system_rollout.py runs N episodes of it in one batch.

"No Setup Policy" (the paper's baseline) is the same system whose setup slot holds the target
policy with an always-switch output: at detection it hands straight to the target.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import ml_collections

from mjx_setup import artifacts
from mjx_setup.policies import controller
from mjx_setup.policies import networks
from mjx_setup.policies import saved
from mjx_setup.sim import actuation
from mjx_setup.sim import env as env_lib
from mjx_setup.sim import robot_state
from mjx_setup.sim import terrain as terrain_lib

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
  if "curriculum" in cfg:   # the walk's training curriculum has no part in the system
    del cfg["curriculum"]
  cfg.target_references = {target_cfg.env.terrain: target_cfg.env.reference.copy_and_resolve_references()}
  cfg.target_reward = target_cfg.env.reward.copy_and_resolve_references()   # metrics["target_reward"]
  cfg.target_holds = {target_cfg.env.terrain: trained_hold(target_cfg)}
  if heading_hold is not None:
    cfg.heading_hold = actuation.heading_hold(heading_hold)
  return cfg


def single_table(config: ml_collections.ConfigDict) -> controller.RoleTable:
  """The role table of a single-artifact system env (walk, setup, target at entries 0, 1, 2): the
  artifact's hand-back rule from its file, its target's motion from `config.target_references`."""
  return table(config, (config.terrain,), (True,), (0, 1, 2))


def table(config: ml_collections.ConfigDict, names, engages, entry) -> controller.RoleTable:
  """The role table of a system env over the artifacts `names` (pair order): which of them have
  policies (`engages`), their stacked Policies `entry` per role, their hand-back rules (artifact
  files), their targets' motions (the env's `target_references`; none: the walk's gait) and the
  heading holds their targets were trained under (the env's `target_holds`; none: no hold)."""
  motions = env_lib.motion_names(config)
  refs = config.get("target_references", None) or {}
  holds = config.get("target_holds", None) or {}
  return controller.RoleTable(
      artifacts=tuple(names), codes=tuple(artifacts.get(n).code for n in names),
      engages=tuple(engages), hands_back=tuple(artifacts.get(n).hands_back for n in names),
      handback_phase=tuple(artifacts.get(n).handback_phase for n in names),
      motion=tuple(motions.index(n) if n in refs else 0 for n in names),
      own_clock=tuple(n in refs and env_lib.own_clock(refs[n]) for n in names),
      entry=tuple(entry),
      target_hold=tuple(tuple(float(g) for g in holds.get(n, (0.0, 0.0, 0.0))) for n in names))


def trained_hold(target_cfg: ml_collections.ConfigDict) -> tuple:
  """The (stance, swing, lateral) heading hold a target policy was trained under, which it keeps in
  a switching system (zeros: none). Only a target's own env steers it throughout (train.py target
  --heading-hold); any other hold in its config steers a walk it never ran beside."""
  hold = actuation.heading_hold_of(target_cfg.env)
  if hold.get("from_handback", True) or hold.get("roles", "walk") != "walk":
    return (0.0, 0.0, 0.0)
  return actuation.hold_gains(hold)


def target_done(env: env_lib.BipedEnv, table: controller.RoleTable | None = None):
  """`done(sim, pair) -> (B,) bool`: the acting target of artifact `pair` hands back to the walk
  now (controller.hands_back on the env's tau_theta)."""
  table = table or single_table(env.config)
  tau_theta = jax.vmap(env.tau_theta)
  return lambda sim, pair: controller.hands_back(table, pair, tau_theta(sim), sim.phase)


class Setup(NamedTuple):
  """What a system rollout needs: the stacked policies, their network apply and action head."""
  policies: controller.Policies
  apply_fn: object
  distribution: object      # Brax's tanh-normal over the raw outputs (mode, sample)
  sampled: tuple = ()       # role kinds (controller.DEFAULT, ...) that sample instead of the
                            # mean, or SWITCH (the setup policy's switch bit alone)
  table: controller.RoleTable | None = None   # None: the env's single-artifact table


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
  (walk_norm, walk_pi, _), walk_cfg, _ = saved.load_params(walk_checkpoint)
  (target_norm, target_pi, _), target_cfg, _ = saved.load_params(target_checkpoint)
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
      env.observation_size, env.action_size, saved.observation_normalizer(walk_cfg),
      policy_hidden_layer_sizes=tuple(p.policy_hidden), value_hidden_layer_sizes=tuple(p.value_hidden),
      depth_pool=int(p.depth_pool), depth_features=int(p.depth_features), switch_output=True)
  return Setup(policies, nets.policy_network.apply, nets.parametric_action_distribution), env


def initial_info(episodes: int, slots: int = 1) -> dict:
  """The per-env bookkeeping `act` keeps in state.info: the controller's state (role kind, pair,
  engaged artifact), the acting expert motion (env.motion_names index), the first switch's
  x and forward speed there, back to walk, per artifact slot of the terrain whether a target
  acted on it, and the acting target's own heading hold gains (zeros: none; env.py)."""
  return {"role": jnp.full((episodes,), controller.DEFAULT, jnp.int32),
          "pair": jnp.zeros((episodes,), jnp.int32),
          "engaged": jnp.full((episodes,), -1, jnp.int32),
          "motion": jnp.zeros((episodes,), jnp.int32),
          "switch_x": jnp.full((episodes,), jnp.inf, jnp.float32),
          "switch_speed": jnp.full((episodes,), jnp.nan, jnp.float32),
          "returned": jnp.zeros((episodes,), bool),
          "targeted": jnp.zeros((episodes, slots), bool),
          "target_hold": jnp.zeros((episodes, 3), jnp.float32)}


def control_step(table: controller.RoleTable, info: dict, reading, tau_theta, phase, switch_logits,
                 x, speed):
  """(info, restart): the controller's step (controller.step on the oracle `reading`, tau_theta,
  the acting motion's `phase` and each artifact's setup logit, (B, artifacts)) and its bookkeeping
  in `info` (initial_info's keys) at base x `x` and forward speed `speed`; `restart` says where the
  motion starts anew (a switch to or from a target motion with its own clock). MJX's `switch_roles`
  and the native C replay both step through it."""
  old = controller.ControlState(info["role"], info["pair"], info["engaged"])
  new = controller.step(table, old, reading.index, reading.kind, reading.detected, tau_theta, phase,
                        switch_logits)
  is_target = new.kind == controller.TARGET
  motion = jnp.where(is_target, jnp.asarray(table.motion, jnp.int32)[new.pair], 0)
  clock = jnp.asarray(table.own_clock)
  own_clock = (is_target & clock[new.pair]) | ((old.kind == controller.TARGET) & clock[old.pair])
  first_target = is_target & (info["switch_x"] == jnp.inf)
  on_slot = jax.nn.one_hot(new.engaged, info["targeted"].shape[1], dtype=bool)   # -1: no slot
  return {**info, "role": new.kind, "pair": new.pair, "engaged": new.engaged, "motion": motion,
          "switch_x": jnp.where(first_target, x, info["switch_x"]),
          "switch_speed": jnp.where(first_target, speed, info["switch_speed"]),
          "returned": info["returned"] | ((old.kind == controller.TARGET)
                                          & (new.kind == controller.DEFAULT)),
          "targeted": info["targeted"] | (on_slot & is_target[:, None]),
          "target_hold": jnp.where(is_target[:, None], jnp.asarray(table.target_holds())[new.pair],
                                   0.0)}, \
      (motion != info["motion"]) & own_clock


def switch_roles(env: env_lib.BipedEnv, table: controller.RoleTable | None = None):
  """`switch(state, switch_logits) -> state`: `control_step` for a batch of env states (the setup
  logits (B, artifacts), or (B,) for one artifact).

  Walk and setup share the gait (its clock runs on, as it does into and out of a target on a
  reshaped gait); a switch to or from a target motion with its own clock starts the new motion
  from its beginning. Training passes the setup policy's sampled
  switch decision (+-1), evaluation its logit."""
  table = table or single_table(env.config)
  oracle = jax.vmap(env.oracle)
  tau_theta = jax.vmap(env.tau_theta)

  def switch(state, switch_logits):
    sim = state.pipeline_state
    logits = switch_logits[:, None] if switch_logits.ndim == 1 else switch_logits
    speed = state.obs["state"][:, FORWARD_SPEED]     # what the switching policy saw
    info, restart = control_step(table, state.info, oracle(sim), tau_theta(sim), sim.phase, logits,
                                 sim.data.qpos[:, 0], speed)
    sim = sim.replace(phase=jnp.where(restart, 0.0, sim.phase))
    return state.replace(pipeline_state=sim, info=info)
  return switch


def policy_act(env: env_lib.BipedEnv, apply_fn, distribution, sampled: tuple = (),
               table: controller.RoleTable | None = None):
  """`act(policies, state, key) -> (action, state)` for rollouts.make_run: every entry's network on
  the batch, the controller's step on each artifact's setup logit, and each env's action by masked
  selection (the policies are an argument: one compile serves any params). Actions are the mean,
  except for the `sampled` role kinds (a sampled setup policy also samples its switch bit; SWITCH
  samples that bit alone)."""
  table = table or single_table(env.config)
  switch = switch_roles(env, table)
  setups = jnp.asarray(controller.setup_entries(table))
  sample_switch = controller.SETUP in sampled or SWITCH in sampled
  sampled = tuple(r for r in sampled if r != SWITCH)   # the role kinds whose torques sample

  def step(policies, state, key):
    k_action, k_switch = jax.random.split(key)
    outputs = controller.role_outputs(apply_fn, policies, state.obs)   # (entries, B, n + 1)
    logits = outputs[setups, :, -1].T                                   # (B, artifacts)
    if sample_switch:
      logits = jnp.where(jax.random.bernoulli(k_switch, jax.nn.sigmoid(logits)), 1.0, -1.0)
    state = switch(state, logits)
    role = state.info["role"]
    chosen = controller.select(outputs, controller.entry_of(table, role, state.info["pair"]))[:, :-1]
    action = distribution.mode(chosen)
    if sampled:
      action = jnp.where(jnp.isin(role, jnp.asarray(sampled))[:, None],
                         distribution.sample(chosen, k_action), action)
    return action, state
  return step


def act(env: env_lib.BipedEnv, setup: Setup):
  """`act(state, key) -> (action, state)` for rollouts.run: `policy_act` on the setup's policies."""
  step = policy_act(env, setup.apply_fn, setup.distribution, setup.sampled, setup.table)
  return lambda state, key: step(setup.policies, state, key)
