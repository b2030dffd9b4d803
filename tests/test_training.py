"""train.py's pipeline on a tiny Brax PPO run (the jump target config: batched depth, the guided
curriculum, our networks; the walk config differs only in its env): logs, checkpoint, resume with the
step count carried on, eval, and clear errors for missing/corrupt/mismatched checkpoints."""
import csv
import os
import shutil
import signal
import subprocess
import sys
import textwrap

import jax
import numpy as np
import pytest

from mjx_setup.policies import checkpoints
from mjx_setup.policies import saved
from mjx_setup.policies import system_rollout
from mjx_setup.sim import env as env_lib
from mjx_setup.sim import rollouts
from mjx_setup.training import config as training_config
from mjx_setup.training import logs as training_logs
from mjx_setup.training import ppo as training_ppo


def tiny_config():
  cfg = training_config.run_config("target", "jump")   # depth stays "external": batched depth
  p = cfg.ppo
  p.num_timesteps, p.num_envs, p.num_eval_envs, p.episode_length = 320, 8, 4, 40
  p.batch_size, p.num_minibatches, p.unroll_length, p.num_updates_per_batch = 8, 2, 5, 1
  p.num_evals, p.policy_hidden, p.value_hidden = 2, (16,), (16,)
  p.training_metrics_steps = 40
  cfg.checkpoint_minutes = 0.0
  return cfg


@pytest.fixture(scope="module")
def run(tmp_path_factory):
  out = tmp_path_factory.mktemp("target_jump")
  cfg = tiny_config()
  training_ppo.train(cfg, out, progress=True)
  first = checkpoints.read_manifest(out / "latest")
  return cfg, out, first


def test_run_writes_logs_curve_and_checkpoint(run):
  cfg, out, manifest = run
  assert manifest["env_steps"] == training_ppo.planned_steps(320, cfg.ppo) == 320
  assert manifest["seed"] == 0
  assert manifest["config"]["ppo"]["num_envs"] == 8 and manifest["git_revision"]
  assert (out / "metrics.csv").read_text().splitlines()[0].startswith("step,wall_s")
  with (out / "metrics.csv").open() as f:
    rows = list(csv.DictReader(f))
  assert len(rows) == cfg.ppo.num_evals
  for row in rows:   # values under their own column, whatever keys a later eval adds
    assert None not in row and 0.0 <= float(row["eval/episode_success"]) <= 1.0
    assert np.isfinite(float(row["eval/episode_reward"])) and row["eval/episode_progress"]
  assert [int(r["step"]) for r in rows] == [0, 320]
  with (out / "training.csv").open() as f:
    training_rows = list(csv.DictReader(f))
  for key in ("episode/assist_per_step", "episode/difficulty_per_step", "episode/push_per_step"):
    levels = [float(r[key]) for r in training_rows if r.get(key)]
    assert levels and all(0.0 <= v <= 1.0 for v in levels), key
  # Stage 1 of the curriculum: the block starts at difficulty 0.2 and moves from there.
  assert any(float(r["episode/difficulty_per_step"]) <= 0.2 + 1e-6 for r in training_rows
             if r.get("episode/difficulty_per_step"))
  assert (out / "learning_curve.png").stat().st_size > 1000
  best = checkpoints.read_manifest(out / saved.BEST)   # the evaluated params, not the step-0 ones
  assert best["env_steps"] == best["metrics_env_steps"] == 320
  assert "eval/episode_success" in best["metrics"]
  assert any((out / "tb").iterdir())


def test_csv_rows_keep_their_columns_when_keys_change(tmp_path):
  path = tmp_path / "m.csv"
  training_logs.append_csv(path, {"step": 0, "a": 1.0})
  training_logs.append_csv(path, {"step": 1, "b": 2.0, "a": 3.0})
  training_logs.append_csv(path, {"step": 2, "b": 4.0})
  with path.open() as f:
    rows = list(csv.DictReader(f))
  assert [(r["step"], r["a"], r["b"]) for r in rows] == [("0", "1.0", ""), ("1", "3.0", "2.0"),
                                                         ("2", "", "4.0")]
  training_logs.truncate_csv(path, 1)
  with path.open() as f:
    assert [r["step"] for r in csv.DictReader(f)] == ["0", "1"]


