"""Training runs on Brax PPO: configs, logging (progress bar, CSV, TensorBoard, curve PNG),
wall-clock checkpoints and resume.

Resuming (`resume=True`) restores the latest checkpoint's (normalizer, policy, value) params
through `ppo.train(restore_params=...)` and carries its env-step count and wall-clock on; Brax
starts a fresh optimizer state (Adam moments) and PRNG stream, so a resumed run is not bit-identical
to an uninterrupted one.
"""
from __future__ import annotations

import csv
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
from mjx_setup import curriculum as curriculum_lib
from mjx_setup import env as env_lib
from mjx_setup import jump_reference
from mjx_setup import networks
from mjx_setup import rewards as rewards_lib

LATEST = "latest"
BEST = "best"   # the params of the best evaluation so far (eval/episode_success), same format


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
      depth_pool=4,                 # depth encoder: 4x4 average pooling (networks.py says why)
      depth_features=32,
      training_metrics_steps=200_000,   # env steps between training-episode metric logs
      seed=0,
  ))


KINDS = ("walk", "target")
TARGET_TERRAINS = ("jump",)   # terrains with an expert motion for a target policy


def run_config(kind: str = "walk", terrain: Optional[str] = None) -> ml_collections.ConfigDict:
  """The paper-default run config of a policy: "walk", or "target" on a `terrain` (TARGET_TERRAINS)."""
  if kind not in KINDS:
    raise ValueError(f"unknown policy kind {kind!r}; expected one of {KINDS}")
  if kind == "target" and terrain not in TARGET_TERRAINS:
    raise ValueError(f"no target policy for terrain {terrain!r}; target terrains: {TARGET_TERRAINS}")
  if kind == "walk" and terrain not in (None, "flat"):
    raise ValueError(f"the walk policy trains on flat ground, not terrain {terrain!r}")
  env = env_lib.default_config()
  env.depth = "external"
  env.end_on_success = False   # an episode's end at success would cut its return (env.py)
  ppo_cfg = ppo_config()
  if kind == "target":
    # The jump target policy: from a standing start 0.5-0.7 m before the block, follow the
    # expert jump (jump_reference.py) over it and land; success is tau_theta held for 0.5 s. Same
    # action space as the walk policy (PD offsets), around its own expert motion.
    env.terrain = terrain
    env.difficulty = 1.0                     # what it is judged on (the eval env)
    env.start_x = (0.5, 0.7)
    env.success = "tau_theta"
    env.reward = ml_collections.ConfigDict(dict(name="jump", params=rewards_lib.jump_params()))
    env.reference = jump_reference.default_params()
    env.actuation.mode = "pd_residual"
    # Guided curriculum: stage 1 raises the block from 0.1 m under full assistance, stage 2 fades
    # it, stage 3 pushes. A jump needs a stronger base assistance than walking: at the walk's
    # height/speed gains (2000 N/m, 150 N s/m) the assisted expert hit the block's face in a MuJoCo C
    # probe, at these it clears the 0.5 m block and lands standing. Tilt stays below gravity's
    # toppling stiffness (see the walk config).
    env.assist.level = 1.0
    env.assist.joint_kp = 0.0
    env.assist.joint_kd = 0.0
    env.assist.tilt_kp = 250.0
    env.assist.height_kp = 8000.0
    env.assist.height_kd = 800.0
    env.assist.speed_kp = 600.0
    # Stage 2's level settles where success_step x success rate = failure_step x failure rate:
    # at the default 0.1 / 0.05 (1/3 success) this run held at assistance ~0.38 for 2M steps;
    # 0.025 settles at 1/5 success; the run then faded on (0.37 -> 0.17 over 4.9M steps).
    env.assist.failure_step = 0.025
    env.curriculum.difficulty = 0.2
    env.curriculum.difficulty_step = 0.1
    env.curriculum.push_step = 0.1
    ppo_cfg.num_timesteps = 80_000_000   # the jump run neared 90% unassisted at ~64M (docs/history.md)
    ppo_cfg.episode_length = 180      # 3 s: the 1.6 s jump, 0.5 s settled and some slack
    ppo_cfg.num_eval_envs = 64
    ppo_cfg.num_evals = 60            # an eval is 64 x 180 steps: cheap; checkpoints follow evals
  if kind == "walk":
    # The paper's walk policy: flat ground, following the expert motion. Actions are PD offsets
    # from the expert motion (actuation.py says why). Guided assistance holds the base up, level
    # and moving at first and fades per env as episodes succeed (assist.py); the motors' PD loop
    # already pulls the joints toward the expert motion, so the assistance adds no joint forces.
    env.terrain = "flat"
    env.reward = ml_collections.ConfigDict(dict(name="walk", params=rewards_lib.walk_params()))
    env.actuation.mode = "pd_residual"
    env.assist.level = 1.0
    env.assist.joint_kp = 0.0
    env.assist.joint_kd = 0.0
    # Gravity topples the robot with ~m g h = 39 kg * 9.8 * 0.9 m = 340 N m/rad of tilt. A tilt
    # stiffness above that (the default 600 at levels > 0.6) balances the robot for the policy,
    # which then never learns to: the torque-level run stalled at level ~0.4, where it first had
    # to. At 250 even full assistance leaves it unstable, only slower to fall (and damped).
    env.assist.tilt_kp = 250.0
    ppo_cfg.num_timesteps = 15_000_000
    ppo_cfg.episode_length = 1200     # 20 s: 10-12.2 m at >= 0.6 m/s
    ppo_cfg.num_eval_envs = 64
    ppo_cfg.num_evals = 16            # an eval (64 x 1200 steps) costs ~1 min here: every ~1M steps
  return ml_collections.ConfigDict(dict(
      kind=kind, terrain=env.terrain, env=env, ppo=ppo_cfg, checkpoint_minutes=10.0,
      # First (deterministic, unassisted) Brax eval at or above this success rate is recorded in
      # the manifest as time_to_criterion: the walk's "time to walk" (95%), a target's 90%.
      success_criterion=0.95 if kind == "walk" else 0.9))


