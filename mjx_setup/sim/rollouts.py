"""Batched episodes: N episodes from the env's start distribution under any `act` function, run in
jitted chunks (packing the running ones into smaller batches); evaluation and setup training use it.

Success % = episodes that succeeded as the env defines it (reached the terrain's goal without
falling; for a target policy judged by tau_theta, tau_theta held); Distance % = the share of the
start-to-goal length covered (capped at 100), averaged over episodes, where a tau_theta target's
goal is the end of its artifact (the jump's hands back to the walk policy there).
"""
from __future__ import annotations

from typing import Callable, NamedTuple, Optional, Tuple

import functools
import time

import jax
import jax.numpy as jnp
import numpy as np

from mjx_setup.sim import env as env_lib
from mjx_setup.sim import robot_state


SIDE_EDGE = 0.5   # m from the field's side: a failed run that ended there walked off course


class Episodes(NamedTuple):
  success: np.ndarray    # (N,) bool
  distance: np.ndarray   # (N,) fraction of the start-to-goal length covered, in [0, 1]
  fell: np.ndarray       # (N,) bool
  steps: np.ndarray      # (N,) policy steps until done (or the horizon)
  speed: np.ndarray      # (N,) mean forward speed (m/s) while running
  artifact_x: np.ndarray  # (N,) x where each episode's artifact starts (switch places are relative)
  artifact_end_x: np.ndarray  # (N,) x where it ends
  end_x: np.ndarray       # (N,) the base's x at each episode's end
  start_x: np.ndarray     # (N,) the base's x at each episode's start
  end_y: np.ndarray       # (N,) the base's y at each episode's end (the field is centred on y = 0)
  end_yaw: np.ndarray     # (N,) the base's heading (rad) there: a walker that turned away ends far
                          # to the side (docs/history.md, "Setup policy": the heading hold)
  trajectory: np.ndarray  # (steps of the shown episode, nq): its qpos per policy step, for rendering
  heights: np.ndarray     # (nrow, ncol): the shown episode's terrain
  shown: int = 0          # which episode `trajectory` is: the first that succeeded, else the
                          # farthest (of the first SHOWN_CANDIDATES)
  recorded: Optional[dict] = None   # make_run's `record` per step, (horizon, N, ...), if asked
  max_x: Optional[np.ndarray] = None            # (N,) the base's farthest x while running
  artifact_types: Optional[np.ndarray] = None   # (N, K) each episode's terrain: artifact codes,
  artifact_starts: Optional[np.ndarray] = None  # their start x
  artifact_ends: Optional[np.ndarray] = None    # and end x

  def summary(self) -> dict:
    return {"episodes": int(self.success.shape[0]),
            "success": round(100.0 * float(self.success.mean()), 1),
            "distance": round(100.0 * float(self.distance.mean()), 1),
            "fell": round(100.0 * float(self.fell.mean()), 1),
            "mean_speed": round(float(self.speed.mean()), 3)}

  def failed_where(self) -> dict:
    """% of all episodes that failed with the base before the artifact, over it, or past its end."""
    failed = ~self.success
    before, past = self.end_x < self.artifact_x, self.end_x >= self.artifact_end_x
    share = lambda mask: round(100.0 * float((failed & mask).mean()), 1)
    return {"before": share(before), "over": share(~before & ~past), "past": share(past)}

  def at_the_side(self, half_width: float) -> np.ndarray:
    """(N,) bool: failed runs whose base ended within SIDE_EDGE m of the field's side (|y| =
    half_width), i.e. that walked off course (the state has no heading: a walker that turns
    keeps going)."""
    return ~self.success & (np.abs(self.end_y) > half_width - SIDE_EDGE)


def where_rows(mask, x, y):
  """Per env: x where `mask` (one bool per row of the leading axes), else y, for arrays of any
  trailing shape (a batch's state leaves, observations, infos)."""
  return jnp.where(mask.reshape(mask.shape + (1,) * (x.ndim - mask.ndim)), x, y)


def start_keys(key: jax.Array, episodes: int) -> jax.Array:
  """The per-episode reset keys of `rollout(key, episodes)` (replays use them for the same starts)."""
  return jax.random.split(jax.random.split(key)[0], episodes)


def rollout(env: env_lib.BipedEnv, policy: Callable, key: jax.Array, episodes: int,
            horizon: int, info: Optional[dict] = None) -> Episodes:
  """Runs `episodes` envs for up to `horizon` policy steps; `policy(obs, key) -> action` (batched).

  Each env's episode ends at its first done (fall or goal); its outcome is the one at that step.
  `info` is added to the reset state's info (e.g. a guided-assistance level per env, "assist").
  """
  return run(env, lambda state, k: (policy(state.obs, k), state), key, episodes, horizon, info)[0]


