"""The env's config: its defaults (`default_config`, the paper's where it gives them), the options
of its string settings, its timing, and `check`, which names the first bad value in one line."""
from __future__ import annotations

import ml_collections

from mjx_setup import artifacts
from mjx_setup.sim import actuation as actuation_lib
from mjx_setup.sim import assist as assist_lib
from mjx_setup.sim import depth as depth_lib
from mjx_setup.sim import reference as reference_lib
from mjx_setup.sim import rewards as rewards_lib
from mjx_setup.sim import terrain as terrain_lib


PHYSICS_DT = 1.0 / 120.0


DEPTH_EVERY = 6   # physics steps per depth frame: 120 Hz / 20 Hz


GAIT_ACTION_SCALES = ("swing", "swing_and_residual")   # config.gait_action_scales


START_X_FROM = ("base", "feet")   # config.start_x_from


def check_gait_action_scales(scales, key: str = "config.gait_action_scales") -> None:
  if scales not in GAIT_ACTION_SCALES:
    raise ValueError(f"unknown {key} {scales!r}; expected one of {GAIT_ACTION_SCALES}")


def check_start_x_from(reading, key: str = "config.start_x_from") -> None:
  if reading not in START_X_FROM:
    raise ValueError(f"{key} must be one of {START_X_FROM}, got {reading!r}")


def default_config() -> ml_collections.ConfigDict:
  return ml_collections.ConfigDict(dict(
      terrain=artifacts.ARTIFACTS[0].name,   # a terrain name (terrain.TERRAIN_NAMES) or "sequence"
      sequence_artifacts=(),     # "sequence": the artifact names, shuffled per episode; (): all five
      difficulty=1.0,            # in [0, 1]; 1 is the paper's terrain (0.5 m block)
      substeps=2,                # physics steps per policy step: 60 Hz control
      start_x=terrain_lib.START_X_RANGE,   # m before the (first) artifact, uniform (paper)
      # What start_x measures (the paper does not say): "base", the base's x before the artifact's
      # start (the port's reading so far), or "feet", the gap from the footprint's foremost point
      # (turned by the start yaw) to the foot of the artifact's front face, one grid cell before
      # its start. Read as "base", the nearest ~0.24 m of starts put the toes over a block, and the
      # reset stands the robot on its edge (docs/training.md, "Start distance").
      start_x_from="base",
      start_y=0.6,               # |y| <= 0.6 m, uniform (paper)
      start_yaw=0.3,             # |yaw| <= 0.3 rad, uniform (paper)
      # Start-state randomisation (0: the nominal stance at rest). A target policy trained from the
      # nominal stance alone fails from the stances another policy stops in (docs/history.md,
      # "Jump target"); these widen the states it starts from.
      start_joint_noise=0.0,     # rad, uniform per leg joint, added to the nominal stance
      start_velocity_noise=0.0,  # uniform per velocity dof (m/s, rad/s)
      # Snapshots of the states another policy hands over from (start_states.py): a share of the
      # starts is drawn from them, placed before the artifact, instead of the stance above.
      start_states="",           # .npz path(s), comma-separated (start_states.save); "" for none
      start_states_share=0.0,    # in [0, 1]: the share of resets that start from a snapshot
      # A share of the starts drawn from a narrower range of start_x instead (e.g. the near starts
      # a setup policy rarely wins, given more of the training episodes); 0: the paper's range only.
      start_x_focus=(0.0, 0.0),  # (near, far) m before the artifact, within start_x
      start_x_focus_share=0.0,   # in [0, 1]: the share of resets drawn from start_x_focus
      min_height=0.6,            # fall: base less than this above the terrain under it (m)
      max_tilt=0.8,              # fall: |pitch| or |roll| above this (rad)
      detection_distance=None,   # m, the oracle's for every artifact; None: each artifact's own
      depth="inline",            # "inline" (per env), "external" (BatchedDepthWrapper) or "off"
      camera=ml_collections.ConfigDict(dict(samples=depth_lib.DEFAULT_CAMERA.samples,
                                            bisections=depth_lib.DEFAULT_CAMERA.bisections)),
      reward=ml_collections.ConfigDict(dict(name="progress", params=rewards_lib.progress_params())),
      reference=reference_lib.default_params(),   # the expert motion (reward and assistance)
      assist=assist_lib.default_params(),          # guided assistance; level 0 = off
      actuation=actuation_lib.default_params(),    # action -> torques: "torque" or "pd_residual"
      # Hip-yaw targets steered toward the course heading while the walk (default) policy acts,
      # by default only after a hand-back (actuation.heading_held; not in the paper, whose walk
      # has no heading input). Gains 0: off.
      heading_hold=actuation_lib.default_heading_hold(),
      success="goal",            # "goal" (reach terrain.goal_x) or "tau_theta" (a target policy)
      settle_steps=30,           # "tau_theta" success: control steps it must hold in all (0.5 s)
      end_on_success=True,       # success ends the episode (evaluation); training runs set False
      # One more action, after the motors' (a setup policy's, setup_ppo.py): a in [-1, 1] scales
      # the walk gait's swing by g = 1 + min(a, 0) while the default or setup policy acts (g = 0:
      # the stance pose; a >= 0: the gait unchanged). The PD residual (+-0.3 rad) alone cannot
      # cancel the gait's 0.7 rad knee swing, so without it a policy that starts from the walk
      # policy can only step in place, never stand still.
      gait_amplitude_action=False,
      # What g scales: "swing" (the gait's swing only) or "swing_and_residual" (the policy's
      # residual too, so g blends the walk policy's motion with a PD hold of the stance: a walk-
      # initialised policy's residual keeps it walking on a stance reference, docs/history.md,
      # "Setup policy").
      gait_action_scales="swing",
  ))


