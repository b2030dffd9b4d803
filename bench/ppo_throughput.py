"""Training throughput: where a PPO iteration's time goes, and PPO's physics rate against native
MuJoCo C, for each setting side by side in one run (a benchmark, not a test).

Each setting runs in its own process (JAX fixes its CPU device count when it starts) and measures,
on the run config's training env (training/ppo.py wrap: vmap, guided assistance, auto-reset):
  * physics: env steps/s with random actions and depth off;
  * env: the same with the 20 Hz batched depth image;
  * ppo: env steps/s of brax...ppo.train on that env and config after compilation (every epoch
    after the first, evaluations off; one epoch alone varied by 10% between runs).
From these: the share of a PPO epoch spent in physics, in depth, and in the networks and the update
(everything PPO adds to stepping the env). The parent process times native MuJoCo C on the same
model (`mujoco.rollout`, one thread, the env's start pose and small random torques) for the ratio
PPO physics steps/s (env steps/s x substeps) / C steps/s.

Settings: "one device" (the training loop as it ran), "N devices" (XLA's CPU backend split into N
host devices; Brax's PPO pmaps its envs and gradient over them, one device per core). With
`--before REV` the first setting runs the code of git revision REV (checked out into a temporary
worktree) on one device, the rest this checkout's: a before/after of a change in one run.
The last stdout line is a JSON object with every setting and the speed-up of each over the first.

  python bench/ppo_throughput.py [--kind walk|target] [--terrain jump] [--devices 1 2] [--epochs 3]
                                 [--before REV]
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time


def parse_args(argv=None):
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--kind", choices=("walk", "target"), default="walk", help="whose run config")
  p.add_argument("--terrain", default=None, help="the target's terrain (with --kind target)")
  p.add_argument("--devices", type=int, nargs="+", default=[1, 2],
                 help="CPU device counts to compare, the first is the baseline")
  p.add_argument("--epochs", type=int, default=4,
                 help="PPO epochs per setting; all but the first (which compiles) are timed (>= 2)")
  p.add_argument("--timeout", type=int, default=1800, help="seconds a setting may take")
  p.add_argument("--before", default=None, metavar="REV",
                 help="first time git revision REV's code on one device (a before/after in one run)")
  p.add_argument("--worker", type=int, default=None, help=argparse.SUPPRESS)   # internal: one setting
  return p.parse_args(argv)


def run_config(args):
  from mjx_setup.training import config as training_config
  return training_config.run_config(args.kind, args.terrain)


def worker(args) -> dict:
  """One setting, in this process (XLA_FLAGS set by the parent before JAX started)."""
  import jax
  from brax.training.agents.ppo import train as ppo

  from mjx_setup import cli
  from mjx_setup.sim import env as env_lib
  from mjx_setup.training import ppo as training_ppo
  cli.use_compilation_cache()
  cfg = run_config(args)
  p = cfg.ppo
  devices = jax.local_device_count()
  per_device = int(p.num_envs) // devices
  unroll = int(p.unroll_length)

  def env_rate(depth: str) -> float:
    env_cfg = cfg.env.copy_and_resolve_references()
    env_cfg.depth = depth
    wrapped = training_ppo.wrap(env_lib.BipedEnv(env_cfg), episode_length=int(p.episode_length))
    action_size = wrapped.action_size

    def rollout(state, key):
      def body(state, k):
        action = jax.random.uniform(k, (per_device, action_size), minval=-1, maxval=1)
        return wrapped.step(state, action), None
      return jax.lax.scan(body, state, jax.random.split(key, unroll))[0]

    keys = jax.random.split(jax.random.PRNGKey(0), devices * per_device).reshape(devices, per_device, -1)
    state = jax.pmap(wrapped.reset)(keys)
    step = jax.pmap(rollout)
    device_keys = lambda i: jax.random.split(jax.random.PRNGKey(i), devices)
    state = jax.block_until_ready(step(state, device_keys(1)))
    calls = 8
    t0 = time.perf_counter()
    for i in range(calls):
      state = step(state, device_keys(2 + i))
    jax.block_until_ready(state)
    return calls * unroll * devices * per_device / (time.perf_counter() - t0)

  physics = env_rate("off")
  with_depth = env_rate(cfg.env.depth)
  stamps = []

  def on_progress(step, metrics):   # epoch ends only, not the training-episode metric logs
    if not any(k.startswith("episode/") for k in metrics):
      stamps.append((step, time.perf_counter()))

  per_epoch = training_ppo.env_steps_per_update(p)
  ppo.train(environment=env_lib.BipedEnv(cfg.env), num_timesteps=args.epochs * per_epoch,
            num_evals=args.epochs + 1, run_evals=False, seed=0, progress_fn=on_progress,
            **training_ppo.ppo_kwargs(cfg))
  (s1, t1), (s2, t2) = stamps[1], stamps[-1]   # stamps[0]: before training; [1]: after compiling
  rate = (s2 - s1) / (t2 - t1)
  # Seconds per env step of each part: physics alone, depth on top, PPO's networks and update.
  t_physics, t_env, t_ppo = 1 / physics, 1 / with_depth, 1 / rate
  return {"devices": devices, "num_envs": int(p.num_envs), "substeps": int(cfg.env.substeps),
          "physics_env_steps_per_s": round(physics, 1), "env_steps_per_s": round(with_depth, 1),
          "ppo_env_steps_per_s": round(rate, 1),
          "share": {"physics": round(t_physics / t_ppo, 3),
                    "depth": round(max(t_env - t_physics, 0.0) / t_ppo, 3),
                    "networks_and_update": round(max(t_ppo - t_env, 0.0) / t_ppo, 3)}}


def c_steps_per_s(args, steps: int = 240, batch: int = 64) -> float:
  """Native MuJoCo C physics steps/s, one thread, on the training env's model and terrain."""
  import jax
  import mujoco
  import numpy as np
  from mujoco import rollout

  from mjx_setup.sim import env as env_lib
  from mjx_setup.sim import terrain as terrain_lib
  env = env_lib.BipedEnv(run_config(args).env)
  model = env.mj_model
  starts = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), batch))
  # The terrain of the first start for all (a single artifact's terrains differ only by offsets).
  model.hfield_data[:] = np.asarray(terrain_lib.to_hfield_data(
      starts.pipeline_state.terrain.heights[0], env.grid))
  data = mujoco.MjData(model)
  state_size = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS)
  state0 = np.zeros((batch, state_size))
  for i in range(batch):
    data.qpos[:] = np.asarray(starts.pipeline_state.data.qpos[i])
    data.qvel[:] = 0.0
    mujoco.mj_forward(model, data)
    mujoco.mj_getState(model, data, state0[i], mujoco.mjtState.mjSTATE_FULLPHYSICS)
  ctrl = np.random.default_rng(0).uniform(-0.1, 0.1, (batch, steps, model.nu))
  rollout.rollout(model, data, state0, ctrl)   # warm-up
  t0 = time.perf_counter()
  rollout.rollout(model, data, state0, ctrl)
  return batch * steps / (time.perf_counter() - t0)


