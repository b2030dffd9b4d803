"""Simulation throughput, measured side by side in one run (a benchmark, not a test).

For a batch of envs on jump terrains (each env its own terrain), starting from a standing pose with
small random torques:
  * MJX physics steps/s of the project's model (jit(vmap(scan(mjx.step)))),
  * the same MJCF stepped by native MuJoCo C (`mujoco.rollout`, 1 and 2 threads),
  * the cost of one batched depth frame over the cost of the 6 physics steps it covers (20 Hz
    depth, 120 Hz physics).
The last stdout line is a JSON object with the measured figures.

  python bench/throughput.py [--envs 256] [--repeats 5] [--iterations 3 --ls-iterations 5]
"""
from __future__ import annotations

import argparse
import json
import os
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx
from mujoco import rollout

from mjx_setup import artifacts
from mjx_setup.sim import depth as depth_lib
from mjx_setup.sim import robot
from mjx_setup.sim import terrain as terrain_lib

PHYSICS_PER_DEPTH = 6   # 120 Hz physics / 20 Hz depth


def parse_args(argv=None):
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--envs", type=int, default=256, help="batch size (envs stepped together)")
  p.add_argument("--steps", type=int, default=120, help="physics steps per timed MJX/C call (1 s)")
  p.add_argument("--repeats", type=int, default=5, help="timed repetitions; the best is reported")
  p.add_argument("--iterations", type=int, default=None, help="override the MJCF solver iterations")
  p.add_argument("--ls-iterations", type=int, default=None, help="override the MJCF line-search iterations")
  p.add_argument("--seed", type=int, default=0, help="PRNG seed for terrains and torques")
  return p.parse_args(argv)


def main(argv=None):
  args = parse_args(argv)
  grid = terrain_lib.SINGLE_GRID
  model = robot.load_model(grid)
  if args.iterations is not None:
    model.opt.iterations = args.iterations
  if args.ls_iterations is not None:
    model.opt.ls_iterations = args.ls_iterations
  n, steps = args.envs, args.steps

  key = jax.random.PRNGKey(args.seed)
  k_terrain, k_ctrl = jax.random.split(key)
  terrains = jax.vmap(lambda k: terrain_lib.make_single(k, artifacts.get("jump").code, 1.0))(
      jax.random.split(k_terrain, n))
  hfield = jax.vmap(lambda h: terrain_lib.to_hfield_data(h, grid))(terrains.heights)
  ctrl = 0.1 * jax.random.normal(k_ctrl, (n, steps, model.nu))

  data = mujoco.MjData(model)
  data.qpos[2] = robot.STAND_HEIGHT
  mujoco.mj_forward(model, data)

  # MJX: every env its own heightfield (batched hfield_data).
  mx = mjx.put_model(model)
  dx = mjx.put_data(model, data)

  def rollout_one(hfield_data, ctrl):
    m = mx.replace(hfield_data=hfield_data)

    def body(d, u):
      return mjx.step(m, d.replace(ctrl=u)), None

    d, _ = jax.lax.scan(body, dx, ctrl)
    return d.qpos

  mjx_fn = jax.jit(jax.vmap(rollout_one))

  # Native MuJoCo C on the same terrains and torques.
  models = []
  for i in range(n):
    m_i = robot.load_model(grid)
    m_i.opt.iterations, m_i.opt.ls_iterations = model.opt.iterations, model.opt.ls_iterations
    m_i.hfield_data[:] = np.asarray(hfield[i])
    models.append(m_i)
  full = mujoco.mjtState.mjSTATE_FULLPHYSICS
  state0 = np.zeros(mujoco.mj_stateSize(model, full))
  mujoco.mj_getState(model, data, state0, full)
  state0 = np.tile(state0, (n, 1))
  ctrl_np = np.asarray(ctrl, np.float64)
  datas = {threads: [mujoco.MjData(model) for _ in range(threads)] for threads in (1, 2)}

  # Depth: one batched frame vs the 6 physics steps it covers.
  base = jnp.stack([jnp.linspace(0.8, 3.2, n), jnp.zeros(n), jnp.full(n, robot.STAND_HEIGHT)], -1)
  yaw = jnp.linspace(-0.3, 0.3, n)
  depth_fn = jax.jit(jax.vmap(lambda h, p, y: depth_lib.depth_image(h, grid, p, y)))

  jobs = {
      "mjx": lambda: jax.block_until_ready(mjx_fn(hfield, ctrl)),
      "c1": lambda: rollout.rollout(models, datas[1], state0, ctrl_np),
      "c2": lambda: rollout.rollout(models, datas[2], state0, ctrl_np),
      "depth": lambda: depth_fn(terrains.heights, base, yaw).block_until_ready(),
  }
  # Interleaved repetitions, best of each: the machine is shared and noisy, and alternating keeps
  # a slow spell from landing on one side only.
  times = {name: [] for name in jobs}
  for name, job in jobs.items():
    job()  # warm-up and compilation
  for _ in range(args.repeats):
    for name, job in jobs.items():
      t0 = time.perf_counter()
      job()
      times[name].append(time.perf_counter() - t0)
  best = {name: min(ts) for name, ts in times.items()}
  mjx_sps = n * steps / best["mjx"]
  c_sps = {1: n * steps / best["c1"], 2: n * steps / best["c2"]}
  depth_time = best["depth"]
  physics_time = PHYSICS_PER_DEPTH * best["mjx"] / steps

  result = {
      "envs": n,
      "solver": {"iterations": int(model.opt.iterations), "ls_iterations": int(model.opt.ls_iterations)},
      "mjx_steps_per_s": round(mjx_sps, 1),
      "c_steps_per_s_1thread": round(c_sps[1], 1),
      "c_steps_per_s_2threads": round(c_sps[2], 1),
      "ratio_mjx_over_c": round(mjx_sps / c_sps[1], 3),
      "ratio_mjx_over_c_2threads": round(mjx_sps / c_sps[2], 3),
      "depth_frame_s": round(depth_time, 4),
      "physics_6_steps_s": round(physics_time, 4),
      "depth_over_physics": round(depth_time / physics_time, 3),
      "cpu_count": os.cpu_count(),
      "jax": jax.__version__,
      "mujoco": mujoco.__version__,
  }
  print(f"MJX {mjx_sps:,.0f} steps/s | C 1 thread {c_sps[1]:,.0f} | C 2 threads {c_sps[2]:,.0f} | "
        f"MJX/C(1) {mjx_sps / c_sps[1]:.2f} | depth frame {depth_time * 1e3:.0f} ms vs 6 steps "
        f"{physics_time * 1e3:.0f} ms ({depth_time / physics_time:.2f}x)")
  print(json.dumps(result))


if __name__ == "__main__":
  main()
