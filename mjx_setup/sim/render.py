"""Pictures: the robot on a terrain (MuJoCo's offscreen renderer) and its depth image, as PNG.

  MUJOCO_GL=osmesa python -m mjx_setup.sim.render --terrain sequence --out docs

needs an OpenGL backend: OSMesa (Debian: libosmesa6) or EGL. The depth image is the env's own
ray-cast (mjx_setup.depth), rendered with matplotlib.
"""
from __future__ import annotations

import argparse
import pathlib

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from mjx_setup.sim import depth as depth_lib
from mjx_setup.sim import robot
from mjx_setup.sim import terrain as terrain_lib


def scene_image(model, data, lookat, distance, azimuth=90.0, elevation=-20.0, size=(480, 640)):
  """An RGB image (H, W, 3) of the current state from a free camera."""
  camera = mujoco.MjvCamera()
  camera.lookat[:] = lookat
  camera.distance, camera.azimuth, camera.elevation = distance, azimuth, elevation
  with mujoco.Renderer(model, height=size[0], width=size[1]) as renderer:
    renderer.update_scene(data, camera)
    return renderer.render()


def save_depth_png(depth, path, title):
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  fig, ax = plt.subplots(figsize=(4, 3.6), dpi=120)
  im = ax.imshow(np.asarray(depth)[..., 0], cmap="gray", vmin=0.0, vmax=1.0, interpolation="nearest")
  ax.set_title(title, fontsize=9)
  ax.set_xticks([])
  ax.set_yticks([])
  fig.colorbar(im, ax=ax, fraction=0.046, label="0 = 0.25 m ... 1 = 2 m")
  fig.tight_layout()
  fig.savefig(path)
  plt.close(fig)


def save_png(image, path):
  from PIL import Image
  Image.fromarray(np.asarray(image)).save(path)


def _frames(grid: terrain_lib.GridSpec, heights, qposes, lookat, camera, size):
  """RGB frames of the robot at each qpos on `heights`; `lookat(qpos)` aims the camera."""
  model = robot.load_model(grid)
  robot.set_heights(model, np.asarray(heights), grid)
  data = mujoco.MjData(model)
  cam = mujoco.MjvCamera()
  cam.distance, cam.azimuth, cam.elevation = camera
  with mujoco.Renderer(model, height=size[0], width=size[1]) as renderer:
    for qpos in qposes:
      data.qpos[:] = qpos
      mujoco.mj_forward(model, data)
      cam.lookat[:] = lookat(qpos)
      renderer.update_scene(data, cam)
      yield renderer.render()


def episode_gif(grid: terrain_lib.GridSpec, heights, trajectory, path, every: int = 3,
                size=(320, 480), dt: float = 1.0 / 60.0):
  """An animated GIF of one episode (`trajectory`: qpos per policy step), camera following the base."""
  from PIL import Image
  frames = [Image.fromarray(f) for f in _frames(
      grid, heights, np.asarray(trajectory)[::every],
      lambda q: [q[0] + 0.3, q[1], q[2] - 0.4], (3.5, 60.0, -15.0), size)]
  frames[0].save(path, save_all=True, append_images=frames[1:], duration=int(1000 * every * dt), loop=0)
  return len(frames)


def episode_strip(grid: terrain_lib.GridSpec, heights, trajectory, path, count: int = 8,
                  size=(320, 400), dt: float = 1.0 / 60.0):
  """A picture sequence of one episode in one PNG: `count` frames evenly spaced in time, side by
  side, from one fixed camera, front-left of the path (so the robot moves across the frames and the
  terrain stays put), each labelled with its time. Returns the frame times (s)."""
  trajectory = np.asarray(trajectory)
  steps = np.unique(np.linspace(0, len(trajectory) - 1, count).round().astype(int))
  x_mid = 0.5 * (trajectory[:, 0].min() + trajectory[:, 0].max())
  span = trajectory[:, 0].max() - trajectory[:, 0].min()
  frames = _frames(grid, heights, trajectory[steps], lambda q: [x_mid, 0.0, 0.6],
                   (max(3.0, 1.6 * span + 2.0), 70.0, -12.0), size)
  _save_strip(frames, [f"t = {step * dt:.2f} s" for step in steps], size, path)
  return [float(step * dt) for step in steps]


def course_strip(grid: terrain_lib.GridSpec, heights, trajectory, artifacts, path,
                 size=(320, 400), dt: float = 1.0 / 60.0):
  """A picture sequence of one run over a course in one PNG: the start, the robot over the middle of
  each artifact it reached (`artifacts`: (name, start x, end x) in course order) and its last step,
  the camera following the base from the front left (one fixed camera would show a 35 m course too
  small). Returns the frames' labels."""
  trajectory = np.asarray(trajectory)
  steps, labels = [0], ["start"]
  for name, start, end in artifacts:
    over = np.flatnonzero(trajectory[:, 0] >= 0.5 * (start + end))
    if over.size:
      steps.append(int(over[0]))
      labels.append(name)
  steps.append(len(trajectory) - 1)
  labels.append("end")
  labels = [f"{label}, t = {step * dt:.1f} s" for step, label in zip(steps, labels)]
  frames = _frames(grid, heights, trajectory[steps], lambda q: [q[0], q[1], q[2] - 0.45],
                   (3.2, 60.0, -15.0), size)   # aimed at the legs, on the stairs' top step too
  _save_strip(frames, labels, size, path)
  return labels