def checkout(repo: pathlib.Path, revision: str, where: pathlib.Path) -> pathlib.Path:
  """A detached worktree of `revision` at `where` (a clear error for an unknown revision)."""
  found = subprocess.run(["git", "-C", str(repo), "rev-parse", "--verify", f"{revision}^{{commit}}"],
                         capture_output=True, text=True)
  if found.returncode:
    raise SystemExit(f"error: --before {revision!r} is not a git revision of {repo}")
  subprocess.run(["git", "-C", str(repo), "worktree", "add", "--detach", str(where), revision],
                 check=True, capture_output=True)
  return where


def run_setting(args, code: pathlib.Path, devices: int, name: str):
  """One setting's worker (a fresh process on `devices` host devices, importing mjx_setup from the
  checkout `code`); its result, or None if it ran past --timeout."""
  env = {**os.environ, "PYTHONPATH": f"{code}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
         "XLA_FLAGS": f"{os.environ.get('XLA_FLAGS', '')} "
                      f"--xla_force_host_platform_device_count={devices}".strip()}
  cmd = [sys.executable, str(code / "bench" / "ppo_throughput.py"), "--worker", str(devices),
         "--kind", args.kind, "--epochs", str(args.epochs)]
  if args.terrain:
    cmd += ["--terrain", args.terrain]
  try:
    out = subprocess.run(cmd, env=env, cwd=code, capture_output=True, text=True, timeout=args.timeout)
  except subprocess.TimeoutExpired:
    print(f"{name}: no result within {args.timeout} s (hung or too slow)", flush=True)
    return None
  if out.returncode:
    raise SystemExit(f"error: the {name} setting failed:\n{out.stderr[-3000:]}")
  return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None):
  args = parse_args(argv)
  if args.epochs < 2:
    raise SystemExit("error: --epochs must be >= 2 (the first one compiles)")
  if args.worker is not None:
    print(json.dumps(worker(args)))
    return
  os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")
  c_rate = c_steps_per_s(args)
  here = pathlib.Path(__file__).resolve().parents[1]
  runs = [(args.before, 1)] if args.before else []
  runs += [(None, n) for n in args.devices]
  settings = []
  with tempfile.TemporaryDirectory() as tmp:
    for revision, n in runs:
      code = here if revision is None else checkout(here, revision, pathlib.Path(tmp) / "before")
      name = f"{n} device(s)" + (f" at {revision}" if revision else "")
      result = run_setting(args, code, n, name)
      if result is None:
        settings.append({"devices": n, "revision": revision, "ppo_env_steps_per_s": None,
                         "timed_out_s": args.timeout})
        continue
      result["revision"] = revision or "working tree"
      result["ppo_physics_over_c"] = round(result["ppo_env_steps_per_s"] * result["substeps"] / c_rate, 3)
      settings.append(result)
      print(f"{name}: physics {result['physics_env_steps_per_s']:,.0f} | with depth "
            f"{result['env_steps_per_s']:,.0f} | PPO {result['ppo_env_steps_per_s']:,.0f} env steps/s | "
            f"shares {result['share']} | PPO physics / C {result['ppo_physics_over_c']:.3f}", flush=True)
  subprocess.run(["git", "-C", str(here), "worktree", "prune"], capture_output=True)
  base = settings[0]["ppo_env_steps_per_s"]
  speedup = [round(s["ppo_env_steps_per_s"] / base, 3) if base and s["ppo_env_steps_per_s"] else None
             for s in settings]
  print(json.dumps({"kind": args.kind, "terrain": args.terrain, "c_steps_per_s_1thread": round(c_rate, 1),
                    "settings": settings, "speedup_over_first": speedup}))


if __name__ == "__main__":
  main()
