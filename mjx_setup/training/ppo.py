"""Walk and target training on Brax PPO (`ppo.train`): the env wrapping, wall-clock checkpoints,
the best evaluation kept, logs (training/logs.py) and resume.

Resuming (`resume=True`) restores the latest checkpoint's (normalizer, policy, value) params
through `ppo.train(restore_params=...)` and carries its env-step count and wall-clock on; Brax
starts a fresh optimizer state (Adam moments) and PRNG stream, so a resumed run is not bit-identical
to an uninterrupted one.

A run with a wall-clock budget (`wall_clock_budget_s` > 0, resumed runs included) ends at the first
evaluation after which one more evaluation interval would pass it: latest/ then holds the params that
evaluation judged, and the manifest's wall_clock_s stays within the budget when the intervals are
even (the stairs run: 14,324 of 14,400 s).
"""
from __future__ import annotations

import functools
import math
import pathlib
import time
from typing import Optional

import jax
import jax.numpy as jnp
import ml_collections
from brax.envs.wrappers import training as brax_training
from brax.training.agents.ppo import train as ppo

from mjx_setup.policies import checkpoints
from mjx_setup.policies import networks
from mjx_setup.policies import saved
from mjx_setup.sim import env as env_lib
from mjx_setup.training import curriculum as curriculum_lib
from mjx_setup.training import logs
from mjx_setup.training.config import eval_env_config


def wrap(env: env_lib.BipedEnv, episode_length: int = 1000, action_repeat: int = 1,
         randomization_fn=None, depth_pool: int = 1):
  """`wrap_env_fn` for brax...ppo.train: vmap, batched 20 Hz depth (as `depth_pool` block means,
  env.BatchedDepthWrapper), episodes, the guided curriculum (when it has anything to do; see
  curriculum.py), auto-reset."""
  if randomization_fn is not None:
    raise ValueError("domain randomisation is not supported by mjx_setup.training.ppo.wrap")
  wrapped = brax_training.EpisodeWrapper(env_lib.vmapped(env, depth_pool), episode_length,
                                         action_repeat)
  if curriculum_lib.active(env.config):
    wrapped = curriculum_lib.GuidedCurriculumWrapper(wrapped)
  return AutoResetWrapper(wrapped)


class AutoResetWrapper(brax_training.AutoResetWrapper):
  """Brax's auto-reset, less its select over the terrain, which a reset does not change.

  A state's terrain is always its first state's: both are made at reset, and the curriculum
  swaps a new one into the first state only of an env whose episode just ended, which this
  wrapper then restores. So the terrain is taken from the first state as it is; Brax's
  `jnp.where` over every leaf copied the batch's heights (256 x 26,361 floats) every step.
  """

  def step(self, state, action):
    if "steps" in state.info:
      state.info.update(steps=jnp.where(state.done, 0, state.info["steps"]))
    state = self.env.step(state.replace(done=jnp.zeros_like(state.done)), action)
    done = state.done > 0

    def where_done(first, now):
      return jnp.where(done.reshape(done.shape + (1,) * (now.ndim - done.ndim)), first, now)

    first = state.info["first_pipeline_state"]
    sim = jax.tree.map(where_done, first.replace(terrain=None),
                       state.pipeline_state.replace(terrain=None))
    obs = jax.tree.map(where_done, state.info["first_obs"], state.obs)
    return state.replace(pipeline_state=sim.replace(terrain=first.terrain), obs=obs)


def env_steps_per_update(p: ml_collections.ConfigDict) -> int:
  """Env steps one Brax PPO training step collects."""
  return int(p.batch_size) * int(p.unroll_length) * int(p.num_minibatches)


def planned_steps(num_timesteps: int, p: ml_collections.ConfigDict) -> int:
  """Env steps Brax's ppo.train will run for `num_timesteps`: it rounds up to whole epochs."""
  per_update = env_steps_per_update(p)
  evals = max(int(p.num_evals) - 1, 1)
  return evals * math.ceil(num_timesteps / (evals * per_update)) * per_update