def test_resume_continues_the_step_count(run):
  cfg, out, first = run
  cfg = cfg.copy_and_resolve_references()
  cfg.ppo.num_timesteps = first["env_steps"] + 320
  with pytest.raises(FileExistsError, match="--resume"):
    training_ppo.train(cfg, out, progress=False)
  training_ppo.train(cfg, out, resume=True, progress=False)
  second = checkpoints.read_manifest(out / "latest")
  assert second["env_steps"] >= first["env_steps"] + 320
  assert second["wall_clock_s"] > first["wall_clock_s"]
  params = checkpoints.load(out / "latest", like=saved.initial_params(cfg))
  assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(params))
  rows = (out / "metrics.csv").read_text().splitlines()[1:]
  steps = [int(float(r.split(",")[0])) for r in rows]
  assert steps == sorted(set(steps)) and steps[-1] >= second["env_steps"] - 1   # no repeated eval


def test_a_warm_started_run_begins_from_the_checkpoints_params_and_stops_at_its_budget(run, tmp_path):
  # One run for both (each Brax run compiles its training epoch anew): a warm start from the
  # fixture's best/ on another seed, with a wall-clock budget the first epoch spends.
  cfg, out, first = run
  cfg = cfg.copy_and_resolve_references()
  cfg.init_checkpoint = str(out / saved.BEST)
  cfg.ppo.seed = 3
  cfg.ppo.num_timesteps, cfg.ppo.num_evals = 640, 3   # two 320-step epochs: the compile spends
  cfg.wall_clock_budget_s = 1e-3                      # the budget in the first
  training_ppo.train(cfg, tmp_path / "warm", progress=False)
  warm = checkpoints.read_manifest(tmp_path / "warm" / "latest")
  source = checkpoints.read_manifest(out / saved.BEST)
  assert warm["initialised_from"] == dict(checkpoint=str(out / saved.BEST),
                                          env_steps=source["env_steps"],
                                          git_revision=source["git_revision"])
  # Stopped after the first epoch, with that epoch's evaluation saved; its own step count, from 0.
  assert warm["env_steps"] == warm["metrics_env_steps"] == first["env_steps"] == 320 < 640
  assert "eval/episode_success" in warm["metrics"]
  with pytest.raises(ValueError, match="wall_clock_budget_s"):
    training_ppo.train(cfg, tmp_path / "warm", resume=True, progress=False)
  # The observation normaliser carries the source's statistics on: its count is the source's
  # plus this run's steps, where a fresh run's is this run's alone.
  like = saved.initial_params(cfg)
  count = lambda path: float(checkpoints.load(path, like=like)[0].count.to_numpy())
  assert count(tmp_path / "warm" / "latest") > count(out / saved.BEST) + 0.9 * first["env_steps"]


def test_restored_params_have_the_fresh_params_types(run):
  # Same shapes, dtypes and weak types: a Python scalar restored as an array (the normalizer's
  # std_eps) would change the signature of every jitted function that takes the params.
  cfg, out, _ = run
  fresh = saved.initial_params(cfg)
  restored = checkpoints.load(out / "latest", like=fresh)
  assert jax.tree.structure(restored) == jax.tree.structure(fresh)
  assert jax.tree.leaves(jax.tree.map(jax.typeof, restored)) == \
      jax.tree.leaves(jax.tree.map(jax.typeof, fresh))


