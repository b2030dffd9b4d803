"""Train mjx_setup policies with Brax PPO on the CPU.

  python train.py walk                          # default walking policy, flat ground
  python train.py target --terrain jump         # jump target policy, guided curriculum
  python train.py walk --out runs/walk --resume # continue a stopped run from its last checkpoint
  python train.py walk --num-timesteps 2000000 --num-envs 128 --config my.json

Writes to --out: config.json, metrics.csv, tb/ (TensorBoard), learning_curve.png and latest/
(an orbax checkpoint of (normalizer, policy, value) with manifest.json: config, seed, env steps,
wall-clock, metrics, git revision), refreshed every --checkpoint-minutes and at the end.
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys

def parse_args(argv=None):
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("kind", choices=("walk", "target"),
                 help="which policy to train: walk = the default walking policy on flat ground; "
                      "target = a terrain's target policy (needs --terrain)")
  p.add_argument("--terrain", default=None,
                 help="target: the terrain whose target policy to train (jump)")
  p.add_argument("--out", type=pathlib.Path, default=None,
                 help="run directory (default runs/walk, runs/target_<terrain>)")
  p.add_argument("--resume", action="store_true",
                 help="continue the run in --out from its latest checkpoint (step count carried on)")
  p.add_argument("--config", default=None,
                 help="JSON file of config overrides, nested like the printed config (--print-config)")
  p.add_argument("--num-timesteps", type=int, default=None, help="total env steps of the run")
  p.add_argument("--num-envs", type=int, default=None, help="parallel envs per rollout batch")
  p.add_argument("--num-evals", type=int, default=None, help="evaluations (and log rows) over the run")
  p.add_argument("--seed", type=int, default=None, help="PRNG seed")
  p.add_argument("--checkpoint-minutes", type=float, default=None,
                 help="wall-clock minutes between checkpoints (one is also written at the end)")
  p.add_argument("--no-depth", action="store_true",
                 help="do not render the depth image (the networks then see a blank image)")
  p.add_argument("--assist", type=float, default=None,
                 help="starting guided-assistance level in [0, 1] (default 1; 0 = none); it "
                      "fades per env as episodes succeed (curriculum stage 2)")
  p.add_argument("--reset-action-std", type=float, default=None,
                 help="with --resume: set the policy's exploration std (pre-tanh, every state) to "
                      "this value before continuing")
  p.add_argument("--print-config", action="store_true", help="print the resolved config and exit")
  return p.parse_args(argv)


def main(argv=None):
  args = parse_args(argv)
  from mjx_setup import training  # heavy imports after --help

  if args.kind == "target" and args.terrain is None:
    raise ValueError("target needs --terrain (one of: jump)")
  cfg = training.load_run_config(args.config, args.kind, args.terrain)
  for flag, key in (("num_timesteps", "num_timesteps"), ("num_envs", "num_envs"),
                    ("num_evals", "num_evals"), ("seed", "seed")):
    value = getattr(args, flag)
    if value is not None:
      cfg.ppo[key] = value
  if args.checkpoint_minutes is not None:
    cfg.checkpoint_minutes = args.checkpoint_minutes
  if args.no_depth:
    cfg.env.depth = "off"
  if args.assist is not None:
    if not 0.0 <= args.assist <= 1.0:
      raise ValueError(f"--assist must be in [0, 1], got {args.assist}")
    cfg.env.assist.level = args.assist
  if args.print_config:
    print(cfg.to_json(indent=2))
    return 0
  out = args.out or pathlib.Path("runs") / (args.kind if args.kind == "walk" else
                                            f"target_{args.terrain}")
  _, metrics = training.train(cfg, out, resume=args.resume, reset_action_std=args.reset_action_std)
  print(json.dumps({"out": str(out), **{k: metrics[k] for k in sorted(metrics) if k.startswith("eval/episode_")
                                         and not k.endswith("_std")}}))
  return 0


if __name__ == "__main__":
  from mjx_setup import cli
  sys.exit(cli.run(main))
