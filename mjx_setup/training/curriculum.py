"""The guided curriculum (Tidd et al. 2020), per env and inside jit.

Every env carries three levels in `state.info`, and after each of its episodes one of them moves,
by the stage the env is in:
  stage 1, difficulty < 1:   terrain difficulty up `difficulty_step` after a success, down
                             `difficulty_back` after a failure, while the assistive forces act at
                             their starting level (assist.py);
  stage 2, full difficulty:  assistance level down `assist.success_step` after a success, up
                             `assist.failure_step` after a failure, until it reaches 0 (without
                             a stage 3 it goes on there);
  stage 3, no assistance:    push level up `push_step` after a success, down `push_back` after a
                             failure; a failure with no push left goes back to stage 2 (the
                             assistance up `assist.failure_step`). A push is a horizontal force of
                             push level x `max_push` N on the base, in a random direction, for
                             `push_duration` s, starting at random (on average every
                             `push_interval` s).
A timeout counts as a failure. A stage with a zero step is skipped (the walk policy has only stage
2: flat ground has no difficulty, and it is not pushed).

The env reads `info["assist"]` (force scale), `info["push_force"]` (world-frame force on the base)
and `info["push_level"]` (logged); its terrain carries its difficulty. A new difficulty takes effect
at the env's next episode: the wrapper swaps a fresh terrain into the state Brax's AutoResetWrapper
restores. The robot's start pose does not depend on the difficulty (it stands on the flat ground
before the artifact), but the restored first depth image still shows the old artifact until the
next 20 Hz depth frame (at most 2 control steps).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import ml_collections
from brax.envs.base import State, Wrapper

from mjx_setup.sim import rollouts
from mjx_setup.sim import terrain as terrain_lib

FULL = 1.0 - 1e-6   # a difficulty this close to 1 is the full terrain (float steps of 0.1)


def default_params() -> ml_collections.ConfigDict:
  return ml_collections.ConfigDict(dict(
      difficulty=1.0,          # starting terrain difficulty per env (stage 1 runs below 1)
      difficulty_step=0.0,     # stage 1: up after a success; 0 = no stage 1
      difficulty_back=0.05,    # stage 1: down after a failure
      push=0.0,                # starting push level in [0, 1]
      push_step=0.0,           # stage 3: up after a success; 0 = no pushes
      push_back=0.05,          # stage 3: down after a failure
      max_push=150.0,          # N at push level 1 (~40% of the robot's weight)
      push_duration=0.2,       # s
      push_interval=2.0,       # s, mean time between pushes
  ))


def params_of(env_config) -> ml_collections.ConfigDict:
  """The curriculum params of an env config (configs from before stages 1 and 3 have none)."""
  return env_config.get("curriculum", None) or default_params()


def active(env_config) -> bool:
  """Whether training on this env config needs the curriculum wrapper at all."""
  c = params_of(env_config)
  return env_config.assist.level > 0 or c.difficulty_step > 0 or c.push_step > 0 or c.push > 0


def next_levels(difficulty, assist, push, done, success, curriculum, assist_params):
  """Per env (difficulty, assist, push) after a step; only envs whose episode ended (`done`) move."""
  stage1 = (difficulty < FULL) & (curriculum.difficulty_step > 0)
  # A failure at the bottom of stage 3 (no assistance, no push) steps back into stage 2: some
  # assistance comes back. Without that, an env whose assistance reached 0 by one lucky success
  # stayed unassisted for good however often it then fell (the jump run, 2026-12-15). Without a
  # push stage, stage 2 goes on at level 0 the same way.
  back_from_stage3 = (push <= 0) & ~success
  stage2 = ~stage1 & ((assist > 0) | (curriculum.push_step <= 0) | back_from_stage3)
  stage3 = ~stage1 & ~stage2
  up = lambda step, back: jnp.where(success, step, -back)
  new_difficulty = jnp.clip(difficulty + up(curriculum.difficulty_step, curriculum.difficulty_back),
                            0.0, 1.0)
  new_assist = jnp.clip(assist - up(assist_params.success_step, assist_params.failure_step), 0.0, 1.0)
  new_push = jnp.clip(push + up(curriculum.push_step, curriculum.push_back), 0.0, 1.0)
  return (jnp.where(done & stage1, new_difficulty, difficulty),
          jnp.where(done & stage2, new_assist, assist),
          jnp.where(done & stage3, new_push, push))


class GuidedCurriculumWrapper(Wrapper):
  """Per-env guided curriculum (see the module docstring).

  Sits above Brax's EpisodeWrapper (so timeouts count as failures) and below its AutoResetWrapper
  (whose restored first state it edits); the levels live in `state.info`, which the auto-reset keeps.
  """

  def __init__(self, env):
    super().__init__(env)
    base = env.unwrapped
    self._params = params_of(base.config)
    self._assist = base.config.assist
    self._grid = base.grid
    self._kind = base._kind
    if self._params.difficulty_step > 0 and self._kind is None:
      raise ValueError("the curriculum's difficulty stage needs a single terrain, not a sequence")

  def _terrains(self, keys, difficulty):
    return jax.vmap(lambda k, d: terrain_lib.make_single(k, self._kind, d, self._grid))(keys, difficulty)

  def reset(self, rng):
    state = self.env.reset(rng)
    batch = rng.shape[:-1]
    c = self._params
    difficulty = jnp.full(batch, c.difficulty)
    state.info.update(
        assist=jnp.full(batch, self._assist.level), difficulty=difficulty,
        push_level=jnp.full(batch, c.push), push_force=jnp.zeros(batch + (3,)),
        push_left=jnp.zeros(batch, jnp.int32),
        curriculum_rng=jax.vmap(lambda k: jax.random.fold_in(k, 1))(rng))
    if c.difficulty_step > 0:
      sim = state.pipeline_state
      state = state.replace(pipeline_state=sim.replace(
          terrain=self._terrains(state.info["curriculum_rng"], difficulty)))
    return state

  def step(self, state: State, action) -> State:
    state = self.env.step(state, action)
    c, info = self._params, state.info
    done = state.done > 0
    success = state.pipeline_state.succeeded   # at any step of the episode that ended
    difficulty, assist, push = next_levels(info["difficulty"], info["assist"], info["push_level"],
                                           done, success, c, self._assist)
    keys = jax.vmap(lambda k: jax.random.split(k, 4))(info["curriculum_rng"])
    k_next, k_terrain, k_start, k_dir = (keys[:, i] for i in range(4))
    # Pushes: each env starts one with probability dt / push_interval per step when none is on.
    dt = self.env.unwrapped.dt
    steps = max(int(round(c.push_duration / dt)), 1)
    start = ((info["push_left"] == 0) & (push > 0)
             & (jax.vmap(jax.random.uniform)(k_start) < dt / c.push_interval))
    angle = jax.vmap(lambda k: jax.random.uniform(k, maxval=2 * jnp.pi))(k_dir)
    force = (push * c.max_push)[:, None] * jnp.stack([jnp.cos(angle), jnp.sin(angle),
                                                      jnp.zeros_like(angle)], axis=-1)
    left = jnp.where(start, steps, jnp.maximum(info["push_left"] - 1, 0))
    left = jnp.where(done, 0, left)
    force = jnp.where(start[:, None], force, info["push_force"])
    info.update(assist=assist, difficulty=difficulty, push_level=push, push_left=left,
                push_force=rollouts.where_rows(left > 0, force, jnp.zeros_like(force)),
                curriculum_rng=k_next)
    if c.difficulty_step > 0:
      first = info["first_pipeline_state"]
      changed = done & (difficulty != first.terrain.difficulty)
      terrain = jax.lax.cond(
          jnp.any(changed),
          lambda: jax.tree.map(lambda new, old: rollouts.where_rows(changed, new, old),
                               self._terrains(k_terrain, difficulty), first.terrain),
          lambda: first.terrain)
      info["first_pipeline_state"] = first.replace(terrain=terrain)
    return state