def check(config) -> None:
  """Raises a one-line ValueError naming the first bad value of an env config."""
  if config.terrain != terrain_lib.SEQUENCE:
    terrain_lib.terrain_code(config.terrain)
  names = tuple(config.get("sequence_artifacts", ()))
  for name in names:
    if name not in terrain_lib.TERRAIN_NAMES[1:]:
      raise ValueError(f"unknown artifact {name!r} in config.sequence_artifacts; expected some of "
                       f"{', '.join(terrain_lib.TERRAIN_NAMES[1:])}")
  if len(set(names)) != len(names):
    raise ValueError(f"config.sequence_artifacts names an artifact twice: {names}")
  terrain_lib.check_difficulty(config.difficulty)
  if config.depth not in ("inline", "external", "off"):
    raise ValueError(f"config.depth must be 'inline', 'external' or 'off', got {config.depth!r}")
  if DEPTH_EVERY % config.substeps:
    raise ValueError(f"substeps={config.substeps} must divide {DEPTH_EVERY} (20 Hz depth at 120 Hz)")
  rewards_lib.get(config.reward.name)
  actuation_lib.check(config.actuation)
  actuation_lib.check_heading_hold(actuation_lib.heading_hold_of(config), config.actuation)
  reference_lib.motion(config.reference)
  check_gait_action_scales(config.get("gait_action_scales", "swing"))
  if config.get("gait_amplitude_action", False) and config.reference.get("motion", "walk") != "walk":
    raise ValueError(f"config.gait_amplitude_action scales the walk gait; the expert motion is "
                     f"{config.reference.motion!r}")
  if config.get("success", "goal") not in ("goal", "tau_theta"):
    raise ValueError(f"config.success must be 'goal' or 'tau_theta', got {config.success!r}")
  for key in ("start_joint_noise", "start_velocity_noise"):
    if not config.get(key, 0.0) >= 0.0:
      raise ValueError(f"config.{key} must be >= 0, got {config.get(key)}")
  for key in ("start_x_focus_share", "start_states_share"):
    if not 0.0 <= config.get(key, 0.0) <= 1.0:
      raise ValueError(f"config.{key} must be in [0, 1], got {config.get(key)}")
  check_start_x_from(config.get("start_x_from", "base"))
  focus = config.get("start_x_focus", (0.0, 0.0))
  if config.get("start_x_focus_share", 0.0) > 0.0 and not (
      len(focus) == 2 and config.start_x[0] <= focus[0] <= focus[1] <= config.start_x[1]):
    raise ValueError(f"config.start_x_focus must be (near, far) within start_x "
                     f"{tuple(config.start_x)}, got {tuple(focus)}")
  share = config.get("start_states_share", 0.0)
  if share > 0.0 and not config.get("start_states"):
    raise ValueError(f"config.start_states_share={share} needs config.start_states (a .npz path)")
