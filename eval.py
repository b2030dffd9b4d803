"""Evaluate mjx_setup policies: N episodes in one jitted batch from the paper's start distribution.

  python eval.py walk --checkpoint runs/walk/latest --episodes 100 --json

Prints Success % (reached the goal without falling) and Distance % (share of the start-to-goal
length covered); with --json the last stdout line is {"success": %, "distance": %, ...}.
"""
from __future__ import annotations

import argparse
import pathlib
import sys


def parse_args(argv=None):
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("kind", choices=("walk",), help="walk: the default policy alone on its terrain")
  p.add_argument("--checkpoint", type=pathlib.Path, default=pathlib.Path("runs/walk/latest"),
                 help="checkpoint directory (with manifest.json and params/)")
  p.add_argument("--episodes", type=int, default=100, help="episodes, all run in one batch")
  p.add_argument("--horizon", type=int, default=None,
                 help="policy steps per episode (default: the run's episode_length)")
  p.add_argument("--seed", type=int, default=123, help="PRNG seed of the starts and terrains")
  p.add_argument("--stochastic", action="store_true", help="sample actions instead of the mean")
  p.add_argument("--gif", type=pathlib.Path, default=None,
                 help="also write an animated GIF of the first episode here (needs OpenGL: OSMesa/EGL)")
  p.add_argument("--record", action="store_true",
                 help="also store the results in the checkpoint's manifest.json (key 'evaluation')")
  p.add_argument("--json", action="store_true", help="end with one JSON line of the results")
  return p.parse_args(argv)


def main(argv=None):
  args = parse_args(argv)
  if args.gif:   # before MuJoCo is imported: its offscreen renderer picks the GL backend then
    import os
    os.environ.setdefault("MUJOCO_GL", "osmesa")
  import jax
  from mjx_setup import env as env_lib
  from mjx_setup import cli, evaluate, reference, training

  policy, cfg, manifest = training.load_policy(args.checkpoint, deterministic=not args.stochastic)
  env = env_lib.BipedEnv(training.eval_env_config(cfg.env))   # no guided assistance
  horizon = args.horizon or int(cfg.ppo.episode_length)
  episodes = evaluate.rollout(env, policy, jax.random.PRNGKey(args.seed), args.episodes, horizon)
  result = episodes.summary()
  if args.gif:
    from mjx_setup import render
    frames = render.episode_gif(env.grid, episodes.heights, episodes.trajectory, args.gif)
    print(f"wrote {args.gif} ({frames} frames of episode 0)")
  result.update(checkpoint=str(args.checkpoint), env_steps=manifest.get("env_steps"),
                terrain=cfg.env.terrain, seed=args.seed, horizon=horizon,
                reference_speed=round(reference.speed(cfg.env.reference), 3))
  cli.report(f"{args.kind} on {cfg.env.terrain}", result, args.checkpoint, "evaluation",
             args.record, args.json)
  return 0


if __name__ == "__main__":
  from mjx_setup import cli
  sys.exit(cli.run(main))
