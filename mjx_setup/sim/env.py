"""The MJX biped env with Brax's `Env` interface: per-env terrain, depth camera, 51-d robot state.

Observation: {"state": (51,), "pixels/depth": (48, 48, 1)}. Physics runs at 120 Hz; the policy acts
every `substeps` physics steps; the depth image is refreshed every 6 physics steps (20 Hz) and held
in between.

Everything an episode needs is in `state.pipeline_state` (a `SimState`: MJX data, the env's own
terrain with its difficulty, contact history, swing flags, start x), so Brax's AutoResetWrapper
restores all of it, and a curriculum changes terrain or difficulty inside jit with `reset_to`.

Actions become motor torques every physics step (actuation.py): directly (the paper's torques) or
through a PD loop around the expert motion (reference.py), as `config.actuation.mode` says.

The expert motion (reference.py: the walking gait, or keyframes.py: an artifact's own) drives the
reference joint angles and base trajectory of the rewards, the PD residual and the assistance. A
system env (policies/system.py) also carries its targets' motions (`config.target_references`, by
artifact name: keyframes, or the gait reshaped); `state.info["motion"]` says which one acts (0: the
walk's `config.reference`, k: the k-th target motion, `motion_names`).

Guided curriculum (training/curriculum.py): assistive PD forces toward the expert motion scaled by
a per-env level in `state.info["assist"]`, and random pushes on the base from
`state.info["push_force"]`, both 0 when absent (an unwrapped or evaluation env); the terrain
difficulty is per env already. Which policy acts (`state.info["role"]`, roles.py) matters only to
the heading hold, which steers the walk alone unless its roles are "gait"; a system's target
trained under a hold keeps it while it acts (`state.info["target_hold"]`, policies/system.py).

An episode succeeds (`config.success`) by reaching the goal ("goal": the walk policy and the whole
switching system), or, for a target policy, by tau_theta: the artifact traversed and both feet on
the ground, held for `settle_steps` control steps in all without falling ("tau_theta"). Success
ends an evaluation episode; a training episode goes on to its time limit (`end_on_success`).

Depth refresh under vmap: a per-env `lax.cond` becomes a select that renders every step. `vmapped`
(which training's and evaluation's batches use) therefore renders once per batch, on a clock shared
by all envs, with a real `cond` (`BatchedDepthWrapper`); an unwrapped env renders inline. PPO
training's batch hands out the image's 4x4 block means (12x12), the networks' own first step.

The config (defaults and checks) is env_config.py.
"""
from __future__ import annotations

from typing import Optional

import jax
import jax.numpy as jnp
import ml_collections
import mujoco
import numpy as np
from brax.envs.base import Env, State, Wrapper
from brax.envs.wrappers import training as brax_training
from flax import struct
from mujoco import mjx

from mjx_setup.sim import actuation as actuation_lib
from mjx_setup.sim import assist as assist_lib
from mjx_setup.sim import depth as depth_lib
from mjx_setup.sim import env_config as env_config_lib
from mjx_setup.sim import oracle as oracle_lib
from mjx_setup.sim import reference as reference_lib
from mjx_setup.sim import rewards as rewards_lib
from mjx_setup.sim import robot
from mjx_setup.sim import robot_state
from mjx_setup.sim import roles
from mjx_setup.sim import start_states as start_states_lib
from mjx_setup.sim import terrain as terrain_lib
from mjx_setup.sim.env_config import DEPTH_EVERY, PHYSICS_DT

# Points of the standing footprint (x forward, y left of the base, m): the reset stands the robot
# on the highest terrain under them; x reaches from the heels to past the toe spheres.
FOOTPRINT = tuple(np.meshgrid(np.array([-0.1, 0.0, 0.18], np.float32),
                              np.array([-0.15, 0.0, 0.15], np.float32)))


