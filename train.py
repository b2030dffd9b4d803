"""Train mjx_setup policies with Brax PPO on the CPU.

  python train.py walk                          # default walking policy, flat ground
  python train.py target --terrain jump         # jump target policy, guided curriculum
  python train.py walk --resume                 # continue runs/walk from its last checkpoint
  python train.py walk --num-timesteps 2000000 --num-envs 128 --config my.json
  python train.py setup --terrain jump          # setup policy (Algorithm 1), AWTV + extended reward
  python train.py setup --terrain jump --reward target_value --no-extended-reward --run-dir runs/ablation

walk and target train on Brax's ppo.train; setup on Brax's PPO pieces (networks, GAE, loss terms,
gradient update) in mjx_setup/training/setup_ppo.py, through the switching controller, with the
walk and target policies frozen (--walk-checkpoint, --target-checkpoint).

Writes to --run-dir: config.json, metrics.csv (evaluations), training.csv, tb/ (TensorBoard),
learning_curve.png, latest/ (an orbax checkpoint of (normalizer, policy, value) with manifest.json:
config, seed, env steps, wall-clock, metrics, git revision; refreshed every --checkpoint-minutes
and at the end) and best/ (the params of the best evaluation).
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys

def parse_args(argv=None):
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("kind", choices=("walk", "target", "setup"),
                 help="which policy to train: walk = the default walking policy on flat ground; "
                      "target = a terrain's target policy; setup = a terrain's setup policy "
                      "between the walk and target policies (target and setup need --terrain)")
  p.add_argument("--terrain", default=None,
                 help="target, setup: the terrain, an artifact whose file declares a target "
                      "(e.g. jump; any other name lists them)")
  p.add_argument("--run-dir", "--out", dest="out", type=pathlib.Path, default=None,
                 help="run directory (default runs/walk, runs/target_<terrain>, runs/setup_<terrain>); "
                      "a directory that holds a run is never written over: --resume continues it")
  p.add_argument("--resume", action="store_true",
                 help="continue the run in --run-dir from its latest checkpoint (step count carried on); "
                      "it takes the run's own config.json unless --config is given")
  p.add_argument("--config", default=None,
                 help="JSON file of config overrides, nested like the printed config (--print-config)")
  p.add_argument("--num-timesteps", type=int, default=None, help="total env steps of the run")
  p.add_argument("--num-envs", type=int, default=None, help="parallel envs per rollout batch")
  p.add_argument("--num-evals", type=int, default=None, help="evaluations (and log rows) over the run")
  p.add_argument("--seed", type=int, default=None, help="PRNG seed")
  p.add_argument("--checkpoint-minutes", type=float, default=None,
                 help="wall-clock minutes between checkpoints (one is also written at the end)")
  p.add_argument("--wall-clock-budget", type=float, default=None, metavar="SECONDS",
                 help="end the run before it passes this many wall-clock seconds, resumes "
                      "included: walk and target at the first evaluation after which one more "
                      "would pass it, setup before an iteration that would (default: the config's "
                      "wall_clock_budget_s, 14400 for a walking target, 7200 for its setup, "
                      "else 0: no limit)")
  p.add_argument("--host-devices", type=int, default=1, metavar="N",
                 help="walk, target: split the CPU into N JAX devices, over which Brax's PPO splits "
                      "its envs and batch (--num-envs and the batch size must be multiples of N). "
                      "Whether it pays depends on the host and the run (README, Training): time "
                      "a short run both ways (default 1)")
  p.add_argument("--no-depth", action="store_true",
                 help="do not render the depth image (the networks then see a blank image)")
  p.add_argument("--assist", type=float, default=None,
                 help="starting guided-assistance level in [0, 1] (0 = none; default: the config's, "
                      "1 for the walk, 0.5 for a walking target, 0 for the gaps and the stones); "
                      "it fades per env as episodes succeed (curriculum stage 2)")
  p.add_argument("--init-from", default=None, metavar="CHECKPOINT",
                 help="walk, target: start a new run from this checkpoint's normalizer, policy and "
                      "value (e.g. assets/policies/walk/best for a target); default: the run "
                      "config's init_checkpoint, fresh networks if empty")
  p.add_argument("--reset-action-std", type=float, default=None,
                 help="with --resume: set the policy's exploration std (pre-tanh, every state) to "
                      "this value before continuing (setup: its torques; the switch is untouched)")
  p.add_argument("--walk-checkpoint", default=None,
                 help="setup: the frozen walk policy (default: the shipped one, see --print-config)")
  p.add_argument("--target-checkpoint", default=None,
                 help="setup: the frozen target policy (default: the shipped one for --terrain)")
  p.add_argument("--reward", default=None,
                 choices=("original", "constant", "target_torque", "target_value", "awtv"),
                 help="setup: the setup policy's reward (default awtv, the paper's; the others are "
                      "the paper's alternatives)")
  p.add_argument("--no-init", action="store_true",
                 help="setup: start from random params instead of the walk policy's (ablation)")
  p.add_argument("--gait-control", action="store_true",
                 help="setup: give the setup policy one more action that scales the walk gait's "
                      "swing (0: stand in the stance pose), so it can stop and stand, not only step "
                      "in place (starts as the walk gait: the walk policy's behaviour is kept)")
  p.add_argument("--gait-scales", default=None, choices=("swing", "swing_and_residual"),
                 help="setup, with --gait-control: what the gait action g scales: the gait's swing "
                      "(default), or the swing and the policy's residual, so that g blends the "
                      "walk policy (g = 1) with a PD hold of the stance (g = 0)")
  p.add_argument("--heading-hold", type=float, nargs=2, default=None, metavar=("STANCE", "SWING"),
                 help="setup: once the target hands back, steer the walk policy's hip-yaw targets "
                      "toward the course heading, STANCE (stance leg) and SWING (swing leg) rad "
                      "per rad of heading, both >= 0 (not in the paper; default 0 0, off; docs/training.md "
                      "\"Heading hold\"); target: steer the target policy the same way, throughout, "
                      "in training and in its evaluations")
  p.add_argument("--heading-hold-lateral", type=float, default=None, metavar="RAD_PER_M",
                 help="with --heading-hold: aim the held heading back at the course's centre line, "
                      "atan(RAD_PER_M x side offset) rad toward it, instead of parallel to the "
                      "course (>= 0; default 0; not in the paper; as eval.py's)")
  p.add_argument("--start-x-from", default=None, choices=("base", "feet"),
                 help="setup: what the paper's start distance (0-2.2 m before the block) measures, "
                      "in training and its evaluations: the base's x (default) or the gap from the "
                      "feet to the block (docs/training.md \"Start distance\")")
  p.add_argument("--no-extended-reward", action="store_true",
                 help="setup: do not add the reward after the switch to the switching step (ablation)")
  p.add_argument("--extend-until", default=None, choices=("episode", "handback"),
                 help="setup: where the extended reward's sum ends: the episode's end, walk's steps "
                      "after the target hands back included (default; Algorithm 1), or the hand-back")
  p.add_argument("--reset-switch-prob", type=float, default=None,
                 help="setup, with --resume: set the setup policy's switch output to this constant "
                      "probability per step (every state; in (0, 0.5)) before continuing, e.g. "
                      "after a stage trained with a near-zero switch probability")
  p.add_argument("--print-config", action="store_true", help="print the resolved config and exit")
  return p.parse_args(argv)


def set_run_limits(cfg, args):
  """--checkpoint-minutes and --wall-clock-budget, which every kind of run takes."""
  if args.checkpoint_minutes is not None:
    cfg.checkpoint_minutes = args.checkpoint_minutes
  if args.wall_clock_budget is not None:
    if args.wall_clock_budget < 0:
      raise ValueError(f"--wall-clock-budget must be >= 0 seconds, got {args.wall_clock_budget}")
    cfg.wall_clock_budget_s = args.wall_clock_budget


def heading_hold_gains(args) -> tuple:
  """--heading-hold's (stance, swing) gains, with --heading-hold-lateral's third if given."""
  if args.heading_hold_lateral is None:
    return tuple(args.heading_hold)
  if args.heading_hold is None:
    raise ValueError("--heading-hold-lateral goes with --heading-hold")
  if not args.heading_hold_lateral >= 0.0:
    raise ValueError(f"--heading-hold-lateral must be >= 0 (rad per m), got {args.heading_hold_lateral}")
  return (*args.heading_hold, args.heading_hold_lateral)


def run_dir(args) -> pathlib.Path:
  """--run-dir, or the kind's default under runs/."""
  return args.out or pathlib.Path("runs") / (args.kind if args.kind == "walk" else
                                             f"{args.kind}_{args.terrain}")