def network_factory(cfg: ml_collections.ConfigDict):
  return networks.factory(cfg.policy_hidden, cfg.value_hidden, cfg.depth_pool, cfg.depth_features)


def eval_env_config(env_cfg: ml_collections.ConfigDict) -> ml_collections.ConfigDict:
  """The env a policy is judged on: the training env at its difficulty without the curriculum
  (no assistance, no pushes), success ending the episode."""
  cfg = env_cfg.copy_and_resolve_references()
  cfg.assist.level = 0.0
  cfg.end_on_success = True
  if "start_states_share" in cfg:   # judged from its own starts, not other policies' snapshots
    cfg.start_states_share = 0.0
  if "curriculum" in cfg:
    cfg.curriculum = curriculum_lib.default_params()
  return cfg


EVAL_CSV, TRAINING_CSV = "metrics.csv", "training.csv"
# Progress-bar fields (name, logged key, format) of eval and training rows, where a run logs them.
BAR_EVAL = (("eval_reward", "eval/episode_reward", "{:.1f}"),
            ("eval_success", "eval/episode_success", "{:.2f}"))
BAR_TRAINING = (("steps_per_s", "episode/sps", "{:,.0f}"),
                ("reward", "episode/sum_reward", "{:.1f}"),
                ("reward", "episode/setup_reward", "{:.3f}"),
                ("success", "episode/success", "{:.2f}"),
                ("assist", "episode/assist_per_step", "{:.2f}"),
                ("difficulty", "episode/difficulty_per_step", "{:.2f}"))


