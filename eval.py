"""Evaluate mjx_setup policies: N episodes in one jitted batch from the paper's start distribution.

  python eval.py walk --checkpoint runs/walk/latest --episodes 100 --json
  python eval.py target --terrain jump --checkpoint runs/target_jump/latest --json \
      --walk-checkpoint assets/walk_in_progress/latest --value-check

walk: the walk policy alone on flat ground; Success % = walked to the goal (10 m) without falling.
target: a target policy alone from its own start distribution in front of the full artifact;
Success % = tau_theta (artifact traversed, both feet down) held for the run's settle time.
Distance % is the share of the start-to-goal length covered (for a target: to the artifact's end).
With --walk-checkpoint, target also runs the paper's "No Setup Policy" row: from the paper's start
distribution the walk policy acts until the oracle detects the artifact, then the target policy
(back to walk at tau_theta); Success % = reached the goal past the artifact. --value-check measures
the target value function's TD error on its own states and on the walk policy's near the artifact.
With --json the last stdout line is {"success": %, "distance": %, ...} (target: with "no_setup"
{"success": %, "distance": %} and "value_check" when asked).
"""
from __future__ import annotations

import argparse
import pathlib
import sys


def parse_args(argv=None):
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("kind", choices=("walk", "target"),
                 help="walk: the default policy alone on flat ground; target: a target policy alone")
  p.add_argument("--terrain", default=None, help="target: its terrain (jump)")
  p.add_argument("--checkpoint", type=pathlib.Path, default=None,
                 help="checkpoint directory (with manifest.json and params/); default "
                      "runs/walk/latest or runs/target_<terrain>/latest")
  p.add_argument("--episodes", type=int, default=100, help="episodes, all run in one batch")
  p.add_argument("--horizon", type=int, default=None,
                 help="policy steps per episode (default: the run's episode_length; 1200 for "
                      "No Setup Policy)")
  p.add_argument("--seed", type=int, default=123, help="PRNG seed of the starts and terrains")
  p.add_argument("--stochastic", action="store_true", help="sample actions instead of the mean")
  p.add_argument("--gif", type=pathlib.Path, default=None,
                 help="also write an animated GIF of the first episode here (needs OpenGL: OSMesa/EGL)")
  p.add_argument("--record", action="store_true",
                 help="also store the results in the checkpoint's manifest.json (key 'evaluation', "
                      "or 'evaluation_stochastic' with --stochastic)")
  p.add_argument("--walk-checkpoint", type=pathlib.Path, default=None,
                 help="target: also evaluate No Setup Policy (walk policy, then this target policy)")
  p.add_argument("--value-check", action="store_true",
                 help="target (with --walk-checkpoint): TD error of the target's value function on "
                      "its own states and on the walk policy's near the artifact")
  p.add_argument("--json", action="store_true", help="end with one JSON line of the results")
  return p.parse_args(argv)


def main(argv=None):
  args = parse_args(argv)
  if args.gif:   # before MuJoCo is imported: its offscreen renderer picks the GL backend then
    import os
    os.environ.setdefault("MUJOCO_GL", "osmesa")
  import jax
  import numpy as np
  from mjx_setup import env as env_lib
  from mjx_setup import cli, evaluate, reference, training

  if args.kind == "target" and args.terrain is None:
    raise ValueError("target needs --terrain (one of: jump)")
  if args.value_check and args.walk_checkpoint is None:
    raise ValueError("--value-check needs --walk-checkpoint (the walk policy's states)")
  if args.kind == "walk" and args.walk_checkpoint is not None:
    raise ValueError("--walk-checkpoint goes with target (the No Setup Policy row), not walk")
  checkpoint = args.checkpoint or pathlib.Path("runs") / (
      "walk" if args.kind == "walk" else f"target_{args.terrain}") / "latest"
  policy, cfg, manifest = training.load_policy(checkpoint, deterministic=not args.stochastic)
  trained_as = cfg.get("kind", "walk")
  if trained_as != args.kind or (args.kind == "target" and cfg.env.terrain != args.terrain):
    raise ValueError(f"{checkpoint} holds a {trained_as} policy for terrain {cfg.env.terrain!r}, "
                     f"not a {args.kind} policy{' for ' + repr(args.terrain) if args.terrain else ''}")
  env = env_lib.BipedEnv(training.eval_env_config(cfg.env))   # full terrain, no curriculum
  horizon = args.horizon or int(cfg.ppo.episode_length)
  episodes = evaluate.rollout(env, policy, jax.random.PRNGKey(args.seed), args.episodes, horizon)
  result = episodes.summary()
  if args.gif:
    from mjx_setup import render
    frames = render.episode_gif(env.grid, episodes.heights, episodes.trajectory, args.gif)
    print(f"wrote {args.gif} ({frames} frames of episode 0)")
  result.update(checkpoint=str(checkpoint), env_steps=manifest.get("env_steps"),
                terrain=cfg.env.terrain, seed=args.seed, horizon=horizon)
  if args.kind == "walk":
    result.update(reference_speed=round(reference.speed(cfg.env.reference), 3))
  if args.kind == "target" and args.walk_checkpoint is not None:
    from mjx_setup import system, value_check
    setup, system_env = system.load(args.walk_checkpoint, checkpoint)
    no_setup, switches = system.rollout(system_env, setup, jax.random.PRNGKey(args.seed),
                                        args.episodes, int(args.horizon or 1200))
    result["no_setup"] = system.switch_summary(no_setup, switches)
    print(f"no setup policy on {cfg.env.terrain}: Success {result['no_setup']['success']:.1f}%  "
          f"Distance {result['no_setup']['distance']:.1f}%  (paper: 1.5% / 51.3%)")
    if args.value_check:
      result["value_check"] = value_check.check(args.walk_checkpoint, checkpoint,
                                                jax.random.PRNGKey(args.seed + 1), args.episodes)
      print(f"value check: {result['value_check']}")
  result.update(actions="sampled" if args.stochastic else "mean")
  cli.report(f"{args.kind} on {cfg.env.terrain} ({result['actions']} actions)", result, checkpoint,
             "evaluation_stochastic" if args.stochastic else "evaluation", args.record, args.json)
  return 0


if __name__ == "__main__":
  from mjx_setup import cli
  sys.exit(cli.run(main))
