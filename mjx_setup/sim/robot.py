"""The biped model: MJCF loading with the terrain grid's shape, and the indices the env reads."""
from __future__ import annotations

import dataclasses
import functools
import pathlib

import mujoco
import numpy as np

from mjx_setup import paths
from mjx_setup.sim import terrain as terrain_lib

BIPED_XML = paths.ASSETS / "biped.xml"

LEG_JOINTS = ("hip_x", "hip_y", "hip_z", "knee", "ankle_x", "ankle_y")
SIDES = ("right", "left")
JOINTS = tuple(f"{side}_{j}" for side in SIDES for j in LEG_JOINTS)
FOOT_CONTACTS = ("toe_r", "toe_l", "heel_r", "heel_l")
CONTACT_GEOMS = tuple(f"{side}_{c}" for side in SIDES for c in FOOT_CONTACTS)
FOOT_SPHERE_RADIUS = 0.02
# Height of the torso frame above the ground when standing straight (sole spheres touching z = 0).
STAND_HEIGHT = 1.0 + FOOT_SPHERE_RADIUS


@dataclasses.dataclass(frozen=True)
class Indices:
  """Static indices into the compiled model's arrays."""
  qpos_joints: np.ndarray      # (12,) qpos addresses of the leg joints
  qvel_joints: np.ndarray      # (12,) dof addresses
  contact_geoms: np.ndarray    # (8,) geom ids, right foot then left
  terrain_geom: int
  camera_site: int
  torso_body: int


def load_model(grid: terrain_lib.GridSpec = terrain_lib.SINGLE_GRID,
               xml_path: str | pathlib.Path = BIPED_XML) -> mujoco.MjModel:
  """The biped MJCF with its heightfield resized to `grid` (flat ground, z = 0)."""
  xml_path = pathlib.Path(xml_path)
  if not xml_path.is_file():
    raise FileNotFoundError(f"biped MJCF not found: {xml_path}")
  return _load(grid, str(xml_path)).__copy__()


@functools.lru_cache(maxsize=8)
def _load(grid: terrain_lib.GridSpec, xml_path: str) -> mujoco.MjModel:
  spec = mujoco.MjSpec.from_file(xml_path)
  hfield = spec.hfield("terrain")
  hfield.nrow, hfield.ncol = grid.nrow, grid.ncol
  # size: x and y half-extents, elevation range, base thickness below the lowest point.
  hfield.size = [grid.length / 2, grid.width / 2, grid.z_high - grid.z_low, 0.1]
  hfield.userdata = [0.0] * (grid.nrow * grid.ncol)
  geom = spec.geom("terrain")
  geom.pos = [grid.x_min + grid.length / 2, 0.0, grid.z_low]
  model = spec.compile()
  # Flat ground at z = 0. (Set after compiling: MuJoCo rescales user-given data to [0, 1].)
  model.hfield_data[:] = -grid.z_low / (grid.z_high - grid.z_low)
  return model


def indices(model: mujoco.MjModel) -> Indices:
  def jid(name):
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)

  def gid(name):
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)

  return Indices(
      qpos_joints=np.array([model.jnt_qposadr[jid(j)] for j in JOINTS]),
      qvel_joints=np.array([model.jnt_dofadr[jid(j)] for j in JOINTS]),
      contact_geoms=np.array([gid(g) for g in CONTACT_GEOMS]),
      terrain_geom=gid("terrain"),
      camera_site=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "camera"),
      torso_body=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "torso"),
  )


def set_heights(model: mujoco.MjModel, heights: np.ndarray, grid: terrain_lib.GridSpec) -> None:
  """Writes terrain heights (m) into a native model's hfield (for MuJoCo C references/rendering)."""
  heights = np.asarray(heights)
  if heights.shape != (grid.nrow, grid.ncol):
    raise ValueError(f"heights shape {heights.shape} does not match grid {(grid.nrow, grid.ncol)}")
  model.hfield_data[:] = np.asarray(terrain_lib.to_hfield_data(heights, grid))
