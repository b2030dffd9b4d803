"""Start-state snapshots: the states a setup policy hands over from, as starts for a target policy.

A target policy trained from its own start distribution only knows the value of states near it; a
setup policy trained on AWTV goes wherever the target's value function rates a state too high (the
paper's limitation paragraph: "if we allowed further training of the target policies ... include
more states"; docs/history.md, "Jump target"). These are the states to train the target from: `recorder`
takes, per env and step of a system rollout, the state a role acted in; `select` keeps the setup
policy's (each a state it might have switched in; one it did switch in is the target's first);
`save` writes them and the env's `start_states` config draws from them (env.py).

A snapshot is stored relative to its terrain: x from the artifact's start, z above the ground
under the base. So it fits any terrain of the same kind (a single artifact; on a sequence, the
first one, or with `recorder(engaged=True)` the artifact the controller engaged, where it keeps
the gait's clock and swing flags too, so a robot started from it mid-stride steps on in phase).

`takeovers` keeps, from a sequence's recording, the state each run hands an artifact's setup
policy at its detection: what the policy before it (the walk, or the last artifact's target) left,
states a setup policy trained from the walk's approach alone never meets (the paper's discussion:
"the robot visits states in the terrain sequence that it does not experience when training the
setup policy on the individual terrain types"). `eval.py sequence --save-states DIR` writes them.

`relocated` moves snapshots to another distance before the artifact and heading (pose and motion
otherwise kept): the setup policy's own stances placed where the target succeeds from them, as
starts for the setup policy itself (setup run config `start_states`). From the command line:

  python -m mjx_setup.sim.start_states IN.npz OUT.npz --before 0.5 0.9 --yaw 0.3
"""
from __future__ import annotations

import argparse
import os
import pathlib
import sys
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mjx_setup import paths as paths_lib
from mjx_setup.sim import robot_state
from mjx_setup.sim import roles
from mjx_setup.sim import terrain as terrain_lib


class Snapshots(NamedTuple):
  """NumPy arrays from `select`, jax arrays from `load` (the env indexes them inside jit)."""
  qpos: Any   # (N, nq), x from the artifact's start, z above the ground under the base
  qvel: Any   # (N, nv)
  phase: Any = None   # (N,) the gait clock (env SimState.phase); None: a standing start's, 0
  swing: Any = None   # (N, 2) the swing flags; None: a standing start's, right leg first


STANDING_SWING = (1.0, 0.0)   # env.reset's swing flags: the right leg swings first


def to_relative(qpos, heights, artifact_x, grid: terrain_lib.GridSpec):
  """Batched qpos (B, nq) with x measured from `artifact_x` (B,) and z above the ground under it."""
  ground = jax.vmap(lambda h, x, y: terrain_lib.height_at(h, grid, x, y))(heights, qpos[:, 0],
                                                                          qpos[:, 1])
  return qpos.at[:, 0].add(-artifact_x).at[:, 2].add(-ground)


def placed(qpos, terrain: terrain_lib.Terrain, grid: terrain_lib.GridSpec):
  """One relative snapshot's qpos (nq,) placed before `terrain`'s artifact (inverse of to_relative)."""
  x = terrain.artifact_start[0] + qpos[0]
  return qpos.at[0].set(x).at[2].add(terrain_lib.height_at(terrain.heights, grid, x, qpos[1]))


def recorder(grid: terrain_lib.GridSpec, engaged: bool = False):
  """`record(state)` for rollouts.make_run: each env's relative qpos and qvel, the role acting and
  its artifact pair; x measured from the first artifact. With `engaged` (a sequence's states at
  each setup policy's takeover, starts for a setup run) x is measured from the artifact the
  controller engaged (the first before any), and the gait's clock and swing flags are kept: the
  setup policy steps on in the walk gait's phase. Without, they are not: those states start a
  target fine-tune, whose own motion starts at its beginning."""
  def record(state):
    sim = state.pipeline_state
    starts = sim.terrain.artifact_start
    out = dict(qvel=sim.data.qvel, role=state.info["role"], pair=state.info["pair"])
    if engaged:
      slot = jnp.clip(state.info["engaged"], 0, starts.shape[1] - 1)
      artifact_x = jnp.take_along_axis(starts, slot[:, None], axis=1)[:, 0]
      out.update(phase=sim.phase, swing=sim.swing)
    else:
      artifact_x = starts[:, 0]
    return dict(qpos=to_relative(sim.data.qpos, sim.terrain.heights, artifact_x, grid), **out)
  return record