def config_file(args, out: pathlib.Path):
  """--config, or on --resume the run's own config.json: a resumed run goes on under the config
  it was started with."""
  if args.config is None and args.resume and (out / "config.json").is_file():
    return out / "config.json"
  return args.config


def setup_config(args, config_path):
  """The setup run's config from its defaults, the config file and the flags."""
  import math
  from mjx_setup.training import config as training_config
  from mjx_setup.training import setup_config
  from mjx_setup.training import setup_ppo
  for flag in ("no_depth", "assist"):
    if getattr(args, flag) not in (None, False):
      raise ValueError(f"--{flag.replace('_', '-')} does not apply to setup (its env is the walk "
                       "policy's, with no curriculum)")
  if args.init_from is not None:
    raise ValueError("--init-from applies to walk and target; a setup policy starts from its walk "
                     "checkpoint (--walk-checkpoint; --no-init for fresh networks)")
  cfg = setup_config.run_config(args.terrain)
  if config_path:
    training_config.merge_config(cfg, training_config.load_run_config_overrides(config_path))
  for flag, key in (("num_timesteps", "num_timesteps"), ("num_envs", "num_envs"), ("seed", "seed")):
    if getattr(args, flag) is not None:
      cfg.ppo[key] = getattr(args, flag)
  if args.num_evals is not None:
    iterations = math.ceil(cfg.ppo.num_timesteps / setup_ppo.env_steps_per_iteration(cfg))
    cfg.ppo.eval_every = max(1, math.ceil(iterations / max(args.num_evals, 1)))
  set_run_limits(cfg, args)
  for flag in ("walk_checkpoint", "target_checkpoint"):
    if getattr(args, flag) is not None:
      cfg[flag] = getattr(args, flag)
  if args.reward is not None:
    cfg.reward.name = args.reward
  if args.no_init:
    cfg.init = "random"
  if args.gait_control:
    cfg.gait_control = True
  if args.gait_scales is not None:
    cfg.gait_scales = args.gait_scales
  if args.heading_hold is not None or args.heading_hold_lateral is not None:
    cfg.heading_hold = heading_hold_gains(args)
  if args.start_x_from is not None:
    cfg.start_x_from = args.start_x_from
  if args.no_extended_reward:
    cfg.reward.extended = False
  if args.extend_until is not None:
    cfg.reward.extend_until = args.extend_until
  setup_config.check_config(cfg)
  return cfg


