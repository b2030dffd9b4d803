"""Searches the expert jump's keyframes (artifacts/jump.py MOTION) by CMA-ES on open-loop MJX rollouts.

An expert motion is only a useful prior for the target policy if the robot's own motors, tracking
it with an action of zero (the PD residual's zero, actuation.py), already carry the robot a long
way over the block. The hand-set keyframes do not: a MuJoCo C probe showed their push-off
pitching the torso forward by 0.9 rad and the base moving backwards. This script searches the
joint keyframes (hip_y, knee and an ankle offset per keyframe, and the keyframe times) for the jump
that, without assistance (or under tilt-only assistance, `--tilt-assist`), ends most often past the
block and standing, from the target policy's start distribution. It scores each candidate on the
same starts in one vmapped rollout through the env's own physics, so what it finds is what training
would see.

  python scripts/keyframe_search.py --generations 60 --out runs/jump_design.json

It writes the best keyframes in the form of artifacts/base.py's Keyframes, with the base height and forward
speed that jump reaches at each keyframe time (the base keyframes the jump reward and the
assistance follow), and the search's mean and best vector (.npz, for `--init`). No search so far
has found a jump that lands (docs/history.md, "Jump target"); artifacts/jump.py keeps the
hand-set keyframes.
"""
from __future__ import annotations

import argparse
import json
import time

import jax
import jax.numpy as jnp
import numpy as np

from mjx_setup import artifacts
from mjx_setup.sim import env as env_lib
from mjx_setup.sim import keyframes as keyframes_lib
from mjx_setup.sim import oracle
from mjx_setup.sim import robot_state
from mjx_setup.training import config as training_config

# The search vector: per moving keyframe (all but the first and the last, which stand) a time step
# and (hip_y, knee, ankle offset); the first keyframe is the standing pose at t = 0.
KEYS = artifacts.get("jump").motion
N_MOVING = len(KEYS.times) - 2
# hip_y, knee and the ankle offset stay within the joints' ranges (biped.xml; the ankle: roughly).
POSE_LOW, POSE_HIGH = (-2.0, 0.0, -0.8), (0.8, 2.4, 0.8)
HORIZON_S = 2.8   # s scored: the 1.6 s hand-set jump and ~1 s of standing (the landing check)
CLEARANCE = 0.55  # m: sole height above the start ground that clears the 0.5 m block


def initial_vector() -> np.ndarray:
  """The jump's keyframes as a search vector."""
  times = np.diff(KEYS.times)
  moving = np.stack([np.asarray(KEYS.hip)[1:-1],
                     np.asarray(KEYS.knee)[1:-1],
                     np.asarray(KEYS.ankle)[1:-1]], axis=1)
  return np.concatenate([times, moving.ravel()])


def keyframes(vector):
  """(times, hip, knee, ankle) keyframe arrays from a search vector (jax or NumPy)."""
  xp = jnp if isinstance(vector, jax.Array) else np
  steps = xp.clip(vector[:N_MOVING + 1], 0.05, 0.6)
  times = xp.concatenate([xp.zeros(1), xp.cumsum(steps)])
  moving = vector[N_MOVING + 1:].reshape(N_MOVING, 3)
  stand = xp.asarray([[KEYS.hip[0], KEYS.knee[0],
                       KEYS.ankle[0]]])
  poses = xp.clip(xp.concatenate([stand, moving, stand]), xp.asarray(POSE_LOW), xp.asarray(POSE_HIGH))
  return times, poses[:, 0], poses[:, 1], poses[:, 2]


def tilt_assist(env_config):
  """The target config's assistance with only its tilt and yaw forces (no height, speed or joint
  forces): what holds the torso level while the legs alone do the jumping."""
  params = env_config.assist.copy_and_resolve_references()
  params.update(height_kp=0.0, height_kd=0.0, speed_kp=0.0, joint_kp=0.0, joint_kd=0.0)
  return params


