"""The sequence evaluation's speed, side by side in one run (a benchmark, not a test).

  * row: one row of `eval.py sequence` (with setup policies, the shipped defaults) over --episodes
    runs: compile and run seconds, against the goal of 300 s per 1000-run row on 2 cores;
  * packing: the same row over --compare-episodes runs and the first --compare-horizon steps,
    twice: packing the running episodes into smaller batches as they end (rollouts.make_run, the
    default) and as one batch throughout, with the mean of every role (the bench reports whether
    every outcome is the same; a moved run may round differently in a smaller batch).
The last stdout line is a JSON object with the seconds and the ratios.

  python bench/sequence_eval.py [--episodes 1000] [--compare-episodes 400] [--compare-horizon 1200]
"""
from __future__ import annotations

import argparse
import json
import os

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")   # before jax: quiet the cache's XLA:CPU log
import jax  # noqa: E402
import numpy as np  # noqa: E402

from mjx_setup import artifacts  # noqa: E402
from mjx_setup import cli  # noqa: E402
from mjx_setup.evaluation import sequence  # noqa: E402
from mjx_setup.policies import system_rollout  # noqa: E402
from mjx_setup.sim import rollouts  # noqa: E402

GOAL_S = 300.0   # per 1000-run row


def parse_args(argv=None):
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--episodes", type=int, default=1000, help="runs in the timed row")
  p.add_argument("--compare-episodes", type=int, default=400,
                 help="runs in the packed vs one-batch comparison (0: skip it; packing needs > 256)")
  p.add_argument("--compare-horizon", type=int, default=1200,
                 help="policy steps of the comparison (20 s; one batch pays for every step)")
  p.add_argument("--without", default="", help="comma-separated artifacts to leave out")
  p.add_argument("--seed", type=int, default=123)
  return p.parse_args(argv)


def timed_row(setup, env, episodes: int, key, levels=None, horizon=None):
  """(Episodes, switches, compile s, run s, batch sizes) of one row."""
  saved = rollouts.BATCH_LEVELS
  try:
    if levels is not None:
      rollouts.BATCH_LEVELS = levels
    rollout = system_rollout.make_rollout(env, setup.apply_fn, setup.distribution, episodes,
                                  horizon or sequence.horizon_for(env), setup.sampled,
                                  table=setup.table)
    rollout.compile(setup.policies, key)
    episodes_out, switches = rollout(setup.policies, key)
    t = rollout.timing
    return episodes_out, switches, t["compile_seconds"], t["run_seconds"], list(t["batch_sizes"])
  finally:
    rollouts.BATCH_LEVELS = saved


def main(argv=None):
  args = parse_args(argv)
  cli.use_compilation_cache()
  names = tuple(n for n in artifacts.NAMES if n not in args.without.split(","))
  setup, env, serving = sequence.load(names, with_setup=True)
  key = jax.random.PRNGKey(args.seed)
  episodes, switches, compile_s, run_s, sizes = timed_row(setup, env, args.episodes, key)
  summary = sequence.summarise(episodes, switches, serving, env.grid)
  print(f"row, {args.episodes} runs: {compile_s:.0f} s compile, {run_s:.0f} s run (batches {sizes}); "
        f"success {summary['success']:.1f}%")
  out = {"episodes": args.episodes, "artifacts": list(names), "compile_s": round(compile_s, 1),
         "run_s": round(run_s, 1), "batch_sizes": sizes,
         "run_s_per_1000_runs": round(run_s * 1000 / args.episodes, 1), "goal_s_per_1000_runs": GOAL_S,
         "goal_ratio": round(GOAL_S / (run_s * 1000 / args.episodes), 3)}
  if args.compare_episodes:
    mean = setup._replace(sampled=())
    packed = timed_row(mean, env, args.compare_episodes, key, horizon=args.compare_horizon)
    whole = timed_row(mean, env, args.compare_episodes, key, levels=(10 ** 9,),
                      horizon=args.compare_horizon)
    same = all(np.array_equal(getattr(packed[0], f), getattr(whole[0], f))
               for f in ("success", "steps", "end_x", "max_x"))
    print(f"{args.compare_episodes} runs, {args.compare_horizon} steps, mean actions: packed "
          f"{packed[3]:.0f} s (batches {packed[4]}) "
          f"vs one batch {whole[3]:.0f} s; the same outcomes: {same}")
    out.update(compare_episodes=args.compare_episodes, compare_horizon=args.compare_horizon,
               packed_run_s=round(packed[3], 1),
               one_batch_run_s=round(whole[3], 1), packing_speedup=round(whole[3] / packed[3], 2),
               same_outcomes=same)
  print(json.dumps(out))
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
