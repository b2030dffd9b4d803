"""Sim-to-sim check: exported policies (NumPy forward) replayed in native MuJoCo C.

No MJX in the loop: physics is `mujoco.mj_step` on the same MJCF and terrain, the depth image comes
from `mujoco.mj_multiRay` (depth.reference_distances), contacts from MuJoCo C's `data.contact`.
The starts are the MJX env's own (its jitted `reset`, same seed gives the same starts as
`rollouts.rollout`), and an episode ends the same way: a fall, success (the goal; a target
policy's: tau_theta held for `settle_steps` control steps), or the horizon.

A switching system replays too (`Roles`: one NumPy policy per stacked entry and the role table):
each step every entry's outputs, the controller's step (controller.step, the same function MJX
runs), the acting role's mean action around its motion (the walk gait, with the setup policy's
gait action, or the target's motion: its keyframes restarted at the switch, or its reshaped gait),
the heading hold after a hand-back.
The setup policy's switch bit is sampled from NumPy's generator, seeded per episode, where MJX
draws from JAX's: the same distribution, not the same draws. Episodes run in `workers` processes.
MuJoCo C's constraint solver runs to convergence by default (`SOLVERS`), not at the model's 3
iterations.

    python -m mjx_setup.evaluation.replay --policy exported/walk/policy.npz --episodes 100 --json
"""
from __future__ import annotations

import argparse
import functools
import multiprocessing
import sys
from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp
import ml_collections
import mujoco
import numpy as np

from mjx_setup import cli
from mjx_setup import paths
from mjx_setup.evaluation import results
from mjx_setup.policies import controller
from mjx_setup.policies import export
from mjx_setup.policies import saved
from mjx_setup.policies import system
from mjx_setup.sim import actuation
from mjx_setup.sim import depth as depth_lib
from mjx_setup.sim import env as env_lib
from mjx_setup.sim import env_config as env_config_lib
from mjx_setup.sim import oracle as oracle_lib
from mjx_setup.sim import reference
from mjx_setup.sim import robot
from mjx_setup.sim import robot_state
from mjx_setup.sim import rollouts
from mjx_setup.training import config as training_config


WORKERS = 2   # processes a replay spreads its episodes over (the machine's cores)

# MuJoCo C's Newton solver: (iterations, line-search iterations) caps, or None for the model's own
# 3 and 3, as MJX runs them. Truncated at 3, the two engines' solves return different accelerations
# under heavy contact (the jump's take-off); C run to convergence (it stops at the model's tolerance
# before the caps) replays the policies at their MJX success rates. The jump system's setup row
# (seed 123, 100 starts) scores 80 in MJX, 62 in C at 3 iterations and 83 in C converged
# (docs/history.md "Contacts and the C replay").
SOLVERS = {"converged": (50, 30), "model": None}


class Roles(NamedTuple):
  """A switching system for the replay: the NumPy policy of each stacked entry and the roles."""
  policies: tuple
  table: controller.RoleTable
  sample_switch: bool = True   # sample the setup policy's switch bit (else its mean: logit > 0)


def system_roles(setup, depth_pool: int, table: controller.RoleTable,
                 sample_switch: bool = True) -> Roles:
  """Roles from a system.Setup's stacked JAX policies, exported in memory."""
  entries = jax.tree.leaves(setup.policies.params)[0].shape[0]
  pick = lambda e: jax.tree.map(lambda x: x[e], (setup.policies.normalizer, setup.policies.params))
  return Roles(tuple(export.NumpyPolicy.from_arrays(export.policy_arrays(*pick(e), depth_pool))
                     for e in range(entries)), table, sample_switch)


