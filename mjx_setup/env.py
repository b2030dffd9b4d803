"""The MJX biped env with Brax's `Env` interface: per-env terrain, depth camera, 51-d robot state.

Observation: {"state": (51,), "pixels/depth": (48, 48, 1)}. Physics runs at 120 Hz; the policy acts
every `substeps` physics steps; the depth image is refreshed every 6 physics steps (20 Hz) and held
in between.

Everything an episode needs is in `state.pipeline_state` (a `SimState`: MJX data, the env's own
terrain with its difficulty, contact history, swing flags, start x), so Brax's AutoResetWrapper
restores all of it, and a curriculum changes terrain or difficulty inside jit with `reset_to`.

Actions become motor torques every physics step (actuation.py): directly (the paper's torques) or
through a PD loop around the expert motion (reference.py), as `config.actuation.mode` says.

Guided assistance (assist.py): PD forces toward the expert motion scaled by a per-env level in
`state.info["assist"]`, 0 when absent (an unwrapped or evaluation env).

Depth refresh under vmap: a per-env `lax.cond` becomes a select that renders every step. `wrap`
(the `wrap_env_fn` for `brax...ppo.train`) therefore renders once per batch, on a clock shared by all
envs, with a real `cond` (`BatchedDepthWrapper`); an unwrapped env renders inline.
"""
from __future__ import annotations

from typing import Optional

import jax
import jax.numpy as jnp
import ml_collections
import mujoco
from brax.envs.base import Env, State, Wrapper
from brax.envs.wrappers import training as brax_training
from flax import struct
from mujoco import mjx

from mjx_setup import actuation as actuation_lib
from mjx_setup import assist as assist_lib
from mjx_setup import depth as depth_lib
from mjx_setup import oracle as oracle_lib
from mjx_setup import reference as reference_lib
from mjx_setup import rewards as rewards_lib
from mjx_setup import robot
from mjx_setup import robot_state
from mjx_setup import terrain as terrain_lib

PHYSICS_DT = 1.0 / 120.0
DEPTH_EVERY = 6   # physics steps per depth frame: 120 Hz / 20 Hz


def default_config() -> ml_collections.ConfigDict:
  return ml_collections.ConfigDict(dict(
      terrain="jump",            # a terrain name (terrain.TERRAIN_NAMES) or "sequence"
      difficulty=1.0,            # in [0, 1]; 1 is the paper's terrain (0.5 m block)
      substeps=2,                # physics steps per policy step: 60 Hz control
      start_x=terrain_lib.START_X_RANGE,   # m before the (first) artifact, uniform (paper)
      start_y=0.6,               # |y| <= 0.6 m, uniform (paper)
      start_yaw=0.3,             # |yaw| <= 0.3 rad, uniform (paper)
      min_height=0.6,            # fall: base less than this above the terrain under it (m)
      max_tilt=0.8,              # fall: |pitch| or |roll| above this (rad)
      detection_distance=oracle_lib.DETECTION_DISTANCE,
      depth="inline",            # "inline" (per env), "external" (BatchedDepthWrapper) or "off"
      camera=ml_collections.ConfigDict(dict(samples=depth_lib.DEFAULT_CAMERA.samples,
                                            bisections=depth_lib.DEFAULT_CAMERA.bisections)),
      reward=ml_collections.ConfigDict(dict(name="progress", params=rewards_lib.progress_params())),
      reference=reference_lib.default_params(),   # the expert motion (reward and assistance)
      assist=assist_lib.default_params(),          # guided assistance; level 0 = off
      actuation=actuation_lib.default_params(),    # action -> torques: "torque" or "pd_residual"
  ))


@struct.dataclass
class SimState:
  data: mjx.Data
  terrain: terrain_lib.Terrain
  contacts: jax.Array       # (8,) sole-sphere contacts now
  swing: jax.Array          # (2,) one-hot swing foot (right, left)
  start_x: jax.Array        # ()
  physics_steps: jax.Array  # () int, since the episode started
  phase: jax.Array          # () expert-motion gait phase in [0, 1) (reference.py)


