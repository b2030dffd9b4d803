"""Training throughput, side by side in one run (a benchmark, not a test).

  * raw: env steps/s of the training env (env.wrap: vmap, batched 20 Hz depth, guided assistance,
    auto-reset) stepped
    with random actions and no learning;
  * ppo: env steps/s of brax...ppo.train on the same env and config, after compilation (the time
    between its last two progress callbacks, evaluations off).
The last stdout line is a JSON object with both and their ratio.

  python bench/ppo_throughput.py [--num-envs 256] [--no-depth] [--epochs 3]
"""
from __future__ import annotations

import argparse
import json
import time

import jax
from brax.training.agents.ppo import train as ppo

from mjx_setup import env as env_lib
from mjx_setup import training


def parse_args(argv=None):
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--num-envs", type=int, default=None, help="parallel envs (default: the walk config's)")
  p.add_argument("--no-depth", action="store_true", help="do not render depth (state-only obs)")
  p.add_argument("--epochs", type=int, default=3, help="PPO epochs; the last one is timed (>= 2)")
  return p.parse_args(argv)


def main(argv=None):
  args = parse_args(argv)
  if args.epochs < 2:
    raise SystemExit("error: --epochs must be >= 2 (the first one compiles)")
  cfg = training.run_config("walk")
  if args.num_envs:
    cfg.ppo.num_envs = cfg.ppo.batch_size = args.num_envs
  if args.no_depth:
    cfg.env.depth = "off"
  p = cfg.ppo
  env = env_lib.BipedEnv(cfg.env)

  # Raw: the wrapped env with random actions, one jitted unroll per call.
  wrapped = env_lib.wrap(env, episode_length=int(p.episode_length))
  unroll = int(p.unroll_length)

  @jax.jit
  def rollout(state, key):
    def body(state, k):
      return wrapped.step(state, jax.random.uniform(k, (int(p.num_envs), env.action_size),
                                                    minval=-1, maxval=1)), None
    return jax.lax.scan(body, state, jax.random.split(key, unroll))[0]

  state = jax.jit(wrapped.reset)(jax.random.split(jax.random.PRNGKey(0), int(p.num_envs)))
  state = jax.block_until_ready(rollout(state, jax.random.PRNGKey(1)))
  calls = 8
  t0 = time.perf_counter()
  for i in range(calls):
    state = rollout(state, jax.random.PRNGKey(2 + i))
  jax.block_until_ready(state)
  raw = calls * unroll * int(p.num_envs) / (time.perf_counter() - t0)

  # PPO on the same env: time the last epoch.
  per_epoch = training.env_steps_per_update(p)
  stamps = []

  def on_progress(step, metrics):   # epoch ends only, not the training-episode metric logs
    if not any(k.startswith("episode/") for k in metrics):
      stamps.append((step, time.perf_counter()))

  ppo.train(environment=env, num_timesteps=args.epochs * per_epoch, num_evals=args.epochs + 1,
            run_evals=False, seed=0, progress_fn=on_progress, **training.ppo_kwargs(cfg))
  (s1, t1), (s2, t2) = stamps[-2], stamps[-1]
  ppo_sps = (s2 - s1) / (t2 - t1)
  result = {"num_envs": int(p.num_envs), "depth": cfg.env.depth, "raw_env_steps_per_s": round(raw, 1),
            "ppo_env_steps_per_s": round(ppo_sps, 1), "ratio_ppo_over_raw": round(ppo_sps / raw, 3)}
  print(f"raw env {raw:,.0f} steps/s | PPO {ppo_sps:,.0f} steps/s | ratio {ppo_sps / raw:.2f}")
  print(json.dumps(result))


if __name__ == "__main__":
  main()