def _save_strip(frames, labels, size, path):
  """The frames side by side in one PNG, each labelled at its top left."""
  from PIL import Image, ImageDraw
  frames = list(frames)
  strip = Image.new("RGB", (size[1] * len(frames), size[0]))
  for i, (label, frame) in enumerate(zip(labels, frames)):
    tile = Image.fromarray(frame)
    ImageDraw.Draw(tile).text((8, 6), label, fill=(0, 0, 0))
    strip.paste(tile, (i * size[1], 0))
  strip.save(path)


def render(terrain: str, out: pathlib.Path, seed: int = 0, difficulty: float = 1.0,
           before: float = 0.6, artifact: int = 0):
  """Writes <terrain>_overview.png, <terrain>_robot.png and <terrain>_depth.png under `out`."""
  grid = terrain_lib.grid_for(terrain)
  ter = jax.device_get(terrain_lib.make(jax.random.PRNGKey(seed), terrain, difficulty, grid))
  if not 0 <= artifact < len(ter.artifact_type):
    raise ValueError(f"artifact index {artifact} out of range 0..{len(ter.artifact_type) - 1}")
  model = robot.load_model(grid)
  robot.set_heights(model, np.asarray(ter.heights), grid)
  data = mujoco.MjData(model)
  x = float(ter.artifact_start[artifact]) - before
  ground = float(terrain_lib.height_at(jnp.asarray(ter.heights), grid, x, 0.0))
  data.qpos[0:3] = [x, 0.0, ground + robot.STAND_HEIGHT]
  knees = [robot.JOINTS.index(f"{s}_knee") for s in robot.SIDES]
  hips = [robot.JOINTS.index(f"{s}_hip_y") for s in robot.SIDES]
  ankles = [robot.JOINTS.index(f"{s}_ankle_y") for s in robot.SIDES]
  qj = robot.indices(model).qpos_joints
  data.qpos[qj[hips]] = [-0.4, 0.2]     # mid-stride
  data.qpos[qj[knees]] = [0.6, 0.3]
  data.qpos[qj[ankles]] = [-0.2, -0.3]
  mujoco.mj_forward(model, data)
  out.mkdir(parents=True, exist_ok=True)
  names = terrain_lib.TERRAIN_NAMES
  kinds = "-".join(names[int(k)] for k in ter.artifact_type)

  middle = 0.5 * (float(ter.artifact_start[0]) + float(ter.artifact_end[-1]))
  span = float(ter.artifact_end[-1]) - float(ter.artifact_start[0]) + 4.0
  overview = scene_image(model, data, [middle, 0.0, 0.3], 0.62 * span + 2.0, azimuth=70,
                         elevation=-25, size=(400, 1280))
  save_png(overview, out / f"{terrain}_overview.png")
  closeup = scene_image(model, data, [x + 0.8, 0.0, ground + 0.6], 3.2, azimuth=60, elevation=-15)
  save_png(closeup, out / f"{terrain}_robot.png")
  depth = depth_lib.depth_image(jnp.asarray(ter.heights), grid, jnp.asarray(data.qpos[0:3]),
                                jnp.float32(0.0))
  save_depth_png(depth, out / f"{terrain}_depth.png",
                 f"depth, {before:.1f} m before the {names[int(ter.artifact_type[artifact])]}")
  return kinds


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--terrain", default="sequence",
                 help=f"terrain to show: one of {terrain_lib.TERRAIN_NAMES + (terrain_lib.SEQUENCE,)}")
  p.add_argument("--difficulty", type=float, default=1.0, help="terrain difficulty in [0, 1]")
  p.add_argument("--seed", type=int, default=0, help="PRNG seed of the terrain (order, jitter)")
  p.add_argument("--before", type=float, default=0.6,
                 help="robot placed this far (m) before the artifact it looks at")
  p.add_argument("--artifact", type=int, default=0, help="index of that artifact in a sequence")
  p.add_argument("--out", type=pathlib.Path, default=pathlib.Path("docs"), help="output folder")
  args = p.parse_args(argv)
  kinds = render(args.terrain, args.out, args.seed, args.difficulty, args.before, args.artifact)
  print(f"wrote {args.out}/{args.terrain}_{{overview,robot,depth}}.png ({kinds})")


if __name__ == "__main__":
  main()
