"""Which gait a walking target should start from: the shipped walk, unchanged, on a reshaped gait
over its artifact, in the target's evaluation env (no assistance, the goal 3 m past).

  python scripts/gait_probe.py stairs '{"hip_lift": 0.5, "swing_knee": 0.95}' '{}'
  python scripts/gait_probe.py gaps '{"hip_amplitude": 0.3, "period": 1.0}' --difficulty 0.5

Each GAIT is a JSON object of gait overrides (sim/reference.py default_params: hip_amplitude,
period, hip_lift, swing_knee, ...) applied over the artifact file's own GAIT; '{}' is the file's
gait. The walk reward's pace and height follow the gait, as in the target's run config. The
walk's actions are PD offsets around the gait, so the same policy steps differently on each.
Prints one line per gait: success, distance, falls and where the failed runs ended (before, over
or past the artifact). The artifact files' GAIT comments cite this script's numbers (64 starts,
seed 7).
"""
from __future__ import annotations

import argparse
import json


def parse_args(argv=None):
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("terrain", help="an artifact whose file declares a walking target (no motion)")
  p.add_argument("gaits", nargs="+", metavar="GAIT", help="JSON gait overrides, e.g. '{\"hip_lift\": 0.5}'")
  p.add_argument("--difficulty", type=float, default=1.0, help="the artifact's difficulty in [0, 1]")
  p.add_argument("--episodes", type=int, default=64, help="starts per gait")
  p.add_argument("--horizon", type=int, default=None, help="control steps (default: the target's episode length)")
  p.add_argument("--seed", type=int, default=7, help="PRNG seed of the starts")
  p.add_argument("--checkpoint", default="assets/policies/walk/best", help="the policy that walks")
  return p.parse_args(argv)


def main(argv=None):
  args = parse_args(argv)
  gaits = []
  for text in args.gaits:
    try:
      gait = json.loads(text)
    except json.JSONDecodeError:
      gait = None
    if not isinstance(gait, dict):
      raise SystemExit(f"GAIT must be a JSON object of gait overrides, got {text!r}")
    gaits.append(gait)
  if not 0.0 <= args.difficulty <= 1.0:
    raise SystemExit(f"--difficulty must be in [0, 1], got {args.difficulty}")
  import jax
  from mjx_setup import artifacts
  from mjx_setup.policies import saved
  from mjx_setup.sim import env as env_lib
  from mjx_setup.sim import rollouts
  from mjx_setup.training import config as training_config
  if args.terrain not in training_config.TARGET_TERRAINS or artifacts.get(args.terrain).motion:
    walking = [n for n in training_config.TARGET_TERRAINS if not artifacts.get(n).motion]
    raise SystemExit(f"no walking target for terrain {args.terrain!r}; walking targets: {', '.join(walking)}")
  policy, _, _ = saved.load_policy(args.checkpoint)
  for gait in gaits:
    cfg = training_config.run_config("target", args.terrain)
    unknown = set(gait) - set(cfg.env.reference.keys())
    if unknown:
      raise SystemExit(f"unknown gait parameter(s) {sorted(unknown)}; known: {sorted(cfg.env.reference.keys())}")
    cfg.env.reference.update(gait)
    cfg.env.difficulty = args.difficulty
    training_config.pace_walk_reward(cfg.env, artifacts.get(args.terrain))
    env = env_lib.BipedEnv(training_config.eval_env_config(cfg.env))
    episodes = rollouts.rollout(env, policy, jax.random.PRNGKey(args.seed), args.episodes,
                                args.horizon or int(cfg.ppo.episode_length))
    print(json.dumps(dict(terrain=args.terrain, difficulty=args.difficulty, gait=gait,
                          speed=round(float(cfg.env.reward.params.speed), 3),
                          **episodes.summary(), failed_where=episodes.failed_where())), flush=True)


if __name__ == "__main__":
  main()