class RunLogger:
  """CSV + TensorBoard + tqdm progress bar; the curve PNG is drawn from the CSVs.

  Brax reports two kinds of rows: evaluations (keys "eval/...", the unassisted eval env) go to
  metrics.csv, training-episode means (keys "episode/...", with the assistance level) to
  training.csv.
  """

  def __init__(self, out: pathlib.Path, total_steps: int, start_step: int, show_bar: bool = True):
    from tensorboardX import SummaryWriter
    from tqdm import tqdm
    self.out = out
    self.writer = SummaryWriter(str(out / "tb"))
    self.bar = tqdm(total=total_steps, initial=start_step, unit="step", dynamic_ncols=True,
                    disable=not show_bar)
    self.postfix = {}

  def log(self, step: int, metrics: dict, wall: float):
    row = {"step": step, "wall_s": round(wall, 1)}
    row.update({k: float(v) for k, v in metrics.items() if jax.numpy.ndim(v) == 0})
    is_eval = any(k.startswith("eval/") for k in row)
    csv_path = self.out / (EVAL_CSV if is_eval else TRAINING_CSV)
    append_csv(csv_path, row)
    for k, v in row.items():
      if k != "step":
        self.writer.add_scalar(k, v, step)
    shown = (BAR_EVAL if is_eval else BAR_TRAINING)
    self.postfix.update({name: fmt.format(row[key]) for name, key, fmt in shown if key in row})
    self.bar.update(step - self.bar.n)
    self.bar.set_postfix(self.postfix)

  def close(self):
    self.bar.close()
    self.writer.close()
    plot_curves(self.out, self.out / "learning_curve.png")


def append_csv(path: pathlib.Path, row: dict) -> None:
  """Appends `row` under its own columns. Brax's key sets vary between rows (the first eval has no
  eval/walltime, a training row without finished episodes has no episode metrics), so a row with
  new keys rewrites the file (atomically) with the wider header; missing values stay empty."""
  rows, fields = [], []
  if path.exists():
    with path.open(newline="") as f:
      reader = csv.DictReader(f)
      fields, rows = list(reader.fieldnames or []), list(reader)
  new_keys = [k for k in row if k not in fields]
  if rows and not new_keys:
    with path.open("a", newline="") as f:
      csv.DictWriter(f, fieldnames=fields).writerow(row)
    return
  tmp = path.with_name(f".{path.name}.tmp")
  with tmp.open("w", newline="") as f:
    writer = csv.DictWriter(f, fieldnames=fields + new_keys)
    writer.writeheader()
    writer.writerows(rows + [row])
  tmp.replace(path)


def truncate_csv(path: pathlib.Path, max_step: int) -> None:
  """Drops the rows of a log CSV whose step is beyond `max_step` (atomically)."""
  if not path.exists():
    return
  with path.open(newline="") as f:
    reader = csv.DictReader(f)
    fields, rows = list(reader.fieldnames or []), list(reader)
  tmp = path.with_name(f".{path.name}.tmp")
  with tmp.open("w", newline="") as f:
    writer = csv.DictWriter(f, fieldnames=fields)
    writer.writeheader()
    writer.writerows(r for r in rows if float(r["step"]) <= max_step)
  tmp.replace(path)


CURVES = ((EVAL_CSV, "eval/episode_reward", "eval reward (unassisted)"),
          (EVAL_CSV, "eval/episode_success", "eval success (unassisted)"),
          (EVAL_CSV, "eval/avg_episode_length", "eval episode length (unassisted, steps)"),
          (EVAL_CSV, "eval/episode_progress", "eval distance walked (unassisted, m)"),
          (EVAL_CSV, "eval/switched", "eval: switched to the target (share)"),
          (TRAINING_CSV, "episode/success", "training success (assisted; setup: sampled)"),
          (TRAINING_CSV, "episode/setup_reward", "setup reward per setup step"),
          (TRAINING_CSV, "episode/switch_distance", "switch distance before the artifact (m)"),
          (TRAINING_CSV, "episode/assist_per_step", "assistance level"),
          (TRAINING_CSV, "episode/difficulty_per_step", "curriculum: terrain difficulty"),
          (TRAINING_CSV, "episode/push_per_step", "curriculum: push level"))