def make_rollout(env: env_lib.BipedEnv, n_starts: int, assist_level: float = 0.0):
  """jit(vectors (P, D), rng) -> metrics (P, n_starts, ...): every candidate on the same starts,
  with the tilt assistance (tilt_assist) at `assist_level` (0: none, the open-loop jump)."""
  horizon = int(round(HORIZON_S / env.dt))
  zero_action = jnp.zeros(env.action_size)
  assist = tilt_assist(env.config)

  def one(vector, state):
    times, hip, knee, ankle = keyframes(vector)
    sim0 = state.pipeline_state
    ground = sim0.data.qpos[2] - state.obs["state"][robot_state.SLICES["height"]]

    def control(carry, i):
      sim, fell_at, lift, reach, peak_tilt = carry
      ref = keyframes_lib.joints_at(i * env.dt, times, hip, knee, ankle)
      # tilt_assist has no height or speed forces: their targets (0) do not matter.
      data = env.simulate(sim, zero_action, ref, 0.0, 0.0, 0.0, assist_level, jnp.zeros(3), assist)
      new = sim.replace(data=data, contacts=env.foot_contacts(data))
      vec = env.state_vector(new, sim.contacts)
      fell = env.fell(vec)
      fell_at = jnp.where((fell_at < 0) & fell, (i + 1) * env.dt, fell_at)
      up = fell_at < 0
      soles = data.geom_xpos[jnp.asarray(env.idx.contact_geoms)]
      lift = jnp.where(up, jnp.maximum(lift, jnp.min(soles[:, 2]) - ground), lift)
      reach = jnp.where(up, jnp.maximum(reach, jnp.min(soles[:, 0]) - sim.terrain.artifact_end[0]),
                        reach)
      tilt = jnp.abs(vec[robot_state.SLICES["pitch"]]) + jnp.abs(vec[robot_state.SLICES["roll"]])
      peak_tilt = jnp.where(up, jnp.maximum(peak_tilt, tilt), peak_tilt)
      return (new, fell_at, lift, reach, peak_tilt), (data.qpos[2] - ground, data.qvel[0])

    carry0 = (sim0, -jnp.ones(()), jnp.zeros(()), -10.0 * jnp.ones(()), jnp.zeros(()))
    (sim, fell_at, lift, reach, peak_tilt), (z, vx) = jax.lax.scan(control, carry0,
                                                                   jnp.arange(horizon))
    feet_x = sim.data.geom_xpos[jnp.asarray(env.idx.contact_geoms), 0]
    standing = fell_at < 0
    landed = (oracle.traversed(sim.terrain, feet_x)
              & robot_state.both_feet_down(sim.contacts) & standing)
    roll, pitch, _ = robot_state.quat_to_euler(sim.data.qpos[3:7])
    return dict(landed=landed, reach=reach,
                standing=standing, fell_at=jnp.where(standing, horizon * env.dt, fell_at),
                tilt=jnp.abs(pitch) + jnp.abs(roll), peak_tilt=peak_tilt, lift=lift, z=z, vx=vx)

  def rollout(vectors, rng):
    states = jax.vmap(env.reset)(jax.random.split(rng, n_starts))
    per_start = jax.vmap(one, in_axes=(None, 0))
    return jax.vmap(per_start, in_axes=(0, None))(vectors, states)

  return jax.jit(rollout), horizon


def score(metrics, horizon_s: float, upright_weight: float = 1.0,
          tilt_weight: float = 0.0) -> np.ndarray:
  """(P,) mean over starts: landed past the block and standing counts most; then, before any fall,
  how far the rear sole got past the block's end (capped) and how high both feet rose (capped at
  the clearance); how long it stayed up, how level it ended and how far it tilted on the way."""
  m = {k: np.asarray(v) for k, v in metrics.items()}
  per_start = (3.0 * m["landed"] + np.clip(m["reach"], -1.5, 0.4)
               + 2.0 * np.clip(m["lift"], 0.0, CLEARANCE) + upright_weight * m["fell_at"] / horizon_s
               - 0.3 * np.where(m["standing"], np.minimum(m["tilt"], 1.0), 1.0)
               - tilt_weight * np.minimum(m["peak_tilt"], 1.0))
  return per_start.mean(axis=1)