def _kept(recorded: dict, keep: np.ndarray) -> Snapshots:
  """The recorded states at `keep` (T, B), the fields a recording holds (clock, swing: optional)."""
  return Snapshots(*(np.asarray(recorded[k])[keep] if k in recorded else None
                     for k in Snapshots._fields))


def select(recorded: dict, steps: np.ndarray, every: int, role: int = roles.SETUP,
           before_switch: int | None = None) -> Snapshots:
  """The recorded states (per step, (T, B, ...)) where `role` acted, every `every`th step of each
  episode, before it ended (`steps`: (B,) policy steps each episode ran). With `before_switch` K,
  only the states the target policy is handed: each episode's switch state (its first TARGET
  step) and its K steps before, whatever `role` and `every` say (episodes that never switch give
  none)."""
  if every < 1:
    raise ValueError(f"every must be >= 1, got {every}")
  t = np.arange(recorded["role"].shape[0])[:, None]
  alive = t < np.asarray(steps)[None, :]
  if before_switch is None:
    keep = (recorded["role"] == role) & (t % every == 0) & alive
  else:
    if before_switch < 0:
      raise ValueError(f"before_switch must be >= 0, got {before_switch}")
    is_target = (recorded["role"] == roles.TARGET) & alive
    first = np.argmax(is_target, axis=0)[None, :]
    keep = is_target.any(axis=0)[None, :] & (t <= first) & (t >= first - before_switch)
  return _kept(recorded, keep)


def takeovers(recorded: dict, steps: np.ndarray, pair: int) -> Snapshots:
  """Each episode's first state where artifact `pair`'s setup or target policy acted
  (recorder(engaged=True)'s recording, (T, B, ...); `steps` (B,) as for `select`): the state the
  controller handed its setup policy at the artifact's detection (which may switch on it at once).
  Episodes that never reached it give none."""
  t = np.arange(recorded["role"].shape[0])[:, None]
  acting = ((recorded["role"] != roles.DEFAULT) & (recorded["pair"] == pair)
            & (t < np.asarray(steps)[None, :]))
  keep = acting & (t == np.argmax(acting, axis=0)[None, :]) & acting.any(axis=0)[None, :]
  return _kept(recorded, keep)


def save(path, snapshots: Snapshots) -> pathlib.Path:
  """Writes `snapshots` to `path` (.npz) atomically (a temporary file, then a rename)."""
  path = pathlib.Path(path)
  if path.suffix != ".npz":
    raise ValueError(f"start states are saved as .npz, got {str(path)!r}")
  if len(snapshots.qpos) == 0:
    raise ValueError(f"no start states to save to {path} (the role never acted)")
  path.parent.mkdir(parents=True, exist_ok=True)
  tmp = path.with_name(path.name + ".tmp.npz")
  arrays = {k: np.asarray(v, np.float32) for k, v in snapshots._asdict().items() if v is not None}
  np.savez(tmp, **arrays)
  os.replace(tmp, path)
  return path


def read(path) -> Snapshots:
  """One .npz file's snapshots as NumPy arrays (unchecked shapes)."""
  path = pathlib.Path(path)
  if not path.is_file():
    raise FileNotFoundError(f"start states file {str(path)!r} does not exist")
  with np.load(path) as data:
    if "qpos" not in data or "qvel" not in data:
      raise ValueError(f"{path} has arrays {sorted(data)}, expected 'qpos' and 'qvel'")
    return Snapshots(*(data[k] if k in data else None for k in Snapshots._fields))


