"""The depth camera against native MuJoCo C ray casts (mujoco.mj_multiRay) on the same heightfield."""
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from mjx_setup.sim import depth as D
from mjx_setup.sim import robot
from mjx_setup.sim import terrain as T

G = T.SINGLE_GRID
CAM = D.DEFAULT_CAMERA


@pytest.fixture(scope="module")
def distances_fn():
  return jax.jit(lambda heights, base, yaw: D.image_distances(heights, G, base, yaw, CAM))


def test_ray_directions_follow_the_paper():
  dirs = D.ray_directions(CAM)
  assert dirs.shape == (48, 48, 3)
  elevation = np.rad2deg(np.arcsin(dirs[..., 2]))
  centre = D.ray_directions(D.CameraSpec(resolution=1))[0, 0]
  assert np.rad2deg(np.arcsin(-centre[2])) == pytest.approx(60.0)       # pitched 60 deg down
  assert elevation[0, 23:25].max() == pytest.approx(-30.0, abs=1.0)     # top edge ~30 deg down
  assert elevation[-1].min() < -88.0                                   # bottom edge ~straight down
  # 60 deg horizontal field of view: the edge pixel centres of a middle row span ~59 deg.
  across = np.rad2deg(np.arccos(np.dot(dirs[24, 0], dirs[24, -1])))
  assert 57.0 < across < 60.0


def test_matches_mj_ray_on_random_terrains_and_poses(distances_fn):
  model = robot.load_model(G)
  data = mujoco.MjData(model)
  rng = np.random.default_rng(0)
  total = within = 0
  worst = {}
  for trial in range(12):
    kind = trial % len(T.TERRAIN_NAMES)
    ter = T.make_single(jax.random.PRNGKey(100 + trial), kind, rng.uniform(0.3, 1.0))
    heights = np.asarray(ter.heights)
    robot.set_heights(model, heights, G)
    mujoco.mj_forward(model, data)
    for _ in range(2):
      bx, by = rng.uniform(0.8, 6.0), rng.uniform(-0.6, 0.6)
      yaw = rng.uniform(-0.3, 0.3)
      ground = max(0.0, float(T.height_at(jnp.asarray(heights), G, bx, by)))
      base = np.array([bx, by, ground + rng.uniform(0.85, 1.1)], np.float32)
      ref = D.reference_distances(model, data, base, yaw, CAM)
      got = np.asarray(distances_fn(jnp.asarray(heights), jnp.asarray(base), jnp.float32(yaw)))
      err = np.abs(np.clip(ref, CAM.near, CAM.far) - np.clip(got, CAM.near, CAM.far))
      total += err.size
      within += int((err < 0.01).sum())
      worst[T.TERRAIN_NAMES[kind]] = max(worst.get(T.TERRAIN_NAMES[kind], 0), int((err >= 0.01).sum()))
      assert (ref < CAM.far).mean() > 0.3   # the pose sees terrain, not only "far"
  fraction = within / total
  print(f"depth within 1 cm of mj_ray: {fraction:.4%}; worst pixels per frame by terrain {worst}")
  assert fraction >= 0.995


def test_pixels_map_near_far_to_unit_interval():
  px = np.asarray(D.to_pixels(jnp.array([0.0, 0.25, 1.125, 2.0, 5.0])))
  assert np.allclose(px, [0.0, 0.0, 0.5, 1.0, 1.0])


def test_flat_ground_depth_is_analytic():
  heights = jnp.zeros((G.nrow, G.ncol))
  img = np.asarray(D.depth_image(heights, G, jnp.array([2.0, 0.0, 1.0]), jnp.float32(0.0)))
  assert img.shape == (48, 48, 1)
  dirs = D.ray_directions(CAM)
  oz = 1.0 + CAM.offset[2]
  expected = D.to_pixels(jnp.asarray(oz / -dirs[..., 2]))
  assert np.allclose(img[..., 0], np.asarray(expected), atol=1e-4)
