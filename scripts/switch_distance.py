"""Where can the target policy take over straight from the walk? "No Setup Policy" with the
oracle's detection distance swept.

  python scripts/switch_distance.py --distances 0.7 0.85 1.0 1.15 1.5 --json

The paper's "No Setup Policy" row hands from the walk policy to the target policy the moment the
oracle detects the artifact (ours: 1.5 m before it, docs/simulation.md, "Oracle"). Run with the detection
distance d instead, it measures the switch a setup policy initialised from the walk policy could
learn first, before any setting up: keep walking to d, then switch (starts nearer than d switch
at once, standing). Each distance is one jitted batch of the system (system_rollout.rollout) on the same
starts (eval.py single's seed), so the rows compare. Writes switch_distance_<terrain>.md/.json to
--out; with --json the last stdout line is {"<d>": {"success": %, "distance": %, ...}, ...}.
"""
from __future__ import annotations

import argparse
import json
import pathlib


def parse_args(argv=None):
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--walk-checkpoint", type=pathlib.Path, default=pathlib.Path("assets/policies/walk/best"),
                 help="the walk (default) policy")
  p.add_argument("--target-checkpoint", type=pathlib.Path,
                 default=pathlib.Path("assets/policies/target_jump/latest"),
                 help="the target policy (its terrain is the one run)")
  p.add_argument("--distances", type=float, nargs="+", default=[0.7, 0.85, 1.0, 1.15, 1.5],
                 help="detection distances (m before the artifact), each > 0")
  p.add_argument("--episodes", type=int, default=100, help="runs per distance, in one batch")
  p.add_argument("--horizon", type=int, default=1200, help="control steps per run (eval.py single's)")
  p.add_argument("--seed", type=int, default=123, help="PRNG seed of the starts (123: eval.py single's)")
  p.add_argument("--out", type=pathlib.Path, default=pathlib.Path("docs/results/switch_distance"),
                 help="directory for the table")
  p.add_argument("--json", action="store_true", help="end with one JSON line of the results")
  return p.parse_args(argv)


def table(rows: dict) -> str:
  lines = ["| detection distance (m) | Success % | Distance % | fell before / over / past the artifact % "
           "| mean switch x (m) |", "|---|---|---|---|---|"]
  for d, r in rows.items():
    w = r["failed_where"]
    lines.append(f"| {d} | {r['success']} | {r['distance']} | {w['before']} / {w['over']} / {w['past']} "
                 f"| {r['mean_switch_x']} |")
  return "\n".join(lines)


def main(argv=None):
  args = parse_args(argv)
  bad = [d for d in args.distances if not d > 0.0]
  if bad:
    raise ValueError(f"--distances must be > 0 m, got {bad}")
  if args.episodes < 1:
    raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
  import jax
  from mjx_setup.policies import system
  from mjx_setup.policies import system_rollout
  from mjx_setup.sim import env as env_lib

  setup, env = system.load(args.walk_checkpoint, args.target_checkpoint)
  rows = {}
  for d in args.distances:
    cfg = env.config.copy_and_resolve_references()
    cfg.detection_distance = d
    result, switches = system_rollout.rollout(env_lib.BipedEnv(cfg), setup, jax.random.PRNGKey(args.seed),
                                      args.episodes, args.horizon)
    rows[str(d)] = system_rollout.switch_summary(result, switches)
    print(f"detection {d} m: {rows[str(d)]}", flush=True)
  md = (f"No Setup Policy on {env.config.terrain}, the oracle's detection distance swept "
        f"({args.episodes} runs each, seed {args.seed}; walk {args.walk_checkpoint}, "
        f"target {args.target_checkpoint})\n\n{table(rows)}\n")
  print(md)
  args.out.mkdir(parents=True, exist_ok=True)
  stem = args.out / f"switch_distance_{env.config.terrain}"
  stem.with_suffix(".md").write_text(md)
  stem.with_suffix(".json").write_text(json.dumps({"walk": str(args.walk_checkpoint),
                                                   "target": str(args.target_checkpoint),
                                                   "episodes": args.episodes, "seed": args.seed,
                                                   "rows": rows}, indent=1))
  if args.json:
    print(json.dumps(rows))


if __name__ == "__main__":
  main()