def test_eval_runs_the_checkpoint_in_one_batch(run):
  cfg, out, _ = run
  policy, loaded_cfg, _ = saved.load_policy(out / "latest")
  env = env_lib.BipedEnv(loaded_cfg.env)
  episodes = rollouts.rollout(env, policy, jax.random.PRNGKey(0), episodes=6, horizon=30)
  summary = episodes.summary()
  assert summary["episodes"] == 6 and 0.0 <= summary["distance"] <= 100.0
  assert episodes.steps.max() <= 30
  assert sum(episodes.failed_where().values()) == pytest.approx(100.0 - summary["success"], abs=0.2)
  # Walked off course: failed runs that ended within SIDE_EDGE of the field's side, either side.
  moved = episodes._replace(end_y=np.array([0.0, 2.2, -2.4, 0.0, 1.9, 2.1]),
                            success=np.array([False, False, False, True, False, True]))
  assert moved.at_the_side(2.5).tolist() == [False, True, True, False, False, False]
  # The rendered episode is the first success (else the one that got farthest), and its trajectory
  # is that episode's: it starts where that episode's reset put the robot.
  shown = episodes.shown
  assert shown == (int(np.argmax(episodes.success)) if episodes.success.any()
                   else int(np.argmax(episodes.max_x)))
  assert len(episodes.trajectory) == max(int(episodes.steps[shown]), 1)
  starts = jax.jit(jax.vmap(env.reset))(rollouts.start_keys(jax.random.PRNGKey(0), 6))
  assert abs(episodes.trajectory[0, 0] - float(starts.pipeline_state.start_x[shown])) < 0.05
  # The trained policy acts on the obs dict (a batch of one of those starts).
  action = policy(jax.tree.map(lambda a: a[:1], starts.obs), jax.random.PRNGKey(1))
  assert action.shape == (1, 12) and np.all(np.abs(np.asarray(action)) <= 1.0)
  import eval as eval_cli
  with pytest.raises(ValueError, match="holds a target policy for terrain 'jump', not a walk policy"):
    eval_cli.main(["walk", "--checkpoint", str(out / "latest")])


def test_resume_keeps_curriculum_levels_only_where_the_curriculum_moves_them():
  logged = {"episode/assist_per_step": 0.2, "episode/difficulty_per_step": 0.7,
            "episode/push_per_step": 0.8}
  cfg = training_config.run_config("target", "jump").env
  cfg.assist.level, cfg.curriculum.difficulty, cfg.curriculum.push = 1.0, 0.2, 0.0
  training_ppo.resume_curriculum(cfg, logged)
  assert (cfg.assist.level, cfg.curriculum.difficulty, cfg.curriculum.push) == (0.2, 0.7, 0.8)
  # Steps 0: the levels are fixed by the config, whatever was logged.
  cfg.assist.level = cfg.assist.success_step = cfg.assist.failure_step = 0.0
  cfg.curriculum.push = cfg.curriculum.push_step = 0.0
  cfg.curriculum.difficulty, cfg.curriculum.difficulty_step = 0.5, 0.0
  training_ppo.resume_curriculum(cfg, logged)
  assert (cfg.assist.level, cfg.curriculum.difficulty, cfg.curriculum.push) == (0.0, 0.5, 0.0)


def test_the_auto_reset_keeping_the_terrain_matches_brax_s():
  """training.ppo's AutoResetWrapper takes the terrain from the first state without a select: the
  same states as Brax's wrapper, through episodes that end (by timeout, every 3 steps) and restart
  on a new terrain from the curriculum (a failure lowers the difficulty)."""
  from brax.envs.wrappers import training as brax_training
  cfg = training_config.run_config("target", "hurdles")
  cfg.env.depth = "off"
  cfg.env.curriculum.difficulty = 0.5
  ours = training_ppo.wrap(env_lib.BipedEnv(cfg.env), episode_length=3)
  braxs = brax_training.AutoResetWrapper(ours.env)
  keys = jax.random.split(jax.random.PRNGKey(0), 2)
  zeros = jax.numpy.zeros((2, ours.action_size))
  states = [jax.jit(w.reset)(keys) for w in (ours, braxs)]
  steps = [jax.jit(w.step) for w in (ours, braxs)]
  for _ in range(7):
    states = [step(state, zeros) for step, state in zip(steps, states)]
    mine, theirs = (jax.tree.map(np.asarray, (s.pipeline_state, s.obs)) for s in states)
    jax.tree.map(np.testing.assert_array_equal, mine, theirs)
  difficulty = np.asarray(states[0].pipeline_state.terrain.difficulty)
  assert np.allclose(difficulty, 0.4)   # two timeouts: the terrain was swapped twice