def run(env: env_lib.BipedEnv, act: Callable, key: jax.Array, episodes: int, horizon: int,
        info: Optional[dict] = None) -> Tuple[Episodes, dict]:
  """`rollout` for an actor that sees the whole batched state: `act(state, key) -> (action, state)`
  may also update the state (system.py keeps each env's policy role in `state.info`). `info` is
  added to the reset state's info; returns the episodes and the final info (of each env's end)."""
  return make_run(env, lambda _, state, k: act(state, k), episodes, horizon, info)(None, key)


CHUNK = 60                   # policy steps per jitted chunk (1 s of control)
SHOWN_CANDIDATES = 8         # episodes whose trajectory is kept for a picture
BATCH_LEVELS = (256, 64, 16)  # batch sizes the still-running episodes are packed into
PACK_SHARE = 0.25            # packed once at most this share of the batch still runs


def make_run(env: env_lib.BipedEnv, act: Callable, episodes: int, horizon: int,
             info: Optional[dict] = None, record: Optional[Callable] = None) -> Callable:
  """`run` compiled once for any params: returns `run_with(params, key, progress=None) ->
  (Episodes, final info)` for an actor `act(params, state, key) -> (action, state)` (a training
  loop evaluates new params without recompiling). `record(state) -> dict of (N, ...)`, if given,
  is applied at every step to the state the action was chosen in (after `act`) and returned as
  Episodes.recorded.

  The rollout runs as jitted chunks of CHUNK steps from a Python loop that stops once every
  episode has ended (or at the horizon), and `progress(steps done, horizon, episodes still
  running)` is called after each chunk. In a batch larger than every BATCH_LEVELS size, once at
  most PACK_SHARE of it still runs, the running episodes (and the first SHOWN_CANDIDATES, kept for
  the picture) are packed into the smallest level that holds them, so ended episodes stop costing
  steps (not with `record`, which keeps every episode's steps). Packing is deterministic; a moved
  episode runs on in a smaller batch, whose XLA kernels may round differently (a chaotic fall can
  then end a few steps apart), and draws its sampled actions from other rows of the step's random
  numbers: a batch of at most 256 episodes (every single-terrain table) runs unpacked throughout.
  `run_with.timing` holds "compile_seconds", the time spent compiling (each batch size once),
  "run_seconds", the last run's wall-clock less its compiling, and "batch_sizes", those it used."""
  if episodes < 1 or horizon < 1:
    raise ValueError(f"need episodes >= 1 and horizon >= 1, got {episodes}, {horizon}")
  wrapped = env_lib.vmapped(env)
  chunks = -(-horizon // CHUNK)
  shown_from = min(episodes, SHOWN_CANDIDATES)

  def outcome(state):
    qpos = state.pipeline_state.data.qpos
    return dict(success=state.pipeline_state.succeeded, fell=state.metrics["fell"] > 0,
                x=qpos[:, 0], y=qpos[:, 1], quat=qpos[:, 3:7],
                info={k: state.info[k] for k in (info or {})})

  def body(params, keys, carry, t):
    state, alive, steps, x_max, end = carry
    alive = alive & (t < horizon)          # the last chunk's steps past the horizon do nothing
    action, state = act(params, state, keys[t])
    recorded = record(state) if record else {}
    state = wrapped.step(state, action)
    # An env whose episode ended runs on, its outcome kept from its end. Freezing its whole state
    # instead froze the batch's depth clock with it (BatchedDepthWrapper reads env 0's), and the
    # other envs' depth images stopped refreshing once env 0's episode was over.
    now = outcome(state)
    end = jax.tree.map(functools.partial(where_rows, alive), now, end)
    carry = (state, alive & ~(state.done > 0), steps + alive,
             jnp.where(alive, jnp.maximum(x_max, now["x"]), x_max), end)
    return carry, (state.pipeline_state.data.qpos[:shown_from], recorded)

  def step_keys(key):
    """The batch's key at each step (padded to whole chunks with the last)."""
    keys = jax.random.split(jax.random.split(key)[1], horizon)
    return jnp.concatenate([keys, jnp.repeat(keys[-1:], chunks * CHUNK - horizon, axis=0)])

  @jax.jit
  def begin(params, key):
    state = wrapped.reset(start_keys(key, episodes))
    state.info.update(info or {})
    carry = (state, jnp.ones(episodes, bool), jnp.zeros(episodes, jnp.int32),
             state.pipeline_state.start_x, outcome(state))
    keys = step_keys(key)
    shapes = jax.eval_shape(lambda c: body(params, keys, c, 0)[1], carry)
    buffers = jax.tree.map(lambda x: jnp.zeros((chunks * CHUNK,) + x.shape, x.dtype), shapes)
    terrain = state.pipeline_state.terrain
    fixed = dict(start_x=state.pipeline_state.start_x, goal_x=terrain.goal_x,
                 artifact_types=terrain.artifact_type, artifact_starts=terrain.artifact_start,
                 artifact_ends=terrain.artifact_end, heights=terrain.heights[:shown_from])
    return carry, buffers, keys, fixed

  @functools.partial(jax.jit, donate_argnums=(1, 2))
  def advance(params, carry, buffers, keys, i):
    steps = i * CHUNK + jnp.arange(CHUNK)
    carry, out = jax.lax.scan(functools.partial(body, params, keys), carry, steps)
    buffers = jax.tree.map(lambda b, o: jax.lax.dynamic_update_slice_in_dim(b, o, i * CHUNK, 0),
                           buffers, out)
    return carry, buffers, carry[1].sum()

  @jax.jit
  def pack(carry, rows):
    return jax.tree.map(lambda x: x[rows], carry)

  compiled, timing = {}, {"compile_seconds": 0.0, "run_seconds": 0.0, "batch_sizes": []}

  def advance_for(params, carry, buffers, keys, i):
    size = int(carry[1].shape[0])
    if size not in compiled:
      t0 = time.time()
      compiled[size] = advance.lower(params, carry, buffers, keys, i).compile()
      timing["compile_seconds"] += time.time() - t0
    return compiled[size](params, carry, buffers, keys, i)

  def compile_for(params, key):
    t0 = time.time()
    carry, buffers, keys, _ = begin(params, key)
    timing["compile_seconds"] += time.time() - t0
    advance_for(params, carry, buffers, keys, 0)

  def run_with(params, key, progress: Optional[Callable] = None):
    started, compiled_before = time.time(), timing["compile_seconds"]
    carry, buffers, keys, fixed = begin(params, key)
    timing["batch_sizes"] = [episodes]
    ids = np.arange(episodes)               # the episode in each row of the batch
    done = None                             # (steps, x_max, end) of every episode, once packed
    for i in range(chunks):
      carry, buffers, running = advance_for(params, carry, buffers, keys, i)
      running = int(running)
      if progress is not None:
        progress(min((i + 1) * CHUNK, horizon), horizon, running)
      if running == 0:
        break
      size = len(ids)
      fits = [n for n in BATCH_LEVELS if running + shown_from <= n < size]
      if (record is None and episodes > max(BATCH_LEVELS) and fits and running <= PACK_SHARE * size
          and i + 1 < chunks):
        alive = np.asarray(carry[1])
        done = _scatter(done, ids, jax.tree.map(np.asarray, carry[2:]), episodes)
        # Rows 0..shown_from-1 hold the picture's candidates throughout; then the running ones;
        # then ended ones as padding (their outcome is already kept).
        rest = [r for r in np.flatnonzero(alive) if r >= shown_from]
        pad = [r for r in range(shown_from, size) if not alive[r]]
        rows = np.asarray(list(range(shown_from)) + rest + pad)[:min(fits)]
        carry = pack(carry, jnp.asarray(rows))
        ids = ids[rows]
        timing["batch_sizes"].append(len(rows))
    done = _scatter(done, ids, jax.tree.map(np.asarray, carry[2:]), episodes)
    timing["run_seconds"] = time.time() - started - (timing["compile_seconds"] - compiled_before)
    steps, x_max, end = done
    f = jax.tree.map(np.asarray, fixed)
    qpos, recorded = jax.tree.map(lambda b: np.asarray(b)[:horizon], buffers)
    goal_x = f["artifact_ends"][:, 0] if env.config.get("success") == "tau_theta" else f["goal_x"]
    success, start_x = end["success"], f["start_x"]
    # The episode to show (render): the first success among the candidates, since a picture of a
    # policy's result should show what it does when it works; else the one that got farthest.
    shown = int(np.argmax(success[:shown_from]) if success[:shown_from].any()
                else np.argmax(x_max[:shown_from]))
    episodes_out = Episodes(
        success=success, distance=np.clip((x_max - start_x) / (goal_x - start_x), 0.0, 1.0),
        fell=end["fell"], steps=steps, speed=(end["x"] - start_x) / np.maximum(steps, 1) / env.dt,
        artifact_x=f["artifact_starts"][:, 0], artifact_end_x=f["artifact_ends"][:, 0],
        end_x=end["x"], start_x=start_x, end_y=end["y"],
        end_yaw=np.asarray(robot_state.yaw_of(jnp.asarray(end["quat"]))),
        trajectory=qpos[:max(int(steps[shown]), 1), shown], heights=f["heights"][shown],
        shown=shown, recorded=recorded if record else None, max_x=x_max,
        artifact_types=f["artifact_types"], artifact_starts=f["artifact_starts"],
        artifact_ends=f["artifact_ends"])
    return episodes_out, end["info"]

  run_with.compile = compile_for
  run_with.timing = timing
  return run_with


def _scatter(done, ids, batch, episodes):
  """`done` (full-size numpy pytree, or None) with the rows `ids` set from `batch`."""
  if done is None:
    done = jax.tree.map(lambda x: np.zeros((episodes,) + x.shape[1:], x.dtype), batch)
  def put(full, part):
    full[ids] = part
    return full
  return jax.tree.map(put, done, batch)