def load(paths: str, nq: int, nv: int) -> Snapshots:
  """Snapshots from one .npz path or several, comma-separated (concatenated), checked against the
  model's nq and nv, as jax arrays; a file without a gait clock and swing flags gets a standing
  start's."""
  parts = []
  for path in (paths_lib.locate(p.strip()) for p in str(paths).split(",")):
    q, v, phase, swing = read(path)
    if q.ndim != 2 or q.shape[1] != nq or v.shape != (q.shape[0], nv) or not len(q):
      raise ValueError(f"{path} holds qpos {q.shape} and qvel {v.shape}; this model needs "
                       f"(N, {nq}) and (N, {nv}) with N >= 1")
    n = len(q)
    phase = np.zeros(n, np.float32) if phase is None else phase
    swing = np.tile(np.asarray(STANDING_SWING, np.float32), (n, 1)) if swing is None else swing
    if phase.shape != (n,) or swing.shape != (n, 2):
      raise ValueError(f"{path} holds phase {phase.shape} and swing {swing.shape} for {n} states; "
                       f"expected ({n},) and ({n}, 2)")
    parts.append((q, v, phase, swing))
  return Snapshots(*(jnp.asarray(np.concatenate(column)) for column in zip(*parts)))


def relocated(snapshots: Snapshots, seed: int, before: tuple, yaw: float) -> Snapshots:
  """`snapshots` moved to a distance uniform in `before` = (near, far) m before the artifact's start
  (base x) and turned about the vertical to a heading uniform in [-yaw, yaw] rad (0: facing the
  artifact); the free joint's linear velocity (world frame) turns with it, everything else (height
  above the ground, y, joint angles and velocities, body-frame angular velocity) is kept."""
  near, far = (float(b) for b in before)
  if not 0.0 <= near <= far:
    raise ValueError(f"before must be (near, far) with 0 <= near <= far, got {tuple(before)}")
  if not 0.0 <= yaw <= np.pi:
    raise ValueError(f"yaw must be in [0, pi], got {yaw}")
  qpos, qvel = np.array(snapshots.qpos, np.float64), np.array(snapshots.qvel, np.float64)
  if qpos.ndim != 2 or qpos.shape[1] < 7 or qvel.ndim != 2 or qvel.shape[0] != len(qpos) \
      or qvel.shape[1] < 6:
    raise ValueError(f"snapshots of a free-floating base need qpos (N, >= 7) and qvel (N, >= 6), "
                     f"got {qpos.shape} and {qvel.shape}")
  rng = np.random.default_rng(seed)
  n = len(qpos)
  turn = rng.uniform(-yaw, yaw, n) - np.asarray(robot_state.yaw_of(qpos[:, 3:7]), np.float64)
  c, s = np.cos(turn / 2), np.sin(turn / 2)     # q <- (c, 0, 0, s) * q
  w, x, y, z = qpos[:, 3:7].T                   # (the right-hand sides are built before assigning)
  qpos[:, 3:7] = np.stack([c * w - s * z, c * x - s * y, c * y + s * x, c * z + s * w], axis=1)
  ct, st = np.cos(turn), np.sin(turn)
  vx, vy = qvel[:, :2].T
  qvel[:, 0], qvel[:, 1] = ct * vx - st * vy, st * vx + ct * vy
  qpos[:, 0] = -rng.uniform(near, far, n)
  return snapshots._replace(qpos=qpos.astype(np.float32), qvel=qvel.astype(np.float32))


def main(argv=None):
  p = argparse.ArgumentParser(prog="python -m mjx_setup.sim.start_states",
                              description="Write a copy of start states (eval.py --save-states) "
                              "moved before the artifact and turned toward it (relocated).")
  p.add_argument("source", help="the .npz of start states to move")
  p.add_argument("out", help="the .npz to write")
  p.add_argument("--before", type=float, nargs=2, default=(0.5, 0.9), metavar=("NEAR", "FAR"),
                 help="distance range (m) before the artifact's start, base x (default 0.5 0.9)")
  p.add_argument("--yaw", type=float, default=0.3,
                 help="heading range (rad) either side of facing the artifact (default 0.3)")
  p.add_argument("--seed", type=int, default=0, help="seed of the distances and headings")
  args = p.parse_args(argv)
  source = read(args.source)
  out = save(args.out, relocated(source, args.seed, args.before, args.yaw))
  print(f"wrote {out} ({len(source.qpos)} start states, {args.before[0]}-{args.before[1]} m before "
        f"the artifact, heading within +-{args.yaw} rad)")
  return 0


if __name__ == "__main__":
  from mjx_setup import cli
  sys.exit(cli.run(main))
