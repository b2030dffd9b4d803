"""Training throughput: where a PPO iteration's time goes, and PPO's physics rate against native
MuJoCo C, for each setting side by side in one run (a benchmark, not a test).

Each setting runs in its own process (JAX fixes its CPU device count when it starts) and times
brax...ppo.train on the run config (its training env: vmap, batched depth, guided curriculum,
auto-reset) by Brax's own per-epoch clock (`training/sps`), every epoch after the first two (Brax
compiles its training epoch at both), evaluations off, three times: as configured, with depth
off, and with one update pass per batch instead of `num_updates_per_batch`. From the
differences: the share of PPO's time spent on the depth images, on the update passes (the
gradient steps over the batch), and the rest (physics, the env's own work and the rollout's
policy). The env stepped alone with random actions, as this bench measured before, ran slower
than PPO itself (its flailing robots make more contacts), which made the networks' share look like
nothing. The parent process times native MuJoCo C on the same
model (`mujoco.rollout`, one thread, the env's start pose and small random torques) for the ratio
PPO physics steps/s (env steps/s x substeps) / C steps/s.

Settings: "one device" (the training loop as it ran), "N devices" (XLA's CPU backend split into N
host devices; Brax's PPO pmaps its envs and gradient over them, one device per core). With
`--before REV` the first setting runs the code of git revision REV (checked out into a temporary
worktree) on one device, the rest this checkout's: a before/after of a change in one run.
The last stdout line is a JSON object with every setting and the speed-up of each over the first.

With `--rounds R` the settings take turns R times (separate processes each time) and each reports
its median rate: this machine's rate drifts by 10-25% between processes.

  python bench/ppo_throughput.py [--kind walk|target] [--terrain jump] [--devices 1 2] [--epochs 4]
                                 [--before REV] [--rounds 1]
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time

# Epochs at the start of a run that include compiling Brax's training epoch (ppo_rate says why).
COMPILING_EPOCHS = 2


def parse_args(argv=None):
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--kind", choices=("walk", "target"), default="walk", help="whose run config")
  p.add_argument("--terrain", default=None, help="the target's terrain (with --kind target)")
  p.add_argument("--devices", type=int, nargs="+", default=[1, 2],
                 help="CPU device counts to compare, the first is the baseline")
  p.add_argument("--epochs", type=int, default=4,
                 help=f"PPO epochs per setting; all but the first {COMPILING_EPOCHS} (which compile) "
                      f"are timed (>= {COMPILING_EPOCHS + 1})")
  p.add_argument("--timeout", type=int, default=1800, help="seconds a setting may take")
  p.add_argument("--before", default=None, metavar="REV",
                 help="first time git revision REV's code on one device (a before/after in one run)")
  p.add_argument("--rounds", type=int, default=1,
                 help="measure the settings this many times, taking turns (the rate reported is "
                      "the median; the depth and update shares come from the first round)")
  p.add_argument("--worker", type=int, default=None, help=argparse.SUPPRESS)   # internal: one setting
  p.add_argument("--full-only", action="store_true", help=argparse.SUPPRESS)   # internal: no shares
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
  from mjx_setup.training import config as training_config
  from mjx_setup.training import ppo as training_ppo
  cli.use_compilation_cache()
  base = run_config(args)

  def ppo_rate(overrides: dict) -> float:
    """Env steps/s of the epochs after the first two, by Brax's own per-epoch clock."""
    cfg = base.copy_and_resolve_references()
    training_config.merge_config(cfg, overrides)
    epoch_rates = []

    def on_progress(step, metrics):   # epoch ends carry Brax's training/sps; metric logs do not
      if "training/sps" in metrics:
        epoch_rates.append(float(metrics["training/sps"]))

    per_epoch = training_ppo.env_steps_per_update(cfg.ppo)
    ppo.train(environment=env_lib.BipedEnv(cfg.env), num_timesteps=args.epochs * per_epoch,
              num_evals=args.epochs + 1, run_evals=False, seed=0, progress_fn=on_progress,
              **training_ppo.ppo_kwargs(cfg))
    # Brax's training epoch compiles at its first call and again at its second (the same shapes
    # and shardings; its host callback keeps it out of the persistent cache): ~30 s each here,
    # so those two epochs time the compiler, not the loop.
    timed = epoch_rates[COMPILING_EPOCHS:]
    return len(timed) / sum(1.0 / r for r in timed)   # the rate over the timed epochs' wall time

  updates = int(base.ppo.num_updates_per_batch)
  if updates < 2:
    raise SystemExit("error: the run config has one update pass per batch; the bench removes all but one")
  full = ppo_rate({})
  common = {"devices": jax.local_device_count(), "num_envs": int(base.ppo.num_envs),
            "substeps": int(base.env.substeps), "ppo_env_steps_per_s": round(full, 1)}
  if args.full_only:
    return common
  no_depth = ppo_rate({"env": {"depth": "off"}})
  one_update = ppo_rate({"ppo": {"num_updates_per_batch": 1}})
  # Seconds per env step: all of PPO; less the depth images; less all update passes but one (the
  # passes cost the same each, so all of them cost updates / (updates - 1) times the difference).
  t, t_no_depth, t_one = 1 / full, 1 / no_depth, 1 / one_update
  update = (t - t_one) * updates / (updates - 1)
  depth = t - t_no_depth
  return {**common, "ppo_env_steps_per_s_depth_off": round(no_depth, 1),
          "ppo_env_steps_per_s_one_update": round(one_update, 1),
          "share": {"depth": round(depth / t, 3), "update": round(update / t, 3),
                    "physics_env_and_rollout": round((t - depth - update) / t, 3)}}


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