class CMAES:
  """Plain CMA-ES (Hansen's tutorial, rank-mu and rank-one updates); maximises."""

  def __init__(self, mean, sigma, popsize, seed):
    n = len(mean)
    self.mean, self.sigma, self.lam = np.asarray(mean, float), float(sigma), popsize
    self.mu = popsize // 2
    w = np.log(self.mu + 0.5) - np.log(np.arange(1, self.mu + 1))
    self.w = w / w.sum()
    self.mueff = 1.0 / np.sum(self.w ** 2)
    self.cc = (4 + self.mueff / n) / (n + 4 + 2 * self.mueff / n)
    self.cs = (self.mueff + 2) / (n + self.mueff + 5)
    self.c1 = 2 / ((n + 1.3) ** 2 + self.mueff)
    self.cmu = min(1 - self.c1, 2 * (self.mueff - 2 + 1 / self.mueff) / ((n + 2) ** 2 + self.mueff))
    self.damps = 1 + 2 * max(0, np.sqrt((self.mueff - 1) / (n + 1)) - 1) + self.cs
    self.chi_n = np.sqrt(n) * (1 - 1 / (4 * n) + 1 / (21 * n ** 2))
    self.pc, self.ps, self.C = np.zeros(n), np.zeros(n), np.eye(n)
    self.rng = np.random.default_rng(seed)
    self.generation = 0

  def ask(self):
    vals, vecs = np.linalg.eigh(self.C)
    self._B, self._D = vecs, np.sqrt(np.maximum(vals, 1e-20))
    z = self.rng.standard_normal((self.lam, len(self.mean)))
    self._y = z * self._D @ self._B.T
    return self.mean + self.sigma * self._y

  def tell(self, fitness):
    n = len(self.mean)
    order = np.argsort(-np.asarray(fitness))[:self.mu]
    y = self._y[order]
    y_w = self.w @ y
    self.mean = self.mean + self.sigma * y_w
    c_inv_sqrt = self._B @ np.diag(1 / self._D) @ self._B.T
    self.ps = (1 - self.cs) * self.ps + np.sqrt(self.cs * (2 - self.cs) * self.mueff) * c_inv_sqrt @ y_w
    self.generation += 1
    hsig = (np.linalg.norm(self.ps) / np.sqrt(1 - (1 - self.cs) ** (2 * self.generation))
            < (1.4 + 2 / (n + 1)) * self.chi_n)
    self.pc = (1 - self.cc) * self.pc + hsig * np.sqrt(self.cc * (2 - self.cc) * self.mueff) * y_w
    self.C = ((1 - self.c1 - self.cmu) * self.C
              + self.c1 * (np.outer(self.pc, self.pc) + (1 - hsig) * self.cc * (2 - self.cc) * self.C)
              + self.cmu * (y.T * self.w) @ y)
    self.sigma *= np.exp((self.cs / self.damps) * (np.linalg.norm(self.ps) / self.chi_n - 1))


def base_keyframes(metrics, best: int, times, dt: float):
  """Base height above the start ground and forward speed of candidate `best` at `times`: the mean
  over the starts still up at each time (a fallen robot's base says nothing about the jump)."""
  z, vx = (np.asarray(metrics[k][best]) for k in ("z", "vx"))        # (starts, horizon)
  t = (np.arange(z.shape[1]) + 1) * dt
  up = t[None, :] < np.asarray(metrics["fell_at"][best])[:, None]
  count = up.sum(axis=0)
  mean_up = lambda v, fallback: np.where(count > 0, (v * up).sum(axis=0) / np.maximum(count, 1),
                                         fallback)
  height = mean_up(z, KEYS.base_height[-1])
  speed = mean_up(vx, 0.0)
  return np.interp(times, t, height), np.interp(times, t, speed)