def plot_curves(run_dir: pathlib.Path, png: pathlib.Path):
  """Learning curves of a run directory's CSVs (the panels whose data exist)."""
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  tables = {}
  for name in {c[0] for c in CURVES}:
    path = pathlib.Path(run_dir) / name
    if path.exists():
      with path.open() as f:
        tables[name] = list(csv.DictReader(f))
  panels = [c for c in CURVES if tables.get(c[0]) and c[1] in tables[c[0]][0]]
  if not panels:
    return
  cols = min(3, len(panels))
  rows = math.ceil(len(panels) / cols)
  fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.2 * rows), dpi=110, squeeze=False)
  for ax in axes.flat[len(panels):]:
    ax.axis("off")
  for ax, (name, key, title) in zip(axes.flat, panels):
    rows = tables[name]
    ax.plot([float(r["step"]) for r in rows], [float(r.get(key) or math.nan) for r in rows])
    ax.set_xlabel("env steps")
    ax.set_title(title)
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
      wrap_env_fn=env_lib.wrap, deterministic_eval=True, log_training_metrics=True,
      training_metrics_steps=int(p.training_metrics_steps))


def initial_params(cfg: ml_collections.ConfigDict, env=None):
  """Untrained (normalizer, policy, value) of the configured network, built as Brax's ppo.train
  builds them (running statistics of the non-pixel observations, the networks' init): the
  structure, shapes and dtypes a checkpoint of this config must have."""
  import jax.numpy as jnp
  from brax.training.acme import running_statistics
  env = env or env_lib.BipedEnv(cfg.env)
  nets = network_factory(cfg.ppo)(env.observation_size, env.action_size,
                                  preprocess_observations_fn=_normalizer(cfg))
  k_policy, k_value = jax.random.split(jax.random.PRNGKey(int(cfg.ppo.seed)))
  obs = {k: jax.ShapeDtypeStruct(tuple(v)[-1:], jnp.float32)
         for k, v in env.observation_size.items() if not k.startswith("pixels/")}
  return (running_statistics.init_state(obs), nets.policy_network.init(k_policy),
          nets.value_network.init(k_value))


def with_action_std(policy_params, std: float, trailing_outputs: int = 0):
  """Policy params whose tanh-Gaussian scale is `std` in every state (pre-tanh).

  Brax's head outputs (loc, scale) with scale = softplus(out) + 0.001; zeroing the scale half of
  the output layer's kernel and setting its bias to softplus^-1(std - 0.001) fixes it, leaving the
  mean untouched. Used to lower a resumed run's exploration noise. `trailing_outputs` outputs after
  the (loc, scale) halves are left alone (the setup policy's switch logit: 1).
  """
  import jax.numpy as jnp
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
RUN_FILES = (LATEST, BEST, EVAL_CSV, TRAINING_CSV, "tb", "config.json")