@struct.dataclass
class SimState:
  data: mjx.Data
  terrain: terrain_lib.Terrain
  contacts: jax.Array       # (8,) sole-sphere contacts now
  swing: jax.Array          # (2,) one-hot swing foot (right, left)
  start_x: jax.Array        # ()
  physics_steps: jax.Array  # () int, since the episode started
  phase: jax.Array          # () expert-motion phase in [0, 1] (reference.py)
  settled: jax.Array        # () int, control steps tau_theta has held this episode
  succeeded: jax.Array      # () bool, the episode has succeeded (it may go on: end_on_success)


class BipedEnv(Env):
  """Biped on per-env heightfield terrain; see the module docstring."""

  def __init__(self, config: Optional[ml_collections.ConfigDict] = None):
    self.config = config = config if config is not None else env_config_lib.default_config()
    env_config_lib.check(config)
    # field_width (m), set by the sequence evaluation only: the paper gives no field width.
    self.grid = terrain_lib.grid_for(config.terrain, config.get("field_width", 0.0))
    self.mj_model = robot.load_model(self.grid)
    self.mj_model.opt.timestep = PHYSICS_DT
    self.idx = robot.indices(self.mj_model)
    self.mjx_model = mjx.put_model(self.mj_model)
    self.camera = depth_lib.CameraSpec(samples=config.camera.samples,
                                       bisections=config.camera.bisections)
    self._reward_fn = rewards_lib.get(config.reward.name)[0]
    self._sequence = config.terrain == terrain_lib.SEQUENCE
    self._kind = None if self._sequence else terrain_lib.terrain_code(config.terrain)
    self._sequence_codes = tuple(terrain_lib.terrain_code(n) for n in
                                 config.get("sequence_artifacts", ())) or terrain_lib.ARTIFACT_TYPES
    self._gear = jnp.asarray(self.mj_model.actuator_gear[:, 0], jnp.float32)
    # (motion module, its params) by motion index: the walk's, then the targets' (motion_names).
    self.motions = [(reference_lib.motion(config.reference), config.reference)] + [
        (reference_lib.motion(config.target_references[n]), config.target_references[n])
        for n in motion_names(config)[1:]]
    self._target_reward_fn = (rewards_lib.get(config.target_reward.name)[0]
                              if config.get("target_reward") else None)
    self._success = config.get("success", "goal")
    self._gait_action = bool(config.get("gait_amplitude_action", False))
    self._stance = reference_lib.stance(config.reference) if self._gait_action else None
    self._gait_scales_residual = config.get("gait_action_scales", "swing") == "swing_and_residual"
    hold = actuation_lib.heading_hold_of(config)
    self._heading_hold = hold if actuation_lib.heading_hold_on(hold) else None
    # By motion index: whether it is the walking gait (the hold's sim.swing is the gait's legs).
    self._gait_motions = jnp.asarray([module is reference_lib for module, _ in self.motions])
    data = mujoco.MjData(self.mj_model)
    self._data0 = mjx.put_data(self.mj_model, data)
    self._start_states = (start_states_lib.load(config.start_states, self.mj_model.nq, self.mj_model.nv)
                          if config.get("start_states_share", 0.0) > 0.0 else None)

  # -- Brax Env interface ----------------------------------------------------------------------
  @property
  def observation_size(self):
    n = self.camera.resolution
    return {"state": (robot_state.STATE_SIZE,), "pixels/depth": (n, n, 1)}

  @property
  def action_size(self) -> int:
    return self.mj_model.nu + int(self._gait_action)

  @property
  def backend(self) -> str:
    return "mjx"

  @property
  def slots(self) -> int:
    """Artifacts on each episode's terrain."""
    return len(self._sequence_codes) if self._sequence else 1

  @property
  def dt(self) -> float:
    return PHYSICS_DT * self.config.substeps

  def reset(self, rng: jax.Array) -> State:
    k_terrain, k_start = jax.random.split(rng)
    if self._sequence:
      terrain = terrain_lib.make_sequence(k_terrain, self.config.difficulty, self.grid,
                                          self._sequence_codes)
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
    # The noise's keys are folded in, so the start positions of a given key stay as they were.
    kjoint, kvel = jax.random.split(jax.random.fold_in(rng, 1))
    before = jax.random.uniform(kx, (), minval=cfg.start_x[0], maxval=cfg.start_x[1])
    if cfg.get("start_x_focus_share", 0.0) > 0.0:   # (else the paper's starts stay bit for bit)
      k_use, k_focus = jax.random.split(jax.random.fold_in(rng, 3))
      focused = jax.random.uniform(k_focus, (), minval=cfg.start_x_focus[0],
                                   maxval=cfg.start_x_focus[1])
      before = jnp.where(jax.random.uniform(k_use) < cfg.start_x_focus_share, focused, before)
    y = jax.random.uniform(ky, (), minval=-cfg.start_y, maxval=cfg.start_y)
    yaw = jax.random.uniform(kyaw, (), minval=-cfg.start_yaw, maxval=cfg.start_yaw)
    cy, sy = jnp.cos(yaw), jnp.sin(yaw)
    fx, fy = FOOTPRINT
    ahead = cy * fx - sy * fy          # the footprint's points, x from the base, at this yaw
    if cfg.get("start_x_from", "base") == "feet":
      before = before + ahead.max() + self.grid.cell
    x = terrain.artifact_start[0] - before
    # Stand on the highest point under the feet, just touching.
    ground = terrain_lib.height_at(terrain.heights, self.grid, x + ahead, y + sy * fx + cy * fy).max()
    qpos = self._data0.qpos.at[0:3].set(jnp.stack([x, y, ground + robot.STAND_HEIGHT + 0.002]))
    qpos = qpos.at[3:7].set(jnp.stack([jnp.cos(yaw / 2), 0.0, 0.0, jnp.sin(yaw / 2)]))
    qvel = jnp.zeros_like(self._data0.qvel)
    phase, swing = jnp.zeros(()), jnp.asarray(start_states_lib.STANDING_SWING)
    if self._start_states is not None:
      qpos, qvel, phase, swing = self._maybe_snapshot(jax.random.fold_in(rng, 2), terrain,
                                                      (qpos, qvel, phase, swing))
      x = qpos[0]
    joint_noise, velocity_noise = cfg.get("start_joint_noise", 0.0), cfg.get("start_velocity_noise", 0.0)
    qpos = qpos.at[7:].add(jax.random.uniform(kjoint, qpos[7:].shape, minval=-joint_noise,
                                              maxval=joint_noise))
    qvel = qvel + jax.random.uniform(kvel, qvel.shape, minval=-velocity_noise, maxval=velocity_noise)
    data = self._data0.replace(qpos=qpos, qvel=qvel)
    data = mjx.forward(self._model_for(terrain), data)
    contacts = self.foot_contacts(data)
    sim = SimState(data=data, terrain=terrain, contacts=contacts,
                   swing=swing, start_x=x, physics_steps=jnp.zeros((), jnp.int32),
                   phase=phase, settled=jnp.zeros((), jnp.int32),
                   succeeded=jnp.zeros((), bool))
    vec = self.state_vector(sim, contacts)
    obs = {"state": vec, "pixels/depth": self._depth_or_blank(sim)}
    _, terms = self._reward(sim, vec, vec, jnp.zeros(self.mj_model.nu), x, jnp.array(False),
                            jnp.array(False))
    metrics = {"progress": jnp.zeros(()), "success": jnp.zeros(()), "fell": jnp.zeros(()),
               "tau_theta": jnp.zeros(()), "assist_per_step": jnp.zeros(()),
               "difficulty_per_step": terrain.difficulty * jnp.ones(()), "push_per_step": jnp.zeros(()),
               **{f"reward/{k}": jnp.zeros(()) for k in terms}}
    if self._target_reward_fn is not None:
      metrics["target_reward"] = jnp.zeros(())
    return State(pipeline_state=sim, obs=obs, reward=jnp.zeros(()), done=jnp.zeros(()),
                 metrics=metrics, info={})

  def _maybe_snapshot(self, rng, terrain, start):
    """With probability start_states_share, a stored snapshot (uniform) placed before `terrain`'s
    artifact instead of `start` (qpos, qvel, gait clock, swing flags); the start noise is added to
    either."""
    k_use, k_pick = jax.random.split(rng)
    snapshots = self._start_states
    i = jax.random.randint(k_pick, (), 0, snapshots.qpos.shape[0])
    use = jax.random.uniform(k_use) < self.config.start_states_share
    stored = (start_states_lib.placed(snapshots.qpos[i], terrain, self.grid), snapshots.qvel[i],
              snapshots.phase[i], snapshots.swing[i])
    return tuple(jnp.where(use, a, b) for a, b in zip(stored, start))

  def step(self, state: State, action: jax.Array) -> State:
    if tuple(action.shape) != (self.action_size,):
      raise ValueError(f"action has shape {tuple(action.shape)}, expected ({self.action_size},)")
    sim: SimState = state.pipeline_state
    # A non-finite action (a broken policy) ends the run as a fall, a counted failure; the physics
    # steps with a zero action instead, so the state and the run's distance stay finite.
    broken = ~jnp.all(jnp.isfinite(action))
    action = jnp.where(broken, 0.0, action)
    # Guided curriculum: no assistance and no push unless a GuidedCurriculumWrapper set them.
    level = state.info.get("assist", jnp.zeros(()))
    push = state.info.get("push_force", jnp.zeros(3))
    role = state.info.get("role", roles.DEFAULT)
    # Which expert motion drives (a system env's info says so per env; else the env's own).
    motion = state.info.get("motion", jnp.zeros((), jnp.int32))
    ref_joints, ref_height, ref_speed, above_terrain = self._expert(sim.phase, motion)
    if self._gait_action:
      action, ref_joints = actuation_lib.gait_scaled(action, ref_joints, self._stance, motion == 0,
                                                     self._gait_scales_residual)
    # A system env's acting target may keep the heading hold it was trained under (its gains in
    # info["target_hold"], zeros for the other roles and for a target trained without one).
    own_hold = state.info.get("target_hold")
    if self._heading_hold is not None or own_hold is not None:
      hold = self._heading_hold or actuation_lib.default_heading_hold()
      if hold.get("roles", "walk") == "gait":
        steering = self._gait_motions[motion]
      else:
        steering = role == roles.DEFAULT
        if hold.get("from_handback", True):   # (no "returned" key: no hand-back yet)
          steering = steering & state.info.get("returned", jnp.zeros((), bool))
      ref_joints = actuation_lib.steered(ref_joints, robot_state.yaw_of(sim.data.qpos[3:7]),
                                         sim.swing, sim.data.qpos[1], hold, steering, own_hold)
    # The gait's base height is above the terrain under the robot; the jump's above the start ground.
    ground_z = jnp.where(above_terrain,
                         sim.data.qpos[2] - state.obs["state"][robot_state.SLICES["height"]], 0.0)
    data = self.simulate(sim, action, ref_joints, ref_height, ref_speed, ground_z, level, push,
                         self.config.assist)
    ctrl = data.ctrl   # the last physics step's torques (the effort penalty's input)
    contacts = self.foot_contacts(data)
    swing = robot_state.update_swing(sim.swing, contacts, sim.contacts)
    phase = self._advance(sim.phase, jnp.any(swing != sim.swing), swing, motion)
    new = sim.replace(data=data, contacts=contacts, swing=swing, phase=phase,
                      physics_steps=sim.physics_steps + self.config.substeps)
    vec = self.state_vector(new, sim.contacts)
    fell = self.fell(vec) | broken
    tau_theta = self.tau_theta(new) & ~fell
    # Counted, not required in a row: a sole sphere's contact flickers on landing (and under PPO's
    # exploration noise), which would reset a run of consecutive steps over and over.
    new = new.replace(settled=sim.settled + tau_theta.astype(jnp.int32))
    x, prev_x = data.qpos[0], sim.data.qpos[0]
    if self._success == "goal":
      reached = (x >= sim.terrain.goal_x) & ~fell
    else:
      reached = new.settled >= self.config.settle_steps
    success = reached & ~sim.succeeded     # the step it first succeeds (a metric summed per episode)
    new = new.replace(succeeded=sim.succeeded | reached)
    reward, terms = self._reward(new, vec, state.obs["state"], ctrl, prev_x, fell, tau_theta,
                                 motion)
    depth = state.obs["pixels/depth"]
    if self.config.depth == "inline":
      depth = jax.lax.cond(new.physics_steps % DEPTH_EVERY == 0,
                           lambda: self.render_depth(new), lambda: depth)
    obs = {"state": vec, "pixels/depth": depth}
    # Update, not replace: wrappers (Brax's EvalWrapper) add their own metric keys.
    metrics = {**state.metrics, "progress": x - prev_x, "success": success.astype(jnp.float32),
               "fell": fell.astype(jnp.float32), "tau_theta": tau_theta.astype(jnp.float32),
               "assist_per_step": level * jnp.ones(()),
               "difficulty_per_step": sim.terrain.difficulty * jnp.ones(()),
               "push_per_step": state.info.get("push_level", jnp.zeros(())) * jnp.ones(()),
               **{f"reward/{k}": v for k, v in terms.items()}}
    if self._target_reward_fn is not None:
      metrics["target_reward"] = self._target_reward(new, vec, state.obs["state"], ctrl, prev_x,
                                                     fell, tau_theta, motion)
    # Training does not end an episode at success: with positive rewards per step, an episode that
    # ends there earns less than one that dawdles (the walk slowed down, the jump avoided settling).
    end = reached if self.config.get("end_on_success", True) else jnp.zeros((), bool)
    done = (fell | end).astype(jnp.float32)
    return state.replace(pipeline_state=new, obs=obs, reward=reward, done=done, metrics=metrics)

  # -- pieces ----------------------------------------------------------------------------------
  def _acting(self, motion):
    """[(motion module, its params, whether it drives now)] for the acting motion index `motion`."""
    if len(self.motions) == 1:
      return [(*self.motions[0], True)]
    return [(module, params, motion == k) for k, (module, params) in enumerate(self.motions)]

  def _expert(self, phase, motion_index):
    """(joint angles, base height, forward speed, height is above terrain) of the acting motion."""
    out = None
    for motion, params, on in self._acting(motion_index):
      joints = motion.joint_targets(phase, params)
      height, speed = motion.base_targets(phase, params)
      now = (joints, height, speed, jnp.asarray(motion.HEIGHT_ABOVE_TERRAIN))
      out = now if out is None else jax.tree.map(lambda a, b: jnp.where(on, a, b), now, out)
    return out

  def _advance(self, phase, swing_flipped, swing, motion_index):
    out = None
    for motion, params, on in self._acting(motion_index):
      now = motion.advance(phase, self.dt, params, swing_flipped, swing)
      out = now if out is None else jnp.where(on, now, out)
    return out

  def simulate(self, sim: SimState, action, ref_joints, ref_height, ref_speed, ground_z, level,
               push, assist) -> mjx.Data:
    """The physics of one control period: `substeps` MJX steps from `sim` under the motors'
    command for `action` around `ref_joints` (actuation.py), the guided assistance at `level` with
    gains `assist` toward the base height `ref_height` above `ground_z` and the forward speed
    `ref_speed` (assist.py), and `push` (N, world frame) on the base. Returns the new data, with its
    applied forces cleared. Both the command and the assistance are feedback at the physics rate."""
    model = self._model_for(sim.terrain)

    def physics(data, _):
      q, qdot = data.qpos[self.idx.qpos_joints], data.qvel[self.idx.qvel_joints]
      ctrl = actuation_lib.motor_command(action, ref_joints, q, qdot, self.config.actuation)
      qfrc = level * assist_lib.forces(
          data.qpos, data.qvel, data.qpos[2] - ground_z, ref_joints, ref_speed, ref_height,
          self._gear, self.idx, assist)
      qfrc = qfrc.at[0:3].add(push)
      return mjx.step(model, data.replace(ctrl=ctrl, qfrc_applied=qfrc)), None

    data, _ = jax.lax.scan(physics, sim.data, None, length=self.config.substeps)
    return data.replace(qfrc_applied=jnp.zeros_like(data.qfrc_applied))

  def _model_for(self, terrain: terrain_lib.Terrain):
    return self.mjx_model.replace(hfield_data=terrain.hfield)

  def foot_contacts(self, data: mjx.Data):
    """(8,) contact flags of the sole spheres (robot_state.contact_flags)."""
    c = data._impl.contact
    return robot_state.contact_flags(c.geom, c.dist, jnp.asarray(self.idx.contact_geoms))

  def state_vector(self, sim: SimState, prev_contacts):
    """The 51-d robot state (robot_state.build) of `sim`, with the previous step's contacts."""
    return robot_state.build(sim.data.qpos, sim.data.qvel, sim.contacts, prev_contacts, sim.swing,
                             sim.terrain.heights, self.grid, self.idx)

  def fell(self, vec):
    """The fall test on a 51-d state: base too low above the terrain while a foot is on it, or
    tilted too far.

    The height test needs a foot down: in the air above the 0.5 m block, a jump's base is less than
    min_height above the block's top (feet tucked, base ~1 m up) without anything having fallen."""
    s = robot_state.SLICES
    on_ground = jnp.any(vec[s["contacts"]] > 0)
    return ((on_ground & (vec[s["height"]] < self.config.min_height))
            | (jnp.abs(vec[s["pitch"]]) > self.config.max_tilt)
            | (jnp.abs(vec[s["roll"]]) > self.config.max_tilt))

  def tau_theta(self, sim: SimState) -> jax.Array:
    """The target policy's termination: every sole sphere past the end of the next artifact the
    robot was on (the oracle's last passed one, else the first) and both feet in contact."""
    feet_x = sim.data.geom_xpos[jnp.asarray(self.idx.contact_geoms), 0]
    return oracle_lib.traversed(sim.terrain, feet_x) & robot_state.both_feet_down(sim.contacts)

  def _reward_inputs(self, sim: SimState, vec, prev_vec, action, prev_x, fell, tau_theta,
                     ref_joints, ref_height, ref_speed) -> rewards_lib.RewardInputs:
    return rewards_lib.RewardInputs(
        state=vec, prev_state=prev_vec, action=action, base_x=sim.data.qpos[0], prev_base_x=prev_x,
        dt=self.dt, fell=fell, ref_joints=ref_joints, base_z=sim.data.qpos[2],
        ref_height=ref_height, ref_speed=ref_speed, tau_theta=tau_theta)

  def _reward(self, sim: SimState, vec, prev_vec, action, prev_x, fell, tau_theta, motion=0):
    ref_joints, ref_height, ref_speed, _ = self._expert(sim.phase, motion)
    inputs = self._reward_inputs(sim, vec, prev_vec, action, prev_x, fell, tau_theta,
                                 ref_joints, ref_height, ref_speed)
    return self._reward_fn(inputs, self.config.reward.params)

  def _target_reward(self, sim: SimState, vec, prev_vec, action, prev_x, fell, tau_theta, motion):
    """A single-artifact system env's step scored by its target policy's own reward: the target's
    motion (index 1) at its own clock while it acts, else at its start; a reshaped gait shares the
    walk's clock (the reward r_t that setup-policy rewards build on)."""
    module, tref = self.motions[1]
    phase = jnp.where((motion == 1) | ~own_clock(tref), sim.phase, 0.0)
    height, speed = module.base_targets(phase, tref)
    inputs = self._reward_inputs(sim, vec, prev_vec, action, prev_x, fell, tau_theta,
                                 module.joint_targets(phase, tref), height, speed)
    return self._target_reward_fn(inputs, self.config.target_reward.params)[0]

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

  Wraps a VmapWrapper'd BipedEnv built with config.depth == "external" (or "off": a blank image).
  The clock is shared by all envs (it is not reset with an episode), so one scalar decides for the
  batch. With `pool` > 1 the observation is the image's pool x pool block means (48x48 -> 12x12
  for 4), the first step of the networks (networks.average_pool): a rollout then stores 16x fewer
  depth values per sample for PPO's update passes to shuffle and read.
  """

  def __init__(self, env: Wrapper, pool: int = 1):
    super().__init__(env)
    mode = env.unwrapped.config.depth
    if mode not in ("external", "off"):
      raise ValueError(f"BatchedDepthWrapper renders depth for config.depth 'external' or 'off', "
                       f"got {mode!r}")
    self._pool = pool

  def _pooled(self, image):
    return depth_lib.block_means(image, self._pool) if self._pool > 1 else image

  def reset(self, rng):
    state = self.env.reset(rng)
    state.info["depth_clock"] = jnp.zeros(rng.shape[:-1], jnp.int32)
    return state.replace(obs={**state.obs, "pixels/depth": self._pooled(state.obs["pixels/depth"])})

  def step(self, state, action):
    state = self.env.step(state, action)   # holds the last image ("external") or the blank ("off")
    if self.env.unwrapped.config.depth == "off":
      return state
    clock = state.info["depth_clock"] + self.env.unwrapped.config.substeps
    render = jax.vmap(lambda sim: self._pooled(self.env.unwrapped.render_depth(sim)))
    depth = jax.lax.cond(clock.reshape(-1)[0] % DEPTH_EVERY == 0,
                         lambda: render(state.pipeline_state), lambda: state.obs["pixels/depth"])
    state.info["depth_clock"] = clock
    return state.replace(obs={**state.obs, "pixels/depth": depth})


def vmapped(env: BipedEnv, depth_pool: int = 1) -> Wrapper:
  """`env` over a batch (Brax's VmapWrapper), its depth rendered once per batch when the config
  says "external" (BatchedDepthWrapper), as `depth_pool` x `depth_pool` block means if > 1."""
  wrapped = brax_training.VmapWrapper(env)
  if env.config.depth == "external" or depth_pool > 1:
    return BatchedDepthWrapper(wrapped, depth_pool)
  return wrapped


def motion_names(config: ml_collections.ConfigDict) -> tuple:
  """The expert motions of an env by index (state.info["motion"]): "walk" (config.reference), then
  the artifacts of config.target_references in name order."""
  return ("walk", *sorted(config.get("target_references", None) or {}))


def own_clock(reference: ml_collections.ConfigDict) -> bool:
  """Whether a motion runs its own clock, started anew when it takes over (an artifact's keyframes),
  rather than the gait's, which a reshaped gait shares with the walk."""
  return reference.get("motion", "walk") != "walk"


def make(config: Optional[ml_collections.ConfigDict] = None, **overrides) -> BipedEnv:
  """A BipedEnv from the default config with `overrides` (e.g. terrain="gaps", difficulty=0.5)."""
  cfg = env_config_lib.default_config() if config is None else config.copy_and_resolve_references()
  unknown = sorted(set(overrides) - set(cfg.keys()))
  if unknown:
    raise ValueError(f"unknown env config key(s) {unknown}; known: {sorted(cfg.keys())}")
  cfg.update(overrides)
  return BipedEnv(cfg)