def _check_config(config):
  if config.terrain != terrain_lib.SEQUENCE:
    terrain_lib.terrain_code(config.terrain)
  terrain_lib.check_difficulty(config.difficulty)
  if config.depth not in ("inline", "external", "off"):
    raise ValueError(f"config.depth must be 'inline', 'external' or 'off', got {config.depth!r}")
  if DEPTH_EVERY % config.substeps:
    raise ValueError(f"substeps={config.substeps} must divide {DEPTH_EVERY} (20 Hz depth at 120 Hz)")
  rewards_lib.get(config.reward.name)
  actuation_lib.check(config.actuation)


class BipedEnv(Env):
  """Biped on per-env heightfield terrain; see the module docstring."""

  def __init__(self, config: Optional[ml_collections.ConfigDict] = None):
    self.config = config = config if config is not None else default_config()
    _check_config(config)
    self.grid = terrain_lib.grid_for(config.terrain)
    self.mj_model = robot.load_model(self.grid)
    self.mj_model.opt.timestep = PHYSICS_DT
    self.idx = robot.indices(self.mj_model)
    self.mjx_model = mjx.put_model(self.mj_model)
    self.camera = depth_lib.CameraSpec(samples=config.camera.samples,
                                       bisections=config.camera.bisections)
    self._reward_fn = rewards_lib.get(config.reward.name)[0]
    self._sequence = config.terrain == terrain_lib.SEQUENCE
    self._kind = None if self._sequence else terrain_lib.terrain_code(config.terrain)
    self._gear = jnp.asarray(self.mj_model.actuator_gear[:, 0], jnp.float32)
    self._ref_speed = reference_lib.speed(config.reference)
    data = mujoco.MjData(self.mj_model)
    self._data0 = mjx.put_data(self.mj_model, data)

  # -- Brax Env interface ----------------------------------------------------------------------
  @property
  def observation_size(self):
    n = self.camera.resolution
    return {"state": (robot_state.STATE_SIZE,), "pixels/depth": (n, n, 1)}

  @property
  def action_size(self) -> int:
    return self.mj_model.nu

  @property
  def backend(self) -> str:
    return "mjx"

  @property
  def dt(self) -> float:
    return PHYSICS_DT * self.config.substeps

  def reset(self, rng: jax.Array) -> State:
    k_terrain, k_start = jax.random.split(rng)
    if self._sequence:
      terrain = terrain_lib.make_sequence(k_terrain, self.config.difficulty, self.grid)
    else:
      terrain = terrain_lib.make_single(k_terrain, self._kind, self.config.difficulty, self.grid)
    return self.reset_to(k_start, terrain)

  def reset_to(self, rng: jax.Array, terrain: terrain_lib.Terrain) -> State:
    """Reset onto a given terrain (jit-compatible: a curriculum passes a freshly made one)."""
    expected = (self.grid.nrow, self.grid.ncol)
    if tuple(terrain.heights.shape) != expected:
      raise ValueError(f"terrain heights have shape {tuple(terrain.heights.shape)}, this env's grid "
                       f"needs {expected} (terrain {self.config.terrain!r})")
    cfg = self.config
    kx, ky, kyaw = jax.random.split(rng, 3)
    x = terrain.artifact_start[0] - jax.random.uniform(kx, (), minval=cfg.start_x[0],
                                                       maxval=cfg.start_x[1])
    y = jax.random.uniform(ky, (), minval=-cfg.start_y, maxval=cfg.start_y)
    yaw = jax.random.uniform(kyaw, (), minval=-cfg.start_yaw, maxval=cfg.start_yaw)
    # Stand on the highest point under the feet, just touching.
    fx, fy = jnp.meshgrid(jnp.array([-0.1, 0.0, 0.18]), jnp.array([-0.15, 0.0, 0.15]))
    cy, sy = jnp.cos(yaw), jnp.sin(yaw)
    ground = terrain_lib.height_at(terrain.heights, self.grid, x + cy * fx - sy * fy,
                                   y + sy * fx + cy * fy).max()
    qpos = self._data0.qpos.at[0:3].set(jnp.stack([x, y, ground + robot.STAND_HEIGHT + 0.002]))
    qpos = qpos.at[3:7].set(jnp.stack([jnp.cos(yaw / 2), 0.0, 0.0, jnp.sin(yaw / 2)]))
    data = self._data0.replace(qpos=qpos, qvel=jnp.zeros_like(self._data0.qvel))
    data = mjx.forward(self._model_for(terrain), data)
    contacts = self._contacts(data)
    sim = SimState(data=data, terrain=terrain, contacts=contacts,
                   swing=jnp.array([1.0, 0.0]), start_x=x, physics_steps=jnp.zeros((), jnp.int32),
                   phase=jnp.zeros(()))
    vec = self._robot_state(sim, contacts)
    obs = {"state": vec, "pixels/depth": self._depth_or_blank(sim)}
    _, terms = self._reward(vec, vec, jnp.zeros(self.action_size), x, x, jnp.array(False), sim.phase)
    metrics = {"progress": jnp.zeros(()), "success": jnp.zeros(()), "fell": jnp.zeros(()),
               "assist_per_step": jnp.zeros(()), **{f"reward/{k}": jnp.zeros(()) for k in terms}}
    return State(pipeline_state=sim, obs=obs, reward=jnp.zeros(()), done=jnp.zeros(()),
                 metrics=metrics, info={})

  def step(self, state: State, action: jax.Array) -> State:
    if tuple(action.shape) != (self.action_size,):
      raise ValueError(f"action has shape {tuple(action.shape)}, expected ({self.action_size},)")
    sim: SimState = state.pipeline_state
    model = self._model_for(sim.terrain)
    # Guided assistance: 0 unless an AssistWrapper set a level.
    level = state.info.get("assist", jnp.zeros(()))
    ref_joints = reference_lib.joint_targets(sim.phase, self.config.reference)
    terrain_z = sim.data.qpos[2] - state.obs["state"][robot_state.SLICES["height"]]

    def physics(data, _):
      # Both the motor command (actuation.py) and the assistance are feedback at the physics rate.
      q, qdot = data.qpos[self.idx.qpos_joints], data.qvel[self.idx.qvel_joints]
      ctrl = actuation_lib.motor_command(action, ref_joints, q, qdot, self.config.actuation)
      qfrc = level * assist_lib.forces(
          data.qpos, data.qvel, data.qpos[2] - terrain_z, ref_joints, self._ref_speed,
          self.config.reference.base_height, self._gear, self.idx, self.config.assist)
      return mjx.step(model, data.replace(ctrl=ctrl, qfrc_applied=qfrc)), None

    data, _ = jax.lax.scan(physics, sim.data, None, length=self.config.substeps)
    ctrl = data.ctrl   # the last physics step's torques (the effort penalty's input)
    data = data.replace(qfrc_applied=jnp.zeros_like(data.qfrc_applied))
    contacts = self._contacts(data)
    swing = robot_state.update_swing(sim.swing, contacts, sim.contacts)
    phase = reference_lib.advance(sim.phase, self.dt, self.config.reference,
                                  jnp.any(swing != sim.swing), swing)
    new = sim.replace(data=data, contacts=contacts, swing=swing, phase=phase,
                      physics_steps=sim.physics_steps + self.config.substeps)
    vec = self._robot_state(new, sim.contacts)
    fell = self.fell(vec)
    x, prev_x = data.qpos[0], sim.data.qpos[0]
    success = (x >= sim.terrain.goal_x) & ~fell
    reward, terms = self._reward(vec, state.obs["state"], ctrl, x, prev_x, fell, phase)
    depth = state.obs["pixels/depth"]
    if self.config.depth == "inline":
      depth = jax.lax.cond(new.physics_steps % DEPTH_EVERY == 0,
                           lambda: self.render_depth(new), lambda: depth)
    obs = {"state": vec, "pixels/depth": depth}
    # Update, not replace: wrappers (Brax's EvalWrapper) add their own metric keys.
    metrics = {**state.metrics, "progress": x - prev_x, "success": success.astype(jnp.float32),
               "fell": fell.astype(jnp.float32), "assist_per_step": level * jnp.ones(()),
               **{f"reward/{k}": v for k, v in terms.items()}}
    done = (fell | success).astype(jnp.float32)
    return state.replace(pipeline_state=new, obs=obs, reward=reward, done=done, metrics=metrics)

  # -- pieces ----------------------------------------------------------------------------------
  def _model_for(self, terrain: terrain_lib.Terrain):
    return self.mjx_model.replace(hfield_data=terrain_lib.to_hfield_data(terrain.heights, self.grid))

  def _contacts(self, data: mjx.Data):
    c = data._impl.contact
    return robot_state.contact_flags(c.geom, c.dist, jnp.asarray(self.idx.contact_geoms))

  def _robot_state(self, sim: SimState, prev_contacts):
    return robot_state.build(sim.data.qpos, sim.data.qvel, sim.contacts, prev_contacts, sim.swing,
                             sim.terrain.heights, self.grid, self.idx)

  def fell(self, vec):
    """The fall test on a 51-d state: base too low above the terrain, or tilted too far."""
    s = robot_state.SLICES
    return ((vec[s["height"]] < self.config.min_height)
            | (jnp.abs(vec[s["pitch"]]) > self.config.max_tilt)
            | (jnp.abs(vec[s["roll"]]) > self.config.max_tilt))

  def _reward(self, vec, prev_vec, action, x, prev_x, fell, phase):
    inputs = rewards_lib.RewardInputs(
        state=vec, prev_state=prev_vec, action=action, base_x=x, prev_base_x=prev_x, dt=self.dt,
        fell=fell, ref_joints=reference_lib.joint_targets(phase, self.config.reference))
    return self._reward_fn(inputs, self.config.reward.params)

  def render_depth(self, sim: SimState) -> jax.Array:
    """This env's (48, 48, 1) depth image now."""
    _, _, yaw = robot_state.quat_to_euler(sim.data.qpos[3:7])
    return depth_lib.depth_image(sim.terrain.heights, self.grid, sim.data.qpos[0:3], yaw, self.camera)

  def _depth_or_blank(self, sim):
    if self.config.depth == "off":
      n = self.camera.resolution
      return jnp.ones((n, n, 1))
    return self.render_depth(sim)

  def oracle(self, sim: SimState) -> oracle_lib.OracleReading:
    return oracle_lib.read(sim.terrain, sim.data.qpos[0], self.config.detection_distance)