def check_run_dir(out: pathlib.Path, resume: bool) -> pathlib.Path:
  """The run's latest/ checkpoint path; refuses to start over a run, or to resume none."""
  latest = out / LATEST
  if resume and not latest.exists():
    raise FileNotFoundError(f"nothing to resume in {out}: {latest} is missing")
  found = [name for name in RUN_FILES if (out / name).exists()]
  if found and not resume:
    raise FileExistsError(f"{out} already holds a run ({', '.join(found)}); pass --resume to "
                          "continue it, or --run-dir DIR to start a new one")
  return latest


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
  start_step, start_wall, restore = 0, 0.0, None
  if resume:
    manifest = checkpoints.read_manifest(latest)
    start_step, start_wall = int(manifest["env_steps"]), float(manifest["wall_clock_s"])
    resume_curriculum(cfg.env, manifest.get("training_metrics", {}))
  env = env_lib.BipedEnv(cfg.env)
  if resume:
    restore = checkpoints.load(latest, like=initial_params(cfg, env))
    if reset_action_std is not None:
      restore = (restore[0], with_action_std(restore[1], reset_action_std), restore[2])
  remaining = int(cfg.ppo.num_timesteps) - start_step
  if remaining <= 0:
    raise ValueError(f"{latest} already has {start_step} >= num_timesteps={cfg.ppo.num_timesteps} steps")
  out.mkdir(parents=True, exist_ok=True)
  if resume:   # rows a stopped run logged after its last checkpoint are redone from it
    truncate_csv(out / TRAINING_CSV, start_step)
    truncate_csv(out / EVAL_CSV, start_step - 1)   # Brax evaluates the restored params again
  (out / "config.json").write_text(cfg.to_json(indent=2))

  logger = RunLogger(out, start_step + planned_steps(remaining, cfg.ppo), start_step, show_bar=progress)
  t0 = time.time()
  best = out / BEST
  revision = checkpoints.git_revision()   # the code this process runs (read once: commits may follow)
  last = dict(save=time.time(), step=0, metrics={}, metrics_step=None, training_metrics={}, params=None,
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
        git_revision=revision))
    if where == latest:
      last["save"] = time.time()

  def policy_params_fn(step, make_policy, params):
    last["step"], last["params"] = int(step), params   # Brax evaluates these params next
    if time.time() - last["save"] >= 60.0 * cfg.checkpoint_minutes:
      save(params)

  def progress_fn(step, metrics):
    scalars = {k: float(v) for k, v in metrics.items() if jax.numpy.ndim(v) == 0}
    is_eval = any(k.startswith("eval/") for k in scalars)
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

  # A resumed run draws new PRNG streams (seed + steps done), not a replay of the first ones.
  _, params, _ = ppo.train(
      environment=env, eval_env=env_lib.BipedEnv(eval_env_config(cfg.env)),
      num_timesteps=remaining, num_evals=int(cfg.ppo.num_evals),
      seed=int(cfg.ppo.seed) + start_step, restore_params=restore, progress_fn=progress_fn,
      policy_params_fn=policy_params_fn, **ppo_kwargs(cfg))
  save(params)
  logger.close()
  return params, last["metrics"]


def load_run_config(path: Optional[str], kind: str, terrain: Optional[str] = None
                    ) -> ml_collections.ConfigDict:
  """The default run config of `kind` (on `terrain`), with the overrides of a JSON file (nested
  like it)."""
  cfg = run_config(kind, terrain)
  if path:
    merge_config(cfg, load_run_config_overrides(path))
  return cfg


def load_run_config_overrides(path) -> dict:
  """The overrides of a JSON config file (a clear error if it is missing or not JSON)."""
  file = pathlib.Path(path)
  if not file.is_file():
    raise FileNotFoundError(f"config file not found: {file}")
  try:
    return json.loads(file.read_text())
  except json.JSONDecodeError as e:
    raise ValueError(f"config file {file} is not valid JSON: {e}") from e


def merge_config(cfg: ml_collections.ConfigDict, overrides: dict, prefix: str = "") -> None:
  """Sets nested `overrides` on `cfg` in place; an unknown key raises an error naming it."""
  for key, value in overrides.items():
    if key not in cfg:
      raise ValueError(f"unknown config key {prefix}{key!r}; known: {sorted(cfg.keys())}")
    if isinstance(cfg[key], ml_collections.ConfigDict) and isinstance(value, dict):
      merge_config(cfg[key], value, f"{prefix}{key}.")
    else:
      cfg[key] = tuple(value) if isinstance(cfg[key], tuple) else value


def checkpoint_config(path) -> ml_collections.ConfigDict:
  """The run config stored in a checkpoint's manifest."""
  return ml_collections.ConfigDict(checkpoints.read_manifest(path)["config"])


def load_params(path):
  """((normalizer, policy, value), run config, manifest) of a checkpoint directory from `train`."""
  manifest = checkpoints.read_manifest(path)
  cfg = checkpoint_config(path)
  env = env_lib.BipedEnv(cfg.env)
  return checkpoints.load(path, like=initial_params(cfg, env)), cfg, manifest


def load_policy(path, deterministic: bool = True):
  """(policy(obs, key) -> action, run config, manifest) from a checkpoint directory of `train`."""
  params, cfg, manifest = load_params(path)
  env = env_lib.BipedEnv(cfg.env)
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
