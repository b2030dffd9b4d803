"""What the paper's start distance means for a near start: the reset at the same sampled distance
before the jump block, measured from the base and from the feet (env `start_x_from`), as pictures.

  MUJOCO_GL=osmesa python scripts/start_distance.py --before 0.1 --out docs/start_distance.png

The paper starts the robot "0.0-2.2 m before the terrain artifact". Measured from the base, the
toes of a start within ~0.24 m are over the block and the reset stands the robot on its front edge;
measured from the feet, it stands on the floor with its toes that far from the block's face. Each
row shows one reading: the reset and the first `--seconds` of zero actions (the PD residual's
reference, the walk gait), so a start on the edge is seen to fall off it. Prints each start's base
height above the floor and where it is (m before the block).
"""
from __future__ import annotations

import argparse
import os
import pathlib

os.environ.setdefault("MUJOCO_GL", "osmesa")


def parse_args(argv=None):
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--before", type=float, default=0.1,
                 help="the sampled start distance (m before the block), in the paper's [0, 2.2]")
  p.add_argument("--seconds", type=float, default=0.5, help="how long to show after the reset (s)")
  p.add_argument("--frames", type=int, default=4, help="frames per row, evenly spaced in time")
  p.add_argument("--out", type=pathlib.Path, default=pathlib.Path("docs/start_distance.png"),
                 help="the PNG to write")
  return p.parse_args(argv)


def main(argv=None):
  args = parse_args(argv)
  from mjx_setup.sim import terrain as terrain_lib
  lo, hi = terrain_lib.START_X_RANGE
  if not lo <= args.before <= hi:
    raise ValueError(f"--before must be in the paper's [{lo}, {hi}] m, got {args.before}")
  if args.seconds <= 0 or args.frames < 1:
    raise ValueError(f"need --seconds > 0 and --frames >= 1, got {args.seconds}, {args.frames}")
  import jax
  import jax.numpy as jnp
  import numpy as np
  from PIL import Image, ImageDraw
  from mjx_setup.sim import env as env_lib
  from mjx_setup.sim import env_config as env_config_lib
  from mjx_setup.sim import render
  from mjx_setup.sim import robot

  rows = []
  for reading in env_config_lib.START_X_FROM:
    env = env_lib.make(terrain="jump", difficulty=1.0, depth="off", start_x=(args.before, args.before),
                       start_y=0.0, start_yaw=0.0, start_x_from=reading)
    state = jax.jit(env.reset)(jax.random.PRNGKey(0))
    step, zero = jax.jit(env.step), jnp.zeros(env.action_size)
    qposes = [np.asarray(state.pipeline_state.data.qpos)]
    for _ in range(int(round(args.seconds / env.dt))):
      state = step(state, zero)
      qposes.append(np.asarray(state.pipeline_state.data.qpos))
    sim = state.pipeline_state
    start = qposes[0]
    print(f"{reading}: base {float(sim.terrain.artifact_start[0]) - start[0]:.3f} m before the block, "
          f"{start[2] - robot.STAND_HEIGHT:+.3f} m above standing on the floor")
    path = args.out.with_name(f".{args.out.stem}_{reading}.png")
    times = render.episode_strip(env.grid, sim.terrain.heights, np.stack(qposes), path,
                                 count=args.frames, dt=env.dt)
    tile = Image.open(path).convert("RGB")
    path.unlink()
    ImageDraw.Draw(tile).text((8, tile.height - 18), f"start distance measured from the {reading}: "
                              f"{args.before:g} m", fill=(0, 0, 0))
    rows.append(tile)
    print(f"  frames at {', '.join(f'{t:.2f}' for t in times)} s")
  picture = Image.new("RGB", (max(r.width for r in rows), sum(r.height for r in rows)), "white")
  for i, row in enumerate(rows):
    picture.paste(row, (0, sum(r.height for r in rows[:i])))
  args.out.parent.mkdir(parents=True, exist_ok=True)
  picture.save(args.out)
  print(f"wrote {args.out}")
  return 0


if __name__ == "__main__":
  import sys
  from mjx_setup import cli
  sys.exit(cli.run(main))