def replay(env: env_lib.BipedEnv, policy, key, episodes: int, horizon: int, workers: int = 1,
           seed: int = 0, solver: str = "converged"):
  """Runs `episodes` starts of `env` in MuJoCo C, as `rollouts.rollout` does: `policy` is a walk's
  `policy(state (1, 51), depth (1, 48, 48, 1)) -> action`, or `Roles`; `solver` names a `SOLVERS`
  entry. Returns (Episodes, per-env switch dict as system_rollout.make_rollout's; empty for a lone
  policy)."""
  if episodes < 1 or horizon < 1 or workers < 1:
    raise ValueError(f"need episodes, horizon and workers >= 1, got {episodes}, {horizon}, {workers}")
  if solver not in SOLVERS:
    raise ValueError(f"solver must be one of {sorted(SOLVERS)}, got {solver!r}")
  starts = jax.jit(jax.vmap(env.reset))(rollouts.start_keys(key, episodes))
  sims = jax.tree.map(np.asarray, starts.pipeline_state)
  per = [(jax.tree.map(lambda a: a[e], sims), e, horizon, seed) for e in range(episodes)]
  if workers == 1:
    _start_worker(env.config.to_json(), policy, solver)
    runs = [_episode(*args) for args in per]
  else:
    with multiprocessing.get_context("spawn").Pool(
        workers, initializer=_start_worker, initargs=(env.config.to_json(), policy, solver)) as pool:
      runs = pool.starmap(_episode, per, chunksize=max(1, episodes // (4 * workers)))
  out = {k: np.asarray([r[k] for r in runs]) for k in runs[0] if k != "trajectory"}
  terrain = sims.terrain
  episodes_out = rollouts.Episodes(
      success=out["success"].astype(bool), distance=out["distance"], fell=out["fell"].astype(bool),
      steps=out["steps"].astype(int), speed=out["speed"], artifact_x=terrain.artifact_start[:, 0],
      artifact_end_x=terrain.artifact_end[:, 0], end_x=out["end_x"], start_x=out["start_x"],
      end_y=out["end_y"], end_yaw=out["end_yaw"], trajectory=runs[0]["trajectory"],
      heights=terrain.heights[0], max_x=out["max_x"], artifact_types=terrain.artifact_type,
      artifact_starts=terrain.artifact_start, artifact_ends=terrain.artifact_end)
  switches = {}
  if isinstance(policy, Roles):
    switch_x = out["switch_x"] - terrain.artifact_start[:, 0]
    switches = {"switch_x": switch_x, "switch_speed": out["switch_speed"],
                "returned": out["returned"].astype(bool), "targeted": out["targeted"].astype(bool)}
  return episodes_out, switches


_WORKER = {}   # this process's env config (JSON), policy and solver: set once per worker


def _start_worker(config_json: str, policy, solver: str) -> None:
  _WORKER.update(config=config_json, policy=policy, solver=solver)


@functools.lru_cache(maxsize=2)
def _env(config_json: str) -> env_lib.BipedEnv:
  """The env of a config (once per process: a worker rebuilds it from JSON)."""
  return env_lib.BipedEnv(ml_collections.ConfigDict(__import__("json").loads(config_json)))


@functools.lru_cache(maxsize=2)
def _functions(config_json: str, table: Optional[controller.RoleTable]):
  """The env's jitted pieces the replay calls per step (compiled once per process)."""
  env = _env(config_json)
  cfg = env.config
  motions = env.motions
  f = dict(
      state=jax.jit(functools.partial(robot_state.build, grid=env.grid, idx=env.idx)),
      fell=jax.jit(env.fell),
      ref=[jax.jit(lambda phase, m=m, p=p: m.joint_targets(phase, p)) for m, p in motions],
      advance=[jax.jit(lambda phase, flipped, swing, m=m, p=p: m.advance(phase, env.dt, p, flipped,
                                                                         swing)) for m, p in motions])
  f["tau_theta"] = jax.jit(lambda terrain, feet_x, contacts: oracle_lib.traversed(terrain, feet_x)
                           & robot_state.both_feet_down(contacts))
  if table is not None:
    f["oracle"] = jax.jit(lambda terrain, x: oracle_lib.read(terrain, x, cfg.detection_distance))
    f["control"] = jax.jit(lambda *args: system.control_step(table, *args))
    f["entry"] = jax.jit(lambda info: controller.entry_of(table, info["role"], info["pair"])[0])
  return env, f


def _episode(sim, e, horizon, seed):
  """Episode `e` in MuJoCo C (see `replay`) from its start `sim`, with this process's policy."""
  policy = _WORKER["policy"]
  roles = policy if isinstance(policy, Roles) else None
  env, f = _functions(_WORKER["config"], roles.table if roles else None)
  cfg = env.config
  model = robot.load_model(env.grid)
  model.opt.timestep = env_config_lib.PHYSICS_DT
  if SOLVERS[_WORKER["solver"]] is not None:
    model.opt.iterations, model.opt.ls_iterations = SOLVERS[_WORKER["solver"]]
  data = mujoco.MjData(model)
  terrain = jax.tree.map(jnp.asarray, sim.terrain)
  robot.set_heights(model, sim.terrain.heights, env.grid)
  mujoco.mj_resetData(model, data)
  data.qpos[:] = sim.data.qpos
  mujoco.mj_forward(model, data)
  qj, vj = env.idx.qpos_joints, env.idx.qvel_joints
  hold = actuation.heading_hold_of(cfg)
  geoms = np.asarray(env.idx.contact_geoms)
  stance = reference.stance(cfg.reference) if env._gait_action else None
  scale_residual = cfg.get("gait_action_scales", "swing") == "swing_and_residual"
  rng = np.random.default_rng([seed, e])
  contacts, swing, phase = _contacts(data, geoms), sim.swing, sim.phase
  vec = np.asarray(f["state"](data.qpos, data.qvel, contacts, contacts, swing, sim.terrain.heights))
  depth = _depth(model, data, env)
  info = system.initial_info(1, env.slots)
  start_x, x_max, steps, done_fell, done_goal, trajectory = data.qpos[0], data.qpos[0], 0, False, False, []
  # A target policy succeeds once tau_theta has held for settle_steps control steps (env config
  # "tau_theta"; counted, not required in a row, as the env does), the others at the goal.
  tau_success = cfg.get("success", "goal") == "tau_theta"
  settled = 0
  while steps < horizon:
    if e == 0:
      trajectory.append(data.qpos.copy())
    if roles is None:
      action = np.asarray(policy(vec[None], depth[None]))[0]
    else:
      table = roles.table
      outs = [p._outputs(vec[None], depth[None])[0] for p in roles.policies]
      logits = np.asarray([outs[i][-1] for i in controller.setup_entries(table)], np.float32)
      if roles.sample_switch:
        logits = np.where(rng.random(logits.shape) < 1.0 / (1.0 + np.exp(-logits)), 1.0, -1.0)
      reading = f["oracle"](terrain, jnp.asarray(data.qpos[0], jnp.float32))
      feet_x = data.geom_xpos[geoms, 0].astype(np.float32)
      tau = f["tau_theta"](terrain, feet_x, contacts)
      speed = vec[robot_state.SLICES["lin_vel"].start]
      info, restart = f["control"](info, jax.tree.map(lambda v: v[None], reading), tau[None],
                                   jnp.asarray([phase], jnp.float32), jnp.asarray(logits[None]),
                                   jnp.asarray([data.qpos[0]], jnp.float32), jnp.asarray([speed]))
      if bool(restart[0]):
        phase = np.zeros_like(phase)      # a target motion's own clock starts anew (and the gait's after it)
      entry = int(f["entry"](info))
      chosen = roles.policies[entry]
      action = np.tanh(outs[entry][:int(chosen.a["action_size"])])
    broken = not np.isfinite(action).all()   # as the env: a zero action, and the run ends as a fall
    if broken:
      action = np.zeros_like(action)
    motion = int(info["motion"][0])
    ref = np.asarray(f["ref"][motion](phase))
    if env._gait_action:
      action, ref = (np.asarray(a) for a in actuation.gait_scaled(action, ref, stance, motion == 0,
                                                                 scale_residual))
    # The heading hold steers the walk (after a hand-back, unless it is set to steer always), and
    # an acting target trained under a hold keeps its own (as the env's step).
    steering = int(info["role"][0]) == controller.DEFAULT and (
        bool(info["returned"][0]) or not hold.get("from_handback", True))
    ref = actuation.steered(ref, float(robot_state.yaw_of(data.qpos[3:7])), swing,
                            float(data.qpos[1]), hold, steering, np.asarray(info["target_hold"][0]))
    for _ in range(cfg.substeps):   # the motor command is feedback at the physics rate, as in MJX
      data.ctrl[:] = actuation.motor_command(action, ref, data.qpos[qj], data.qvel[vj], cfg.actuation)
      mujoco.mj_step(model, data)
    steps += 1
    prev_contacts, contacts = contacts, _contacts(data, geoms)
    new_swing = np.asarray(robot_state.update_swing(swing, contacts, prev_contacts))
    phase = np.asarray(f["advance"][motion](phase, np.any(new_swing != swing), new_swing))
    swing = new_swing
    vec = np.asarray(f["state"](data.qpos, data.qvel, contacts, prev_contacts, swing,
                                sim.terrain.heights))
    if (steps * cfg.substeps) % env_config_lib.DEPTH_EVERY == 0:
      depth = _depth(model, data, env)
    x_max = max(x_max, data.qpos[0])
    done_fell = bool(f["fell"](vec)) or broken
    if tau_success:
      feet_x = data.geom_xpos[geoms, 0].astype(np.float32)
      settled += int(bool(f["tau_theta"](terrain, feet_x, contacts)) and not done_fell)
      done_goal = settled >= cfg.settle_steps
    else:
      done_goal = data.qpos[0] >= sim.terrain.goal_x and not done_fell
    if done_fell or done_goal:
      break
  # Distance is measured to the goal, or for a target policy to the artifact's end (as MJX's).
  goal_x = sim.terrain.artifact_end[0] if tau_success else sim.terrain.goal_x
  switch_x = float(info["switch_x"][0])
  return dict(success=done_goal, fell=done_fell, steps=steps,
              distance=float(np.clip((x_max - start_x) / (goal_x - start_x), 0.0, 1.0)),
              speed=(data.qpos[0] - start_x) / max(steps, 1) / env.dt, end_x=data.qpos[0],
              start_x=start_x, end_y=data.qpos[1], end_yaw=float(robot_state.yaw_of(data.qpos[3:7])),
              max_x=x_max, switch_x=switch_x if np.isfinite(switch_x) else np.nan,
              switch_speed=float(info["switch_speed"][0]), returned=bool(info["returned"][0]),
              targeted=np.asarray(info["targeted"][0]),
              trajectory=np.stack(trajectory) if trajectory else None)


def _contacts(data, geoms):
  n = data.ncon
  return robot_state.contact_flags(data.contact.geom[:n], data.contact.dist[:n], geoms)


def _depth(model, data, env):
  _, _, yaw = robot_state.quat_to_euler(data.qpos[3:7])
  dist = depth_lib.reference_distances(model, data, data.qpos[0:3].copy(), float(yaw), env.camera)
  return np.asarray(depth_lib.to_pixels(dist, env.camera), np.float32)[..., None]


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--policy", default=str(paths.shipped_path("walk").parent / "export" / export.NPZ),
                 help="policy.npz written by mjx_setup.policies.export (default: the shipped walk's)")
  p.add_argument("--checkpoint", default=str(paths.shipped_path("walk")),
                 help="the checkpoint it was exported from (for its env config: terrain, starts; "
                      "default: the shipped walk)")
  p.add_argument("--episodes", type=int, default=100, help="episodes, run one after another")
  p.add_argument("--horizon", type=int, default=None, help="policy steps (default: episode_length)")
  p.add_argument("--seed", type=int, default=123, help="PRNG seed of the starts (as eval.py)")
  p.add_argument("--workers", type=int, default=WORKERS, help="processes the episodes are spread over")
  p.add_argument("--solver", choices=sorted(SOLVERS), default="converged",
                 help="MuJoCo C's constraint solver: run to convergence (default) or at the model's "
                      "3 iterations, as MJX runs it")
  p.add_argument("--record", action="store_true",
                 help="also store the results in --checkpoint's manifest.json (key 'native_c_replay')")
  p.add_argument("--json", action="store_true", help="end with one JSON line of the results")
  args = p.parse_args(argv)
  policy = export.NumpyPolicy(args.policy)
  manifest_cfg = saved.checkpoint_config(args.checkpoint)
  env = env_lib.BipedEnv(training_config.eval_env_config(manifest_cfg.env))
  horizon = args.horizon or int(manifest_cfg.ppo.episode_length)
  result = replay(env, policy, jax.random.PRNGKey(args.seed), args.episodes, horizon,
                  args.workers, solver=args.solver)[0].summary()
  result.update(policy=str(args.policy), seed=args.seed, horizon=horizon, solver=args.solver)
  results.report(f"native MuJoCo C replay on {env.config.terrain}", result, args.checkpoint,
             "native_c_replay", args.record, args.json)
  return 0


if __name__ == "__main__":
  sys.exit(cli.run(main))
