"""Training runs on Brax PPO: configs, logging (progress bar, CSV, TensorBoard, curve PNG),
wall-clock checkpoints and resume.

Resuming (`resume=True`) restores the latest checkpoint's (normalizer, policy, value) params
through `ppo.train(restore_params=...)` and carries its env-step count and wall-clock on; Brax
starts a fresh optimizer state (Adam moments) and PRNG stream, so a resumed run is not bit-identical
to an uninterrupted one.
"""
from __future__ import annotations

import csv
import functools
import json
import math
import pathlib
import time
from typing import Optional

import jax
import ml_collections
from brax.training.agents.ppo import networks as ppo_networks
from brax.training.agents.ppo import train as ppo

from mjx_setup import checkpoints
from mjx_setup import env as env_lib

LATEST = "latest"


def ppo_config() -> ml_collections.ConfigDict:
  """PPO defaults. The paper uses OpenAI Baselines' PPO; gamma, lambda and clip follow it."""
  return ml_collections.ConfigDict(dict(
      num_timesteps=20_000_000,
      num_envs=256,
      episode_length=1000,          # policy steps (16.7 s at 60 Hz)
      unroll_length=20,
      batch_size=256,
      num_minibatches=8,
      num_updates_per_batch=4,
      learning_rate=3e-4,
      entropy_cost=1e-3,
      discounting=0.99,             # Baselines default gamma
      gae_lambda=0.95,              # Baselines default lambda
      clipping_epsilon=0.2,         # Baselines default clip
      reward_scaling=1.0,
      max_grad_norm=0.5,
      normalize_observations=True,  # the paper normalises the state by running mean/std
      num_evals=40,
      num_eval_envs=128,
      policy_hidden=(128, 128, 128),
      value_hidden=(256, 256, 256),
      seed=0,
  ))


def run_config(kind: str = "walk") -> ml_collections.ConfigDict:
  env = env_lib.default_config()
  env.terrain = "flat" if kind == "walk" else env.terrain
  env.depth = "external"
  return ml_collections.ConfigDict(dict(kind=kind, env=env, ppo=ppo_config(),
                                        checkpoint_minutes=10.0))


def network_factory(cfg: ml_collections.ConfigDict):
  return functools.partial(ppo_networks.make_ppo_networks, policy_obs_key="state",
                           value_obs_key="state", policy_hidden_layer_sizes=tuple(cfg.policy_hidden),
                           value_hidden_layer_sizes=tuple(cfg.value_hidden))


class RunLogger:
  """CSV + TensorBoard + tqdm progress bar; the curve PNG is drawn from the CSV."""

  def __init__(self, out: pathlib.Path, total_steps: int, start_step: int, show_bar: bool = True):
    from tensorboardX import SummaryWriter
    from tqdm import tqdm
    self.out = out
    self.csv_path = out / "metrics.csv"
    self.writer = SummaryWriter(str(out / "tb"))
    self.bar = tqdm(total=total_steps, initial=start_step, unit="step", dynamic_ncols=True,
                    disable=not show_bar)
    self.last = (time.time(), start_step)

  def log(self, step: int, metrics: dict, wall: float):
    row = {"step": step, "wall_s": round(wall, 1)}
    row.update({k: float(v) for k, v in metrics.items() if jax.numpy.ndim(v) == 0})
    new = not self.csv_path.exists()
    with self.csv_path.open("a", newline="") as f:
      writer = csv.DictWriter(f, fieldnames=list(row), extrasaction="ignore")
      if new:
        writer.writeheader()
      writer.writerow(row)
    for k, v in row.items():
      if k != "step":
        self.writer.add_scalar(k, v, step)
    now = time.time()
    rate = (step - self.last[1]) / max(now - self.last[0], 1e-9)
    self.last = (now, step)
    self.bar.update(step - self.bar.n)
    self.bar.set_postfix(steps_per_s=f"{rate:,.0f}", reward=f"{row.get('eval/episode_reward', math.nan):.1f}",
                         success=f"{row.get('eval/episode_success', math.nan):.2f}")

  def close(self):
    self.bar.close()
    self.writer.close()
    plot_curve(self.csv_path, self.out / "learning_curve.png")


def plot_curve(csv_path: pathlib.Path, png: pathlib.Path):
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  with csv_path.open() as f:
    rows = list(csv.DictReader(f))
  if not rows:
    return
  steps = [float(r["step"]) for r in rows]
  fig, axes = plt.subplots(1, 2, figsize=(9, 3.2), dpi=110)
  for ax, key in zip(axes, ("eval/episode_reward", "eval/episode_success")):
    ax.plot(steps, [float(r.get(key) or math.nan) for r in rows])
    ax.set_xlabel("env steps")
    ax.set_title(key)
    ax.grid(alpha=0.3)
  fig.tight_layout()
  fig.savefig(png)
  plt.close(fig)


def env_steps_per_update(p: ml_collections.ConfigDict) -> int:
  """Env steps one Brax PPO training step collects."""
  return int(p.batch_size) * int(p.unroll_length) * int(p.num_minibatches)


def planned_steps(num_timesteps: int, p: ml_collections.ConfigDict) -> int:
  """Env steps Brax's ppo.train will run for `num_timesteps`: it rounds up to whole epochs."""
  per_update = env_steps_per_update(p)
  evals = max(int(p.num_evals) - 1, 1)
  return evals * math.ceil(num_timesteps / (evals * per_update)) * per_update


