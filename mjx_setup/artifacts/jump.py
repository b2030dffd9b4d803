"""The jump: one block 0.5 d m high and 0.3 m long across the course (the paper's dimensions).

Its target follows an expert jump (`MOTION`) and hands back to the walk once tau_theta holds and
that motion has run its course (phase 1, 1.6 s after the switch): at the first tau_theta the robot
is still landing and the walk policy fell from there in 92% of runs (docs/history.md, "Jump
target").
"""
import jax.numpy as jnp

from mjx_setup.artifacts.base import Artifact, Keyframes, box

HEIGHT, LENGTH = 0.5, 0.3


def dimensions(d):
  return dict(height=HEIGHT * d, length=LENGTH)


def profile(key, d, x, y, grid):
  del key, grid
  return HEIGHT * d * box(x, 0.0, LENGTH)[None, :] * jnp.ones((y.shape[0], 1)), jnp.asarray(LENGTH)


# A hand-designed two-footed jump: stand -> crouch (load the legs) -> push-off (extend) -> tuck
# (feet up under the body, over the block) -> reach (legs out for touchdown) -> absorb -> stand.
# A ballistic flight of ~0.35 s at ~1.8 m/s forward carries the tucked feet (~0.65 m above the
# ground at the apex) over the block from a standing start 0.5-0.7 m before it (TARGET's start_x).
# A CMA-ES search of these keyframes found no jump that lands open-loop (scripts/keyframe_search.py,
# docs/history.md "Jump target"), so they stay hand-set.
MOTION = Keyframes(
    times=(0.0, 0.3, 0.45, 0.6, 0.8, 1.0, 1.25, 1.6),
    hip=(0.0, -0.6, 0.1, -1.4, -1.4, -0.5, -0.4, 0.0),
    knee=(0.15, 1.2, 0.05, 2.1, 2.1, 0.7, 0.8, 0.15),
    ankle=(0.0,) * 8,
    base_height=(0.98, 0.78, 1.02, 1.3, 1.3, 1.05, 0.85, 0.98),
    base_speed=(0.0, 0.5, 1.8, 1.8, 1.8, 1.5, 0.5, 0.0))

# The target's "original" reward (sim/rewards.py expert_motion): expert-jump tracking, progress and
# landing. The setup rewards evaluate it on any state.
REWARD = ("expert_motion", dict(
    pose=0.5,            # follow the expert jump's joint angles: exp(-pose_scale * sum sq. error)
    pose_scale=2.0,
    base_height=0.6,     # exp(-((z - z_ref) / height_tol)^2): crouch, take off, fly as the expert
    height_tol=0.3,      #   m; the flight's height is what carries the feet over the block. 0.15
                         #   until 2026-12-15 (32M steps): the policy flew ~0.27 m under the
                         #   expert's 1.3 m, where that term was flat (4% of its weight) and
                         #   only the assistance's height force paid for a higher jump
    velocity=0.4,        # exp(-((vx - v_ref) / velocity_tol)^2): the expert's run-up and flight speed
    velocity_tol=0.5,    #   m/s
    forward=0.3,         # world-x progress speed (m/s), capped at max_speed: get over the block
    max_speed=2.0,       #   m/s
    upright=0.5,         # exp(-(pitch^2 + roll^2) / upright_tol^2): land on the feet, not the face
    upright_tol=0.3,     #   rad
    alive=0.2,           # per step not fallen
    landed=1.0,          # per step tau_theta holds (past the block, both feet down): the goal;
                         #   the episode succeeds after env.settle_steps of it
    effort=0.02,         # mean squared normalised torque
    lateral=0.1,         # |sideways speed| (m/s): jump straight
))

# The target's run config: from a standing start 0.5-0.7 m before the block, follow the expert
# jump over it and land; success is tau_theta held for 0.5 s.
TARGET = dict(
    env=dict(
        start_x=(0.5, 0.7),
        success="tau_theta",
        # Guided curriculum: stage 1 raises the block from 0.1 m under full assistance, stage 2
        # fades it, stage 3 pushes. A jump needs a stronger base assistance than walking: at the
        # walk's height/speed gains (2000 N/m, 150 N s/m) the assisted expert hit the block's face
        # in a MuJoCo C probe, at these it clears the 0.5 m block and lands standing. Tilt stays
        # below gravity's toppling stiffness (see the walk config).
        assist=dict(level=1.0, joint_kp=0.0, joint_kd=0.0, tilt_kp=250.0, height_kp=8000.0,
                    height_kd=800.0, speed_kp=600.0,
                    # Stage 2's level settles where success_step x success rate = failure_step x
                    # failure rate: at the default 0.1 / 0.05 (1/3 success) this run held at
                    # assistance ~0.38 for 2M steps; 0.025 settles at 1/5 success; the run then
                    # faded on (0.37 -> 0.17 over 4.9M steps).
                    failure_step=0.025),
        curriculum=dict(difficulty=0.2, difficulty_step=0.1, push_step=0.1)),
    ppo=dict(
        num_timesteps=80_000_000,   # the jump run neared 90% unassisted at ~64M (docs/history.md)
        episode_length=180,         # 3 s: the 1.6 s jump, 0.5 s settled and some slack
        num_eval_envs=64,
        num_evals=60))              # an eval is 64 x 180 steps: cheap; checkpoints follow evals


ARTIFACT = Artifact(
    name="jump", code=1, profile=profile, dimensions=dimensions, max_length=LENGTH,
    description="a 0.5 m block, 0.3 m long",
    hands_back=True, handback_phase=1.0,
    paper={"single": {"no_setup": (1.5, 51.3), "setup": (82.2, 96.1)},
           "sequence_failures": {"all": (782, 36)}},
    motion=MOTION, reward=REWARD, target=TARGET)