def test_failed_runs_are_placed_by_where_the_base_ended():
  n = 4
  episodes = rollouts.Episodes(
      success=np.array([True, False, False, False]), distance=np.ones(n), fell=np.ones(n, bool),
      steps=np.ones(n, int), speed=np.ones(n), artifact_x=np.full(n, 1.0),
      artifact_end_x=np.full(n, 1.3), end_x=np.array([5.0, 0.5, 1.1, 2.0]), start_x=np.zeros(n),
      end_y=np.zeros(n), end_yaw=np.zeros(n),
      trajectory=np.zeros((1, 19)), heights=np.zeros((2, 2)))
  # the success (ended at 5 m) is in none of them; one failure each before, over and past
  assert episodes.failed_where() == {"before": 25.0, "over": 25.0, "past": 25.0}
  # Of the two runs the target handed back to walk, one (the success) made it: 25% failed after.
  summary = system_rollout.switch_summary(episodes, {"switch_x": np.array([-0.8, -0.9, np.nan, -1.0]),
                                             "returned": np.array([True, False, False, True])})
  assert (summary["returned_to_walk"], summary["failed_after_handback"]) == (50.0, 25.0)
  assert (summary["switched"], summary["mean_switch_x"]) == (75.0, -0.9)


def test_missing_corrupt_and_mismatched_checkpoints_are_named(run, tmp_path):
  cfg, out, _ = run
  with pytest.raises(checkpoints.CheckpointError, match="nowhere"):
    checkpoints.load(tmp_path / "nowhere")
  broken = tmp_path / "broken"
  shutil.copytree(out / "latest", broken)
  (broken / "manifest.json").write_text("{not json")
  with pytest.raises(checkpoints.CheckpointError, match="corrupt.*manifest"):
    checkpoints.load(broken)
  wider = cfg.copy_and_resolve_references()
  wider.ppo.policy_hidden = (32,)
  with pytest.raises(checkpoints.CheckpointError, match=r"latest/params: policy/params/MLP_0/hidden_0/\w+ has shape \(16,\), the config expects \(32,\)"):
    checkpoints.load(out / "latest", like=saved.initial_params(wider))


def test_kill_during_a_checkpoint_write_keeps_the_previous_one(run, tmp_path):
  cfg, out, _ = run
  target = tmp_path / "ckpt"
  shutil.copytree(out / "latest", target)
  before = checkpoints.read_manifest(target)
  # A child process writes a big checkpoint over `target` and is killed -9 mid-write.
  script = textwrap.dedent(f"""
      import numpy as np, os, sys
      from mjx_setup.policies import checkpoints
      big = {{"w": np.zeros((4000, 4000), np.float32)}}
      print("writing", flush=True)
      for _ in range(100):
          checkpoints.save({str(target)!r}, (big, big, big), {{"env_steps": -1}})
  """)
  child = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE)
  assert child.stdout.readline().strip() == b"writing"
  import time
  time.sleep(1.5)
  os.kill(child.pid, signal.SIGKILL)
  child.wait()
  after = checkpoints.read_manifest(target)
  assert after["env_steps"] in (before["env_steps"], -1)   # the old one, or a complete new one
  params = checkpoints.load(target)
  assert len(params) == 3