def ppo_kwargs(cfg: ml_collections.ConfigDict) -> dict:
  """ppo.train's keyword arguments from a run config (all but steps, evals, seed, callbacks)."""
  p = cfg.ppo
  return dict(
      episode_length=int(p.episode_length), num_envs=int(p.num_envs),
      num_eval_envs=int(p.num_eval_envs), batch_size=int(p.batch_size),
      num_minibatches=int(p.num_minibatches), unroll_length=int(p.unroll_length),
      num_updates_per_batch=int(p.num_updates_per_batch), learning_rate=float(p.learning_rate),
      entropy_cost=float(p.entropy_cost), discounting=float(p.discounting),
      gae_lambda=float(p.gae_lambda), clipping_epsilon=float(p.clipping_epsilon),
      reward_scaling=float(p.reward_scaling), max_grad_norm=p.max_grad_norm,
      normalize_observations=bool(p.normalize_observations), network_factory=network_factory(p),
      wrap_env_fn=env_lib.wrap)


def initial_params(cfg: ml_collections.ConfigDict, env=None):
  """Untrained (normalizer, policy, value) of the configured network: Brax with 0 steps."""
  env = env or env_lib.BipedEnv(cfg.env)
  _, params, _ = ppo.train(environment=env, num_timesteps=0, seed=int(cfg.ppo.seed), **ppo_kwargs(cfg))
  return params


def train(cfg: ml_collections.ConfigDict, out: pathlib.Path, resume: bool = False,
          progress: bool = True):
  """Trains (or resumes) the run in `out`; returns the final params and the last eval metrics.

  `progress` shows the progress bar; the CSV and TensorBoard logs are always written.
  """
  out = pathlib.Path(out)
  latest = out / LATEST
  if latest.exists() and not resume:
    raise FileExistsError(f"{out} already holds a run ({latest}); pass --resume or another --out")
  env = env_lib.BipedEnv(cfg.env)
  start_step, start_wall, restore = 0, 0.0, None
  if resume:
    manifest = checkpoints.read_manifest(latest)
    start_step, start_wall = int(manifest["env_steps"]), float(manifest["wall_clock_s"])
    restore = checkpoints.load(latest, like=initial_params(cfg, env))
  remaining = int(cfg.ppo.num_timesteps) - start_step
  if remaining <= 0:
    raise ValueError(f"{latest} already has {start_step} >= num_timesteps={cfg.ppo.num_timesteps} steps")
  out.mkdir(parents=True, exist_ok=True)
  (out / "config.json").write_text(cfg.to_json(indent=2))

  logger = RunLogger(out, start_step + planned_steps(remaining, cfg.ppo), start_step, show_bar=progress)
  t0 = time.time()
  last = dict(save=time.time(), step=0, metrics={})

  def save(params):
    checkpoints.save(latest, params, dict(
        config=cfg.to_dict(), seed=int(cfg.ppo.seed), env_steps=start_step + last["step"],
        wall_clock_s=round(start_wall + time.time() - t0, 1), metrics=last["metrics"],
        git_revision=checkpoints.git_revision()))
    last["save"] = time.time()

  def policy_params_fn(step, make_policy, params):
    last["step"] = int(step)
    if time.time() - last["save"] >= 60.0 * cfg.checkpoint_minutes:
      save(params)

  def progress_fn(step, metrics):
    last["metrics"] = {k: float(v) for k, v in metrics.items() if jax.numpy.ndim(v) == 0}
    logger.log(start_step + int(step), metrics, start_wall + time.time() - t0)

  # A resumed run draws new PRNG streams (seed + steps done), not a replay of the first ones.
  _, params, _ = ppo.train(
      environment=env, num_timesteps=remaining, num_evals=int(cfg.ppo.num_evals),
      seed=int(cfg.ppo.seed) + start_step, restore_params=restore, progress_fn=progress_fn,
      policy_params_fn=policy_params_fn, **ppo_kwargs(cfg))
  save(params)
  logger.close()
  return params, last["metrics"]


def load_run_config(path: Optional[str], kind: str) -> ml_collections.ConfigDict:
  """The default run config of `kind`, with the overrides of a JSON file (nested like it)."""
  cfg = run_config(kind)
  if path:
    file = pathlib.Path(path)
    if not file.is_file():
      raise FileNotFoundError(f"config file not found: {file}")
    try:
      overrides = json.loads(file.read_text())
    except json.JSONDecodeError as e:
      raise ValueError(f"config file {file} is not valid JSON: {e}") from e
    merge_config(cfg, overrides)
  return cfg


def merge_config(cfg: ml_collections.ConfigDict, overrides: dict, prefix: str = "") -> None:
  """Sets nested `overrides` on `cfg` in place; an unknown key raises an error naming it."""
  for key, value in overrides.items():
    if key not in cfg:
      raise ValueError(f"unknown config key {prefix}{key!r}; known: {sorted(cfg.keys())}")
    if isinstance(cfg[key], ml_collections.ConfigDict) and isinstance(value, dict):
      merge_config(cfg[key], value, f"{prefix}{key}.")
    else:
      cfg[key] = tuple(value) if isinstance(cfg[key], tuple) else value


def load_policy(path, deterministic: bool = True):
  """(policy(obs, key) -> action, run config) from a checkpoint directory written by `train`."""
  manifest = checkpoints.read_manifest(path)
  cfg = ml_collections.ConfigDict(manifest["config"])
  env = env_lib.BipedEnv(cfg.env)
  params = checkpoints.load(path, like=initial_params(cfg, env))
  nets = network_factory(cfg.ppo)(env.observation_size, env.action_size,
                                  preprocess_observations_fn=_normalizer(cfg))
  make_policy = ppo_networks.make_inference_fn(nets)
  inference = make_policy((params[0], params[1]), deterministic=deterministic)
  return (lambda obs, key: inference(obs, key)[0]), cfg, manifest


def _normalizer(cfg):
  from brax.training.acme import running_statistics
  if cfg.ppo.normalize_observations:
    return running_statistics.normalize
  return lambda x, y: x