def ppo_kwargs(cfg: ml_collections.ConfigDict) -> dict:
  """ppo.train's keyword arguments from a run config (all but steps, evals, seed, callbacks).

  The training env hands out the depth image's `depth_pool` block means, and its networks pool no
  further: the same numbers and the same params as the saved networks, which pool the env's 48x48
  image themselves (export, evaluation and the switching system keep that), at 1.24x the env
  steps/s on one device (docs/simulation.md "Benchmarks"): the rollout's samples carry 144 depth
  values instead of 2,304 through PPO's update passes.
  """
  p = cfg.ppo
  return dict(
      episode_length=int(p.episode_length), num_envs=int(p.num_envs),
      num_eval_envs=int(p.num_eval_envs), batch_size=int(p.batch_size),
      num_minibatches=int(p.num_minibatches), unroll_length=int(p.unroll_length),
      num_updates_per_batch=int(p.num_updates_per_batch), learning_rate=float(p.learning_rate),
      entropy_cost=float(p.entropy_cost), discounting=float(p.discounting),
      gae_lambda=float(p.gae_lambda), clipping_epsilon=float(p.clipping_epsilon),
      reward_scaling=float(p.reward_scaling), max_grad_norm=p.max_grad_norm,
      normalize_observations=bool(p.normalize_observations),
      network_factory=saved.network_factory(p, depth_pool=1),
      wrap_env_fn=functools.partial(wrap, depth_pool=int(p.depth_pool)), deterministic_eval=True,
      log_training_metrics=True, training_metrics_steps=int(p.training_metrics_steps))


def check_device_split(p: ml_collections.ConfigDict) -> int:
  """JAX's device count, which Brax's PPO splits the envs and each batch over: both must divide."""
  devices = jax.device_count()
  for key in ("num_envs", "batch_size"):
    if int(p[key]) % devices:
      raise ValueError(f"ppo.{key}={p[key]} is not a multiple of the {devices} JAX devices "
                       "(--host-devices) it is split over")
  return devices


