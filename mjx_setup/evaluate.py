"""Batched evaluation: N episodes in one jitted rollout from the env's start distribution.

Success % = episodes that succeeded as the env defines it (reached the terrain's goal without
falling; for a target policy, tau_theta held); Distance % = the share of the start-to-goal length
covered (capped at 100), averaged over episodes, where a target policy's goal is the end of its
artifact (it hands back to the walk policy there).
"""
from __future__ import annotations

from typing import Callable, NamedTuple, Optional, Tuple

import jax
import jax.numpy as jnp
import numpy as np

from mjx_setup import env as env_lib
from mjx_setup import robot_state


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
  shown: int = 0          # which episode `trajectory` is: the first that succeeded, else 0
  recorded: Optional[dict] = None   # make_run's `record` per step, (horizon, N, ...), if asked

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


def make_run(env: env_lib.BipedEnv, act: Callable, episodes: int, horizon: int,
             info: Optional[dict] = None, record: Optional[Callable] = None) -> Callable:
  """`run` compiled once for any params: returns `run_with(params, key) -> (Episodes, final info)`
  for an actor `act(params, state, key) -> (action, state)` (a training loop evaluates new params
  without recompiling). `record(state) -> dict of (N, ...)`, if given, is applied at every step to
  the state the action was chosen in (after `act`) and returned as Episodes.recorded."""
  if episodes < 1 or horizon < 1:
    raise ValueError(f"need episodes >= 1 and horizon >= 1, got {episodes}, {horizon}")
  wrapped = env_lib.BatchedDepthWrapper(env_lib.brax_training.VmapWrapper(env)) \
      if env.config.depth == "external" else env_lib.brax_training.VmapWrapper(env)

  @jax.jit
  def go(params, key):
    k_act = jax.random.split(key)[1]
    state = wrapped.reset(start_keys(key, episodes))
    state.info.update(info or {})
    start_x = state.pipeline_state.start_x
    terrain = state.pipeline_state.terrain
    goal_x = terrain.artifact_end[:, 0] if env.config.get("success") == "tau_theta" else terrain.goal_x

    def outcome(state):
      qpos = state.pipeline_state.data.qpos
      return dict(success=state.pipeline_state.succeeded, fell=state.metrics["fell"] > 0,
                  x=qpos[:, 0], y=qpos[:, 1], quat=qpos[:, 3:7],
                  info={k: state.info[k] for k in (info or {})})

    def body(carry, k):
      state, alive, steps, x_max, end = carry
      action, state = act(params, state, k)
      recorded = record(state) if record else {}
      state = wrapped.step(state, action)
      # An env whose episode ended runs on, its outcome kept from its end. Freezing its whole state
      # instead froze the batch's depth clock with it (BatchedDepthWrapper reads env 0's), and the
      # other envs' depth images stopped refreshing once env 0's episode was over.
      now = outcome(state)
      end = jax.tree.map(lambda new, old: jnp.where(alive.reshape((-1,) + (1,) * (new.ndim - 1)),
                                                    new, old), now, end)
      carry = (state, alive & ~(state.done > 0), steps + alive,
               jnp.where(alive, jnp.maximum(x_max, now["x"]), x_max), end)
      return carry, (state.pipeline_state.data.qpos, recorded)

    init = (state, jnp.ones(episodes, bool), jnp.zeros(episodes, jnp.int32), start_x, outcome(state))
    (state, alive, steps, x_max, end), (qpos, recorded) = jax.lax.scan(body, init,
                                                            jax.random.split(k_act, horizon))
    success, fell = end["success"], end["fell"]
    distance = jnp.clip((x_max - start_x) / (goal_x - start_x), 0.0, 1.0)
    speed = (end["x"] - start_x) / jnp.maximum(steps, 1) / env.dt
    outcomes = dict(success=success, distance=distance, fell=fell, steps=steps, speed=speed,
                    artifact_x=terrain.artifact_start[:, 0], artifact_end_x=terrain.artifact_end[:, 0],
                    end_x=end["x"], start_x=start_x, end_y=end["y"],
                    end_yaw=robot_state.yaw_of(end["quat"]))   # once, from the end's orientation
    # The episode to show (render): the first success (argmax of all-False is 0), since a picture
    # of a policy's result should show what it does when it works. Only its qpos leaves the jit.
    shown = jnp.argmax(success)
    return outcomes, shown, qpos[:, shown], terrain.heights[shown], end["info"], recorded

  def run_with(params, key):
    outcomes, shown, qpos, heights, final_info, recorded = jax.tree.map(np.asarray, go(params, key))
    shown = int(shown)
    trajectory = qpos[:max(int(outcomes["steps"][shown]), 1)]
    return Episodes(**outcomes, trajectory=trajectory, heights=heights, shown=shown,
                    recorded=recorded if record else None), final_info
  return run_with