def main(argv=None):
  args = parse_args(argv)
  from mjx_setup import cli  # heavy imports after --help
  if args.host_devices != 1:
    if args.kind == "setup":
      raise ValueError("--host-devices applies to walk and target (the setup loop runs on one device)")
    cli.use_host_devices(args.host_devices)   # before anything starts JAX's backend
  from mjx_setup.training import config as training_config
  from mjx_setup.training import ppo as training_ppo
  cli.use_compilation_cache()

  if args.kind in ("target", "setup") and args.terrain is None:
    raise ValueError(f"{args.kind} needs --terrain (one of: {', '.join(training_config.TARGET_TERRAINS)})")
  if args.kind != "setup":
    for flag in ("walk_checkpoint", "target_checkpoint", "reward", "no_init", "gait_control",
                 "gait_scales", "start_x_from", "no_extended_reward", "extend_until",
                 "reset_switch_prob"):
      if getattr(args, flag) not in (None, False):
        raise ValueError(f"--{flag.replace('_', '-')} applies to setup only")
  out = run_dir(args)
  config_path = config_file(args, out)
  if args.kind == "setup":
    from mjx_setup.training import setup_ppo
    cfg = setup_config(args, config_path)
    if args.print_config:
      print(cfg.to_json(indent=2))
      return 0
    _, metrics = setup_ppo.train(cfg, out, resume=args.resume,
                                 reset_switch_prob=args.reset_switch_prob,
                                 reset_action_std=args.reset_action_std)
    print(json.dumps({"out": str(out), **metrics}))
    return 0
  cfg = training_config.load_run_config(config_path, args.kind, args.terrain)
  for flag, key in (("num_timesteps", "num_timesteps"), ("num_envs", "num_envs"),
                    ("num_evals", "num_evals"), ("seed", "seed")):
    value = getattr(args, flag)
    if value is not None:
      cfg.ppo[key] = value
  set_run_limits(cfg, args)
  if args.heading_hold is not None or args.heading_hold_lateral is not None:
    if args.kind != "target":
      raise ValueError("--heading-hold applies to target and setup")
    from mjx_setup.sim import actuation
    cfg.env.heading_hold = actuation.heading_hold(heading_hold_gains(args), from_handback=False)
    actuation.check_heading_hold(cfg.env.heading_hold, cfg.env.actuation)
  if args.init_from is not None:
    if args.resume:
      raise ValueError("--init-from starts a new run; --resume continues one from its own checkpoint")
    cfg.init_checkpoint = args.init_from
  if args.no_depth:
    cfg.env.depth = "off"
  if args.assist is not None:
    if not 0.0 <= args.assist <= 1.0:
      raise ValueError(f"--assist must be in [0, 1], got {args.assist}")
    cfg.env.assist.level = args.assist
  if args.print_config:
    print(cfg.to_json(indent=2))
    return 0
  _, metrics = training_ppo.train(cfg, out, resume=args.resume, reset_action_std=args.reset_action_std)
  print(json.dumps({"out": str(out), **{k: metrics[k] for k in sorted(metrics) if k.startswith("eval/episode_")
                                         and not k.endswith("_std")}}))
  return 0


if __name__ == "__main__":
  import os   # before jax: a program loaded back from the compilation cache logs a spurious XLA:CPU
  os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")   # "machine type" error per load; fatal only
  from mjx_setup import cli
  sys.exit(cli.run(main))
