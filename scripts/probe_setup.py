"""Probe a setup policy: where it goes, what AWTV pays it there, and what a switch rule would give.

  python scripts/probe_setup.py assets/policies/setup_jump/best --mode never
  python scripts/probe_setup.py runs/setup_basin1/latest --mode rule --episodes 100 --horizon 1200
  python scripts/probe_setup.py runs/setup_basin1/latest --mode never \\
      --start-states runs/states/gait1_at_0.5-0.9.npz --horizon 300

One jitted rollout of the switching system (the setup checkpoint with its walk and target
policies) from the paper's starts (or from stored snapshots, or nominal standing starts at other
distances), in which the switch comes from --mode:
  never   the setup policy never hands over (where does it go, what does it earn?)
  policy  its own switch output tau_phi (as eval.py single)
  rule    a hand rule: after --rule-min-setup-steps setup steps, within --rule-near..--rule-far m
          of the block, slower than --rule-speed and within --rule-yaw of facing it. The minimum
          matters: the paper's starts stand still, so a rule allowed at the first step switches at
          once in every run that starts near the block, which is No Setup's behaviour
          (docs/history.md, "Setup policy")
  stand   never switches, and acts with no residual and the gait amplitude at -1 (a PD hold of the
          gait's stance; needs a gait-control setup policy)
Prints one JSON line: success / fell / switched, where it switched, the setup steps' distance,
|yaw| and base speed over the last third of the horizon (25/50/75%), the gait scale and switch
probability the policy outputs, AWTV per setup step by time window with the target's value,
|TD error|, distance, speed and gait scale there, and the extended reward (AWTV summed from the
switch on) of successful and failed switches.
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

WINDOWS = ((0, 5), (5, 20), (20, 60), (60, 150), (150, 400), (400, None))


def parse_args(argv=None):
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("checkpoint", help="a setup policy checkpoint (train.py setup's latest/ or best/)")
  p.add_argument("--mode", choices=("never", "policy", "rule", "stand"), default="never",
                 help="where the switch comes from (see above)")
  p.add_argument("--episodes", type=int, default=64, help="runs, in one batch")
  p.add_argument("--horizon", type=int, default=600, help="control steps per run")
  p.add_argument("--seed", type=int, default=123, help="PRNG seed (123: eval.py single's starts)")
  p.add_argument("--target-checkpoint", default=None,
                 help="the frozen target policy (default: the one in the checkpoint's config)")
  p.add_argument("--start-states", default=None,
                 help="start every run from these snapshots (.npz, start_states.save) instead")
  p.add_argument("--start-x", type=float, nargs=2, default=None, metavar=("NEAR", "FAR"),
                 help="nominal standing starts this far (m) before the block instead of 0-2.2")
  p.add_argument("--start-yaw", type=float, default=None, help="with --start-x: |yaw| range (rad)")
  p.add_argument("--training-env", action="store_true",
                 help="run in the training env (on past the goal), as the extended reward sees it")
  p.add_argument("--rule-near", type=float, default=0.0, help="rule: nearest distance (m)")
  p.add_argument("--rule-far", type=float, default=1.3, help="rule: farthest distance (m)")
  p.add_argument("--rule-speed", type=float, default=0.05, help="rule: speed below this (m/s)")
  p.add_argument("--rule-vx", action="store_true",
                 help="rule: the speed is |forward velocity| (world x) instead of |v_xy|")
  p.add_argument("--rule-yaw", type=float, default=3.2, help="rule: |yaw| below this (rad)")
  p.add_argument("--rule-min-setup-steps", type=int, default=20,
                 help="rule: setup steps before the rule may fire")
  p.add_argument("--gait-ramp", type=float, nargs=2, default=None, metavar=("FROM", "TO"),
                 help="override the setup policy's gait action: full gait farther than FROM m "
                      "before the block, the stance nearer than TO, linear between (a designed "
                      "stop, to see whether shortening the gait could bring the robot still; "
                      "needs a gait-control setup policy)")
  return p.parse_args(argv)


def main(argv=None):
  args = parse_args(argv)
  import jax
  import jax.numpy as jnp
  import ml_collections
  import numpy as np
  from mjx_setup.policies import checkpoints
  from mjx_setup.policies import controller
  from mjx_setup.policies import setup as setup_lib
  from mjx_setup.policies import system
  from mjx_setup.sim import actuation
  from mjx_setup.sim import env as env_lib
  from mjx_setup.sim import robot_state
  from mjx_setup.sim import rollouts
  from mjx_setup.training import setup_ppo
  from mjx_setup.training import setup_rewards

  if args.episodes < 1 or args.horizon < 2:
    raise ValueError(f"need --episodes >= 1 and --horizon >= 2, got {args.episodes}, {args.horizon}")
  cfg = ml_collections.ConfigDict(checkpoints.read_manifest(args.checkpoint)["config"])
  if cfg.get("kind") != "setup":
    raise ValueError(f"{args.checkpoint} holds a {cfg.get('kind', 'walk')} policy, not a setup policy")
  if args.target_checkpoint:
    cfg.target_checkpoint = args.target_checkpoint
  if (args.mode == "stand" or args.gait_ramp) and not cfg.get("gait_control", False):
    raise ValueError("--mode stand and --gait-ramp need a setup policy trained with gait_control")
  if args.gait_ramp and not args.gait_ramp[0] > args.gait_ramp[1]:
    raise ValueError(f"--gait-ramp FROM TO needs FROM > TO, got {args.gait_ramp}")
  setup, _ = setup_lib.load(cfg.walk_checkpoint, cfg.target_checkpoint, args.checkpoint)
  frozen, _, walk_cfg, target_cfg, _ = setup_lib.load_frozen(cfg)
  env_cfg = (setup_ppo.training_env_config if args.training_env else setup_lib.system_env_config)(
      cfg, walk_cfg, target_cfg)
  env_cfg.start_states, env_cfg.start_states_share = "", 0.0
  if args.start_states:
    env_cfg.start_states, env_cfg.start_states_share = args.start_states, 1.0
  if args.start_x:
    env_cfg.start_x = tuple(args.start_x)
    if args.start_yaw is not None:
      env_cfg.start_yaw = args.start_yaw
  env = env_lib.BipedEnv(env_cfg)
  target_value = setup_lib.make_networks(env, walk_cfg, target_cfg).target_value_apply
  gamma = float(target_cfg.ppo.discounting)
  switch = system.switch_roles(env)
  n, h = args.episodes, args.horizon

  def act(policies, state, key):
    outputs = controller.role_outputs(setup.apply_fn, policies, state.obs)
    sim = state.pipeline_state
    qpos, qvel = sim.data.qpos, sim.data.qvel
    d = sim.terrain.artifact_start[:, 0] - qpos[:, 0]
    logit = outputs[controller.SETUP, :, -1]
    if args.mode in ("never", "stand"):
      logit = -jnp.ones_like(logit)
    elif args.mode == "rule":
      speed = jnp.abs(qvel[:, 0]) if args.rule_vx else jnp.linalg.norm(qvel[:, :2], axis=1)
      fire = ((state.info["setup_steps"] >= args.rule_min_setup_steps) & (d >= args.rule_near)
              & (d <= args.rule_far) & (speed < args.rule_speed)
              & (jnp.abs(robot_state.yaw_of(qpos[:, 3:7])) < args.rule_yaw))
      logit = jnp.where(fire, 1.0, -1.0)
    setup_out = outputs[controller.SETUP]
    state = switch(state, logit)
    role = state.info["role"]
    action = setup.distribution.mode(controller.select(outputs, role)[:, :-1])
    gait = jnp.tanh(setup_out[:, env.mj_model.nu]) if env.action_size > env.mj_model.nu else 0.0 * logit
    if args.mode == "stand":
      action = jnp.zeros_like(action).at[:, -1].set(-1.0)
    if args.gait_ramp:
      far, near = args.gait_ramp
      gait = jnp.clip((d - near) / (far - near), 0.0, 1.0) - 1.0
      action = action.at[:, -1].set(jnp.where(role == controller.SETUP, gait, action[:, -1]))
    info = {**state.info, "setup_steps": state.info["setup_steps"] + (role == controller.SETUP),
            "p_switch": jax.nn.sigmoid(setup_out[:, -1]), "gait_scale": actuation.gait_scale(gait)}
    return action, state.replace(info=info)

  def record(state):
    sim = state.pipeline_state
    return dict(value=target_value(*frozen.target_value, state.obs),
                target_reward=state.metrics["target_reward"],    # of the step into this state
                d=sim.terrain.artifact_start[:, 0] - sim.data.qpos[:, 0],
                yaw=robot_state.yaw_of(sim.data.qpos[:, 3:7]),
                speed=jnp.linalg.norm(sim.data.qvel[:, :2], axis=1),
                role=state.info["role"], p_switch=state.info["p_switch"],
                gait_scale=state.info["gait_scale"])

  info = {**system.initial_info(n), "setup_steps": jnp.zeros(n, jnp.int32),
          "p_switch": jnp.zeros(n), "gait_scale": jnp.ones(n)}
  run = rollouts.make_run(env, act, n, h, info, record)
  episodes, final = run(setup.policies, jax.random.PRNGKey(args.seed))
  rec = episodes.recorded
  alive = np.arange(h)[:, None] < episodes.steps[None, :]
  setup_step = alive & (rec["role"] == controller.SETUP)
  quartiles = lambda x: [round(float(v), 2) for v in np.percentile(x, [25, 50, 75])]
  switched = np.isfinite(final["switch_x"])
  out = dict(mode=args.mode, episodes=n, horizon=h,
             success=round(100.0 * float(episodes.success.mean()), 1),
             fell=round(100.0 * float(episodes.fell.mean()), 1),
             switched=round(100.0 * float(switched.mean()), 1))
  if switched.any():
    out["switch_m_before_block"] = quartiles((episodes.artifact_x - final["switch_x"])[switched])
  late = setup_step & (np.arange(h)[:, None] >= 2 * h // 3)
  if late.any():
    out["late"] = dict(m_before_block=quartiles(rec["d"][late]),
                       abs_yaw_deg=quartiles(np.degrees(np.abs(rec["yaw"][late]))),
                       speed=quartiles(rec["speed"][late]), gait_scale=quartiles(rec["gait_scale"][late]))
  if setup_step.any():
    out["p_switch"] = round(float(rec["p_switch"][setup_step].mean()), 4)

  # AWTV of step t (s_t -> s_t+1), as setup_rewards.reward computes it in training.
  value, next_value = rec["value"][:-1], np.where(alive[1:], rec["value"][1:], 0.0)
  scores = setup_rewards.StepScores(target_reward=rec["target_reward"][1:], value=value,
                                    next_value=next_value, setup_action=None, target_action=None)
  td = np.asarray(setup_rewards.td_error(scores, gamma))
  awtv = np.where(alive[:-1], np.asarray(setup_rewards.awtv_weight(td, cfg.reward.alpha))
                  * cfg.reward.beta * value, 0.0)
  decided = setup_step[:-1]
  windows = {}
  for start, end in WINDOWS:
    mask = decided.copy()
    mask[:start] = False
    if end is not None:
      mask[end:] = False
    if mask.any():
      windows[f"{start}-{end or h}"] = dict(
          awtv=round(float(awtv[mask].mean()), 3), value=round(float(value[mask].mean()), 1),
          abs_td=round(float(np.abs(td[mask]).mean()), 2),
          m_before_block=round(float(np.median(rec["d"][:-1][mask])), 2),
          speed=round(float(np.median(rec["speed"][:-1][mask])), 2),
          gait_scale=round(float(np.median(rec["gait_scale"][:-1][mask])), 2))
  out["awtv_by_setup_step"] = windows
  first_target = np.argmax(rec["role"] == controller.TARGET, axis=0)
  extended = np.array([awtv[t:, i].sum() for i, t in enumerate(first_target)])
  for name, mask in (("succeeded", switched & episodes.success), ("failed", switched & ~episodes.success)):
    if mask.any():
      out[f"extended_reward_{name}"] = dict(runs=int(mask.sum()), median=round(float(np.median(extended[mask])), 1))
  print(json.dumps(out))
  return 0


if __name__ == "__main__":
  from mjx_setup import cli
  sys.exit(cli.run(main))
