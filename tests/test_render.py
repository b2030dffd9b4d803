"""Pictures: the offscreen renderer draws the robot on a terrain, and the depth image is saved."""
import os
import subprocess
import sys

import numpy as np
from PIL import Image

from mjx_setup.sim import render
from mjx_setup.sim import robot
from mjx_setup.sim import terrain as terrain_lib


def test_render_writes_robot_terrain_and_depth_pngs(tmp_path):
  kinds = render.render("sequence", tmp_path, seed=3)
  assert sorted(kinds.split("-")) == sorted(["jump", "gaps", "hurdles", "stairs", "stones"])
  for name in ("overview", "robot", "depth"):
    image = np.asarray(Image.open(tmp_path / f"sequence_{name}.png").convert("L"), np.float32)
    assert image.std() > 10.0, name   # not a blank frame
  closeup = np.asarray(Image.open(tmp_path / "sequence_robot.png"))
  assert closeup.shape == (480, 640, 3)


def test_episode_strip_puts_evenly_timed_frames_side_by_side(tmp_path):
  grid = terrain_lib.grid_for("jump")
  model = robot.load_model(grid)
  heights = np.zeros((grid.nrow, grid.ncol), np.float32)
  qpos = np.tile(model.qpos0, (31, 1))
  qpos[:, 0] = np.linspace(-0.5, 0.5, 31)         # the robot moves along x across the frames
  qpos[:, 2] = robot.STAND_HEIGHT
  times = render.episode_strip(grid, heights, qpos, tmp_path / "strip.png", count=4,
                               size=(120, 160), dt=0.1)
  assert times == [0.0, 1.0, 2.0, 3.0]
  strip = np.asarray(Image.open(tmp_path / "strip.png").convert("L"), np.float32)
  assert strip.shape == (120, 4 * 160)
  tiles = [strip[:, i * 160:(i + 1) * 160] for i in range(4)]
  assert all(t.std() > 10.0 for t in tiles)            # none blank
  assert not np.array_equal(tiles[0], tiles[-1])      # the robot moved between them


def test_course_strip_shows_the_start_each_reached_artifact_and_the_end(tmp_path):
  grid = terrain_lib.grid_for("sequence")
  model = robot.load_model(grid)
  heights = np.zeros((grid.nrow, grid.ncol), np.float32)
  qpos = np.tile(model.qpos0, (101, 1))
  qpos[:, 0] = np.linspace(0.0, 10.0, 101)        # 0.1 m a step
  qpos[:, 2] = robot.STAND_HEIGHT
  course = [("gaps", 2.0, 3.0), ("stairs", 6.0, 8.0), ("stones", 12.0, 14.0)]   # stones not reached
  labels = render.course_strip(grid, heights, qpos, course, tmp_path / "course.png",
                               size=(120, 160), dt=0.5)
  assert labels == ["start, t = 0.0 s", "gaps, t = 12.5 s", "stairs, t = 35.0 s", "end, t = 50.0 s"]
  strip = np.asarray(Image.open(tmp_path / "course.png").convert("L"), np.float32)
  assert strip.shape == (120, 4 * 160)
  assert all(strip[:, i * 160:(i + 1) * 160].std() > 10.0 for i in range(4))   # none blank


def test_the_package_picks_offscreen_gl_before_mujoco_is_imported():
  """mjx_setup imports mujoco at its own import, so it, not a CLI, must choose the GL backend:
  with MUJOCO_GL unset, MuJoCo's renderer is OSMesa's (not GLFW's, which fails headless)."""
  env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
  done = subprocess.run([sys.executable, "-c", "import mjx_setup; from mujoco import gl_context; "
                         "print(gl_context.GLContext.__module__)"], env=env, capture_output=True,
                        text=True, check=True)
  assert done.stdout.strip().endswith("osmesa")