def run_setting(args, code: pathlib.Path, devices: int, name: str, full_only: bool = False):
  """One setting's worker (a fresh process on `devices` host devices, importing mjx_setup from the
  checkout `code`); its result, or None if it ran past --timeout."""
  env = {**os.environ, "PYTHONPATH": f"{code}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
         "XLA_FLAGS": f"{os.environ.get('XLA_FLAGS', '')} "
                      f"--xla_force_host_platform_device_count={devices}".strip()}
  # This file's worker, with the mjx_setup of `code` first on the path.
  cmd = [sys.executable, str(pathlib.Path(__file__).resolve()), "--worker", str(devices),
         "--kind", args.kind, "--epochs", str(args.epochs)]
  if args.terrain:
    cmd += ["--terrain", args.terrain]
  if full_only:
    cmd += ["--full-only"]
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
  if args.epochs <= COMPILING_EPOCHS:
    raise SystemExit(f"error: --epochs must be >= {COMPILING_EPOCHS + 1} (the first "
                     f"{COMPILING_EPOCHS} compile), got {args.epochs}")
  if args.rounds < 1:
    raise SystemExit(f"error: --rounds must be >= 1, got {args.rounds}")
  if args.worker is not None:
    print(json.dumps(worker(args)))
    return
  os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")
  c_rate = c_steps_per_s(args)
  here = pathlib.Path(__file__).resolve().parents[1]
  runs = [(args.before, 1)] if args.before else []
  runs += [(None, n) for n in args.devices]
  settings = [None] * len(runs)
  with tempfile.TemporaryDirectory() as tmp:
    before = checkout(here, args.before, pathlib.Path(tmp) / "before") if args.before else None
    # Round-robin: this machine's rate drifts by 10-25% between processes over minutes, so taking
    # turns spreads the drift over the settings instead of handing it to one.
    for round_ in range(args.rounds):
      for i, (revision, n) in enumerate(runs):
        code = here if revision is None else before
        name = f"{n} device(s)" + (f" at {revision}" if revision else "") + f", round {round_ + 1}"
        result = run_setting(args, code, n, name, full_only=round_ > 0)
        rate = None if result is None else result["ppo_env_steps_per_s"]
        if round_ == 0:
          settings[i] = result or {"devices": n, "timed_out_s": args.timeout}
          settings[i].update(revision=revision or "working tree", rounds=[])
          if result is not None:
            print(f"{name}: PPO {rate:,.0f} env steps/s (depth off "
                  f"{result['ppo_env_steps_per_s_depth_off']:,.0f}, one update pass "
                  f"{result['ppo_env_steps_per_s_one_update']:,.0f}) | shares {result['share']}",
                  flush=True)
        elif rate is not None:
          settings[i].setdefault("substeps", result["substeps"])
          print(f"{name}: PPO {rate:,.0f} env steps/s", flush=True)
        settings[i]["rounds"].append(rate)
  for s in settings:
    rates = [r for r in s["rounds"] if r is not None]
    s["ppo_env_steps_per_s"] = round(statistics.median(rates), 1) if rates else None
    if rates:
      s["ppo_physics_over_c"] = round(s["ppo_env_steps_per_s"] * s["substeps"] / c_rate, 3)
  subprocess.run(["git", "-C", str(here), "worktree", "prune"], capture_output=True)
  base = settings[0]["ppo_env_steps_per_s"]
  speedup = [round(s["ppo_env_steps_per_s"] / base, 3) if base and s["ppo_env_steps_per_s"] else None
             for s in settings]
  print(json.dumps({"kind": args.kind, "terrain": args.terrain, "c_steps_per_s_1thread": round(c_rate, 1),
                    "settings": settings, "speedup_over_first": speedup}))


if __name__ == "__main__":
  main()