def main(argv=None):
  parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  parser.add_argument("--generations", type=int, default=40, help="CMA-ES generations")
  parser.add_argument("--popsize", type=int, default=16, help="candidates per generation")
  parser.add_argument("--starts", type=int, default=8,
                      help="starts per candidate, drawn anew each generation (the target policy's "
                           "start distribution on the full block)")
  parser.add_argument("--sigma", type=float, default=0.2, help="initial step size (s and rad)")
  parser.add_argument("--upright-weight", type=float, default=1.0,
                      help="score weight of the time before a fall (share of the scored horizon)")
  parser.add_argument("--tilt-weight", type=float, default=0.0,
                      help="score weight of the largest |pitch| + |roll| before a fall (rad, capped at 1)")
  parser.add_argument("--tilt-assist", type=float, default=0.0,
                      help="level of the tilt-only assistance (tilt_assist) the rollouts run under: "
                           "0 scores the open-loop jump")
  parser.add_argument("--init", default=None,
                      help="start from the mean of an earlier run's .npz instead of the jump's keyframes")
  parser.add_argument("--seed", type=int, default=0, help="PRNG seed of the starts and the search")
  parser.add_argument("--out", default="runs/jump_design.json",
                      help="where the result is written (JSON; the search state next to it, .npz)")
  args = parser.parse_args(argv)

  env_config = training_config.run_config("target", "jump").env
  env_config.depth = "off"
  env = env_lib.BipedEnv(env_config)
  rollout, horizon = make_rollout(env, args.starts, args.tilt_assist)
  horizon_s = horizon * env.dt
  start = initial_vector()
  if args.init:
    earlier = np.load(args.init)["mean"]
    if earlier.shape != start.shape:
      raise SystemExit(f"--init {args.init}: its mean has shape {earlier.shape}, this search's "
                       f"vector {start.shape}")
    start = earlier
  es = CMAES(start, args.sigma, args.popsize, args.seed)
  rng = jax.random.PRNGKey(args.seed)
  best = dict(score=-np.inf)
  for generation in range(args.generations):
    rng, key = jax.random.split(rng)
    # The current mean rides along as candidate 0, so its score is measured on the same starts.
    vectors = np.concatenate([es.mean[None], es.ask()])
    t0 = time.time()
    metrics = rollout(jnp.asarray(vectors, jnp.float32), key)
    fitness = score(metrics, horizon_s, args.upright_weight, args.tilt_weight)
    es.tell(fitness[1:])
    landed = np.asarray(metrics["landed"]).mean(axis=1)
    top = int(np.argmax(fitness))
    print(f"gen {generation:3d}  mean {fitness[0]:6.3f} (landed {landed[0]:.2f})  "
          f"best {fitness[top]:6.3f} (landed {landed[top]:.2f})  sigma {es.sigma:.3f}  "
          f"{time.time() - t0:5.1f} s", flush=True)
    if fitness[top] > best["score"]:
      best = dict(score=float(fitness[top]), vector=vectors[top], generation=generation)
    np.savez(args.out.replace(".json", ".npz"), mean=es.mean, best=best["vector"])
  # Re-measure the final mean and the best candidate on 4x as many fresh starts.
  final_rollout, _ = make_rollout(env, 4 * args.starts, args.tilt_assist)
  rng, key = jax.random.split(rng)
  candidates = np.stack([es.mean, best["vector"]])
  metrics = final_rollout(jnp.asarray(candidates, jnp.float32), key)
  fitness = score(metrics, horizon_s, args.upright_weight, args.tilt_weight)
  pick = int(np.argmax(fitness))
  times, hip, knee, ankle = (np.asarray(a) for a in keyframes(candidates[pick]))
  height, speed = base_keyframes(metrics, pick, times, env.dt)
  result = dict(
      score=float(fitness[pick]), landed=float(np.asarray(metrics["landed"][pick]).mean()),
      standing=float(np.asarray(metrics["standing"][pick]).mean()),
      reach=float(np.asarray(metrics["reach"][pick]).mean()), starts=4 * args.starts,
      picked="mean" if pick == 0 else f"best of generation {best['generation']}",
      keyframes=dict(times=times.round(3).tolist(), hip=hip.round(3).tolist(),
                     knee=knee.round(3).tolist(), ankle=ankle.round(3).tolist(),
                     base_height=height.round(3).tolist(), base_speed=speed.round(3).tolist()),
      args=vars(args))
  with open(args.out, "w") as f:
    json.dump(result, f, indent=1)
  print(json.dumps(result))


if __name__ == "__main__":
  main()
