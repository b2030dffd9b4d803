"""Sim-to-sim check: an exported policy (policy.npz, NumPy forward) replayed in native MuJoCo C.

No MJX in the loop: physics is `mujoco.mj_step` on the same MJCF and terrain, the depth image comes
from `mujoco.mj_multiRay` (depth.reference_distances), contacts from MuJoCo C's `data.contact`.
The starts are the MJX env's own (its jitted `reset`, same seed gives the same starts as
`evaluate.rollout`), and an episode ends the same way: a fall, the goal, or the horizon.

    python -m mjx_setup.replay --policy exported/walk/policy.npz --episodes 100 --json
"""
from __future__ import annotations

import argparse
import functools
import sys

import jax
import mujoco
import numpy as np

from mjx_setup import actuation
from mjx_setup import cli
from mjx_setup import depth as depth_lib
from mjx_setup import env as env_lib
from mjx_setup import evaluate
from mjx_setup import export
from mjx_setup import paths
from mjx_setup import reference
from mjx_setup import robot
from mjx_setup import robot_state
from mjx_setup import training


def replay(env: env_lib.BipedEnv, policy: export.NumpyPolicy, key, episodes: int, horizon: int):
  """Runs `episodes` starts of `env` one after another in MuJoCo C, as `evaluate.rollout` does."""
  if episodes < 1 or horizon < 1:
    raise ValueError(f"need episodes >= 1 and horizon >= 1, got {episodes}, {horizon}")
  cfg = env.config
  model = robot.load_model(env.grid)
  model.opt.timestep = env_lib.PHYSICS_DT
  data = mujoco.MjData(model)
  starts = jax.jit(jax.vmap(env.reset))(evaluate.start_keys(key, episodes))
  state_fn = jax.jit(functools.partial(robot_state.build, grid=env.grid, idx=env.idx))
  fell_fn = jax.jit(env.fell)
  motion = reference.motion(cfg.reference)
  ref_fn = jax.jit(lambda phase: motion.joint_targets(phase, cfg.reference))
  advance_fn = jax.jit(lambda phase, flipped, swing: motion.advance(phase, env.dt, cfg.reference,
                                                                    flipped, swing))
  qj, vj = env.idx.qpos_joints, env.idx.qvel_joints
  hold = actuation.heading_hold_of(cfg)
  geoms = np.asarray(env.idx.contact_geoms)
  out = {k: np.zeros(episodes) for k in ("success", "distance", "fell", "steps", "speed", "end_x",
                                          "start_x", "end_y", "end_yaw")}
  trajectory = []
  for e in range(episodes):
    sim = jax.tree.map(lambda a: np.asarray(a[e]), starts.pipeline_state)
    robot.set_heights(model, sim.terrain.heights, env.grid)
    mujoco.mj_resetData(model, data)
    data.qpos[:] = sim.data.qpos
    mujoco.mj_forward(model, data)
    contacts, swing, phase = _contacts(data, geoms), sim.swing, sim.phase
    vec = np.asarray(state_fn(data.qpos, data.qvel, contacts, contacts, swing, sim.terrain.heights))
    depth = _depth(model, data, env)
    start_x, x_max, steps, done_fell, done_goal = data.qpos[0], data.qpos[0], 0, False, False
    while steps < horizon:
      if e == 0:
        trajectory.append(data.qpos.copy())
      action, ref = policy(vec[None], depth[None])[0], np.asarray(ref_fn(phase))
      # The env's heading hold, where it acts on a walk alone (which never hands back).
      if actuation.heading_hold_on(hold) and not hold.get("from_handback", True):
        ref = actuation.heading_held(ref, float(robot_state.yaw_of(data.qpos[3:7])), swing, hold)
      for _ in range(cfg.substeps):   # the motor command is feedback at the physics rate, as in MJX
        data.ctrl[:] = actuation.motor_command(action, ref, data.qpos[qj], data.qvel[vj],
                                               cfg.actuation)
        mujoco.mj_step(model, data)
      steps += 1
      prev_contacts, contacts = contacts, _contacts(data, geoms)
      new_swing = np.asarray(robot_state.update_swing(swing, contacts, prev_contacts))
      phase = np.asarray(advance_fn(phase, np.any(new_swing != swing), new_swing))
      swing = new_swing
      vec = np.asarray(state_fn(data.qpos, data.qvel, contacts, prev_contacts, swing,
                                sim.terrain.heights))
      if (steps * cfg.substeps) % env_lib.DEPTH_EVERY == 0:
        depth = _depth(model, data, env)
      x_max = max(x_max, data.qpos[0])
      done_fell = bool(fell_fn(vec))
      done_goal = data.qpos[0] >= sim.terrain.goal_x and not done_fell
      if done_fell or done_goal:
        break
    out["success"][e], out["fell"][e], out["steps"][e] = done_goal, done_fell, steps
    out["distance"][e] = np.clip((x_max - start_x) / (sim.terrain.goal_x - start_x), 0.0, 1.0)
    out["speed"][e] = (data.qpos[0] - start_x) / max(steps, 1) / env.dt
    out["end_x"][e], out["start_x"][e] = data.qpos[0], start_x
    out["end_y"][e], out["end_yaw"][e] = data.qpos[1], float(robot_state.yaw_of(data.qpos[3:7]))
  first = jax.tree.map(lambda a: np.asarray(a[0]), starts.pipeline_state.terrain)
  return evaluate.Episodes(success=out["success"].astype(bool), distance=out["distance"],
                           fell=out["fell"].astype(bool), steps=out["steps"].astype(int),
                           speed=out["speed"],
                           artifact_x=np.asarray(starts.pipeline_state.terrain.artifact_start[:, 0]),
                           artifact_end_x=np.asarray(starts.pipeline_state.terrain.artifact_end[:, 0]),
                           end_x=out["end_x"], start_x=out["start_x"], end_y=out["end_y"],
                           end_yaw=out["end_yaw"],
                           trajectory=np.stack(trajectory), heights=first.heights)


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
                 help="policy.npz written by mjx_setup.export (default: the shipped walk's)")
  p.add_argument("--checkpoint", default=str(paths.shipped_path("walk")),
                 help="the checkpoint it was exported from (for its env config: terrain, starts; "
                      "default: the shipped walk)")
  p.add_argument("--episodes", type=int, default=100, help="episodes, run one after another")
  p.add_argument("--horizon", type=int, default=None, help="policy steps (default: episode_length)")
  p.add_argument("--seed", type=int, default=123, help="PRNG seed of the starts (as eval.py)")
  p.add_argument("--record", action="store_true",
                 help="also store the results in --checkpoint's manifest.json (key 'native_c_replay')")
  p.add_argument("--json", action="store_true", help="end with one JSON line of the results")
  args = p.parse_args(argv)
  policy = export.NumpyPolicy(args.policy)
  manifest_cfg = training.checkpoint_config(args.checkpoint)
  env = env_lib.BipedEnv(training.eval_env_config(manifest_cfg.env))
  horizon = args.horizon or int(manifest_cfg.ppo.episode_length)
  result = replay(env, policy, jax.random.PRNGKey(args.seed), args.episodes, horizon).summary()
  result.update(policy=str(args.policy), seed=args.seed, horizon=horizon)
  cli.report(f"native MuJoCo C replay on {env.config.terrain}", result, args.checkpoint,
             "native_c_replay", args.record, args.json)
  return 0


if __name__ == "__main__":
  sys.exit(cli.run(main))