class BatchedDepthWrapper(Wrapper):
  """Renders depth for the whole (vmapped) batch every DEPTH_EVERY physics steps, with a real cond.

  Wraps a VmapWrapper'd BipedEnv built with config.depth == "external". The clock is shared by all
  envs (it is not reset with an episode), so one scalar decides for the batch.
  """

  def reset(self, rng):
    state = self.env.reset(rng)
    state.info["depth_clock"] = jnp.zeros(rng.shape[:-1], jnp.int32)
    return state

  def step(self, state, action):
    state = self.env.step(state, action)
    clock = state.info["depth_clock"] + self.env.unwrapped.config.substeps
    render = jax.vmap(self.env.unwrapped.render_depth)
    depth = jax.lax.cond(clock.reshape(-1)[0] % DEPTH_EVERY == 0,
                         lambda: render(state.pipeline_state), lambda: state.obs["pixels/depth"])
    state.info["depth_clock"] = clock
    return state.replace(obs={**state.obs, "pixels/depth": depth})


def wrap(env: BipedEnv, episode_length: int = 1000, action_repeat: int = 1,
         randomization_fn=None):
  """`wrap_env_fn` for brax...ppo.train: vmap, batched 20 Hz depth, episodes, guided assistance
  (when config.assist.level > 0; see assist.py), auto-reset."""
  if randomization_fn is not None:
    raise ValueError("domain randomisation is not supported by mjx_setup.env.wrap")
  wrapped = brax_training.VmapWrapper(env)
  if env.config.depth == "external":
    wrapped = BatchedDepthWrapper(wrapped)
  wrapped = brax_training.EpisodeWrapper(wrapped, episode_length, action_repeat)
  if env.config.assist.level > 0:
    wrapped = assist_lib.AssistWrapper(wrapped)
  return brax_training.AutoResetWrapper(wrapped)


def make(config: Optional[ml_collections.ConfigDict] = None, **overrides) -> BipedEnv:
  """A BipedEnv from the default config with `overrides` (e.g. terrain="gaps", difficulty=0.5)."""
  cfg = default_config() if config is None else config.copy_and_resolve_references()
  unknown = sorted(set(overrides) - set(cfg.keys()))
  if unknown:
    raise ValueError(f"unknown env config key(s) {unknown}; known: {sorted(cfg.keys())}")
  cfg.update(overrides)
  return BipedEnv(cfg)
