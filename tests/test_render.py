"""Pictures: the offscreen renderer draws the robot on a terrain, and the depth image is saved."""
import numpy as np
from PIL import Image

from mjx_setup import render


def test_render_writes_robot_terrain_and_depth_pngs(tmp_path):
  kinds = render.render("sequence", tmp_path, seed=3)
  assert sorted(kinds.split("-")) == sorted(["jump", "gaps", "hurdles", "stairs", "stones"])
  for name in ("overview", "robot", "depth"):
    image = np.asarray(Image.open(tmp_path / f"sequence_{name}.png").convert("L"), np.float32)
    assert image.std() > 10.0, name   # not a blank frame
  robot = np.asarray(Image.open(tmp_path / "sequence_robot.png"))
  assert robot.shape == (480, 640, 3)