def with_action_std(policy_params, std: float, trailing_outputs: int = 0):
  """Policy params whose tanh-Gaussian scale is `std` in every state (pre-tanh).

  Brax's head outputs (loc, scale) with scale = softplus(out) + 0.001; zeroing the scale half of
  the output layer's kernel and setting its bias to softplus^-1(std - 0.001) fixes it, leaving the
  mean untouched. Used to lower a resumed run's exploration noise. `trailing_outputs` outputs after
  the (loc, scale) halves are left alone (the setup policy's switch logit: 1).
  """
  if not 0.001 < std:
    raise ValueError(f"action std must be > 0.001, got {std}")
  layer = networks.output_layer(policy_params)
  kernel, bias = layer["kernel"], layer["bias"]
  end = kernel.shape[1] - trailing_outputs
  scale = slice(end // 2, end)
  raw = float(jnp.log(jnp.expm1(std - 0.001)))
  return networks.with_output_layer(policy_params, kernel.at[:, scale].set(0.0),
                                    bias.at[scale].set(raw))


def resume_curriculum(env_cfg: ml_collections.ConfigDict, training_metrics: dict) -> None:
  """Starts a resumed run's curriculum at the last logged mean levels (Brax hands back no env
  state, so per-env levels are lost): assistance no higher, difficulty and pushes no lower.

  A level whose steps are all 0 does not move, so it is the config's: a fine-tune that sets the
  push level and push_step to 0 runs without pushes (before 2026-12-16 it was raised back to the
  last logged level)."""
  a = env_cfg.assist
  if a.success_step > 0 or a.failure_step > 0:
    a.level = min(a.level, training_metrics.get("episode/assist_per_step", a.level))
  c = env_cfg.get("curriculum")
  if c is not None:
    if c.difficulty_step > 0:
      c.difficulty = max(c.difficulty, training_metrics.get("episode/difficulty_per_step", c.difficulty))
    if c.push_step > 0:
      c.push = max(c.push, training_metrics.get("episode/push_per_step", c.push))


# What a run directory holds once a run has started in it (train.py never writes over these).
RUN_FILES = (saved.LATEST, saved.BEST, logs.EVAL_CSV, logs.TRAINING_CSV, "tb", "config.json")


def check_run_dir(out: pathlib.Path, resume: bool) -> pathlib.Path:
  """The run's latest/ checkpoint path; refuses to start over a run, or to resume none."""
  latest = out / saved.LATEST
  if resume and not latest.exists():
    raise FileNotFoundError(f"nothing to resume in {out}: {latest} is missing")
  found = [name for name in RUN_FILES if (out / name).exists()]
  if found and not resume:
    raise FileExistsError(f"{out} already holds a run ({', '.join(found)}); pass --resume to "
                          "continue it, or --run-dir DIR to start a new one")
  return latest


class BudgetSpent(Exception):
  """Raised from Brax's progress callback to end a run at its wall-clock budget."""


def wall_clock_budget(cfg, latest: pathlib.Path, resume: bool, start_wall: float) -> float:
  """The run's wall-clock budget in seconds (0: none); a resume with it spent is refused."""
  budget = float(cfg.get("wall_clock_budget_s", 0.0))
  if resume and budget > 0 and start_wall >= budget:
    raise ValueError(f"{latest} already used {start_wall:.0f} s of its wall_clock_budget_s={budget:.0f}")
  return budget


def train(cfg: ml_collections.ConfigDict, out: pathlib.Path, resume: bool = False,
          progress: bool = True, reset_action_std: Optional[float] = None):
  """Trains (or resumes) the run in `out`; returns the final params and the last eval metrics.

  `progress` shows the progress bar; the CSV and TensorBoard logs are always written.
  `reset_action_std` (resume only) sets the restored policy's exploration noise (with_action_std).
  """
  if reset_action_std is not None and not resume:
    raise ValueError("reset_action_std applies to a resumed run (--resume)")
  out = pathlib.Path(out)
  latest = check_run_dir(out, resume)
  devices = check_device_split(cfg.ppo)
  start_step, start_wall, restore = 0, 0.0, None
  if resume:
    manifest = checkpoints.read_manifest(latest)
    start_step, start_wall = int(manifest["env_steps"]), float(manifest["wall_clock_s"])
    resume_curriculum(cfg.env, manifest.get("training_metrics", {}))
  env = env_lib.BipedEnv(cfg.env)
  if resume:
    restore = checkpoints.load(latest, like=saved.initial_params(cfg, env))
    if reset_action_std is not None:
      restore = (restore[0], with_action_std(restore[1], reset_action_std), restore[2])
  elif cfg.get("init_checkpoint"):
    # A warm start (a target from the walk): that checkpoint's normalizer, policy and value, which
    # must be this config's networks; its step count and optimizer state are not carried.
    restore = checkpoints.load(cfg.init_checkpoint, like=saved.initial_params(cfg, env))
  remaining = int(cfg.ppo.num_timesteps) - start_step
  if remaining <= 0:
    raise ValueError(f"{latest} already has {start_step} >= num_timesteps={cfg.ppo.num_timesteps} steps")
  out.mkdir(parents=True, exist_ok=True)
  if resume:   # rows a stopped run logged after its last checkpoint are redone from it
    logs.truncate_csv(out / logs.TRAINING_CSV, start_step)
    logs.truncate_csv(out / logs.EVAL_CSV, start_step - 1)   # Brax evaluates the restored params again
  (out / "config.json").write_text(cfg.to_json(indent=2))

  logger = logs.RunLogger(out, start_step + planned_steps(remaining, cfg.ppo), start_step, show_bar=progress)
  t0 = time.time()
  best = out / saved.BEST
  revision = checkpoints.git_revision()   # the code this process runs (read once: commits may follow)
  initialised_from = None
  if cfg.get("init_checkpoint"):
    source = checkpoints.read_manifest(cfg.init_checkpoint)
    initialised_from = dict(checkpoint=str(cfg.init_checkpoint), env_steps=source.get("env_steps"),
                            git_revision=source.get("git_revision"))
  budget = wall_clock_budget(cfg, latest, resume, start_wall)
  last = dict(save=time.time(), step=0, training_step=-1, metrics={}, metrics_step=None,
              training_metrics={}, params=None, eval_wall=None,
              time_to_criterion=(manifest.get("time_to_criterion") if resume else None),
              best=(checkpoints.read_manifest(best)["metrics"].get("eval/episode_success", -1.0)
                    if resume and best.exists() else -1.0))

  def save(params, where=latest):
    checkpoints.save(where, params, dict(
        config=cfg.to_dict(), seed=int(cfg.ppo.seed), env_steps=start_step + last["step"],
        wall_clock_s=round(start_wall + time.time() - t0, 1), metrics=last["metrics"],
        # Brax hands params out before it evaluates them: `latest`'s metrics are usually the eval
        # before its env_steps (this says which); `best`'s are its own.
        metrics_env_steps=last["metrics_step"],
        training_metrics=last["training_metrics"], time_to_criterion=last["time_to_criterion"],
        initialised_from=initialised_from, git_revision=revision, jax_devices=devices))
    if where == latest:
      last["save"] = time.time()

  def policy_params_fn(step, make_policy, params):
    last["step"], last["params"] = int(step), params   # Brax evaluates these params next
    if time.time() - last["save"] >= 60.0 * cfg.checkpoint_minutes:
      save(params)

  def progress_fn(step, metrics):
    scalars = {k: float(v) for k, v in metrics.items() if jax.numpy.ndim(v) == 0}
    is_eval = any(k.startswith("eval/") for k in scalars)
    if not is_eval:
      # On several devices Brax's training-metrics callback runs once per device, the later ones
      # at the same step with a steps/s over no time: the first one's row is kept.
      if int(step) <= last["training_step"]:
        return
      last["training_step"] = int(step)
    last["metrics" if is_eval else "training_metrics"] = scalars
    if is_eval:
      last["metrics_step"] = start_step + int(step)
    wall = start_wall + time.time() - t0
    if (is_eval and last["time_to_criterion"] is None
        and scalars.get("eval/episode_success", 0.0) >= cfg.success_criterion):
      last["time_to_criterion"] = dict(env_steps=start_step + int(step), wall_clock_s=round(wall, 1),
                                       eval_success=scalars["eval/episode_success"])
    if is_eval and last["params"] is not None and scalars.get("eval/episode_success", 0.0) > last["best"]:
      last["best"] = scalars["eval/episode_success"]
      save(last["params"], best)
    logger.log(start_step + int(step), metrics, wall)
    if is_eval and budget > 0 and last["params"] is not None:
      interval = wall - last["eval_wall"] if last["eval_wall"] is not None else 0.0
      last["eval_wall"] = wall
      if wall + interval > budget:
        save(last["params"])
        raise BudgetSpent(f"stopped at {start_step + int(step)} env steps: {wall:.0f} s of the "
                          f"{budget:.0f} s wall-clock budget, one more evaluation would pass it")

  # A resumed run draws new PRNG streams (seed + steps done), not a replay of the first ones.
  try:
    _, params, _ = ppo.train(
        environment=env, eval_env=env_lib.BipedEnv(eval_env_config(cfg.env)),
        num_timesteps=remaining, num_evals=int(cfg.ppo.num_evals),
        seed=int(cfg.ppo.seed) + start_step, restore_params=restore, progress_fn=progress_fn,
        policy_params_fn=policy_params_fn, **ppo_kwargs(cfg))
    save(params)
  except BudgetSpent as stop:
    params = last["params"]
    print(stop)
  logger.close()
  return params, last["metrics"]
