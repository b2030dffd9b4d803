"""The setup policy's run config (the paper's defaults where it gives them) and its checks."""
from __future__ import annotations

import ml_collections

from mjx_setup import artifacts
from mjx_setup import paths
from mjx_setup.policies import setup as setup_lib
from mjx_setup.policies import system
from mjx_setup.sim import env_config as env_config_lib
from mjx_setup.training import config as config_lib
from mjx_setup.training import setup_rewards


SETUP_SUCCESS = {a.name: round(a.paper["single"]["setup"][0] / 100.0, 4) for a in artifacts.ARTIFACTS
                 if a.paper and "single" in a.paper}


def run_config(terrain: str) -> ml_collections.ConfigDict:
  """The setup policy's run config on `terrain` (paper defaults where the paper gives them, then
  the overrides of its artifact file's `setup`)."""
  if terrain not in config_lib.TARGET_TERRAINS:
    raise ValueError(f"no target policy for terrain {terrain!r}; target terrains: "
                     f"{config_lib.TARGET_TERRAINS}")
  cfg = ml_collections.ConfigDict(dict(
      kind="setup", terrain=terrain,
      walk_checkpoint=str(paths.shipped_path("walk")),
      # The shipped target (for the jump: fine-tuned from perturbed stances and the setup policy's
      # own states; its first stage succeeded only from about its own start pose).
      target_checkpoint=str(paths.shipped_path("target", terrain)),
      init="walk",                # "walk": the walk policy's params (paper); "random" (--no-init)
      # Switch probability per step at initialisation (the switch logit's bias). The walk policy
      # never switches (deterministic: logit < 0), but PPO must be able to try switching. At 2% a
      # step (the shipped run) the sampled switches come all along the approach, and the robust
      # target succeeds from walking in 41-44% of runs switched 0.85-1.0 m out
      # (scripts/switch_distance.py), so PPO learns where to switch. At 40% the system starts as
      # "No Setup" (a switch within ~2 steps of detection); with the first target, runs at 1% and
      # 5% learned never to switch (docs/history.md, "Setup policy").
      init_switch_prob=0.02,
      # One more action that scales the walk gait's swing (env `gait_amplitude_action`; at
      # initialisation the gait is unchanged). Off, the setup policy can only step in place.
      gait_control=False,
      # What it scales (env `gait_action_scales`): "swing", or "swing_and_residual", which blends
      # the walk policy's motion (g = 1) with a PD hold of the stance (g = 0).
      gait_scales="swing",
      # Training only: a share of the training episodes starts from stored snapshots (env
      # `start_states`), e.g. the setup policy's own stances moved to where the target succeeds
      # from them (start_states.relocated), so it meets those states without first finding them.
      # Evaluation always starts from the paper's distribution.
      start_states="",            # .npz path(s), comma-separated; "" for none
      start_states_share=0.0,     # in [0, 1]
      # Training only: a share of the starts drawn from (near, far) m before the artifact instead
      # of the paper's 0-2.2 m (env `start_x_focus`), e.g. the near starts (within 0.35 m) that
      # the shipped run at 30.00M won in 1 of 43 evaluation runs, where No Setup won 2 (a 0.3
      # share at 0-0.4 m for 7M env steps did not change that: docs/history.md, "Setup policy").
      start_x_focus=(0.0, 0.0),
      start_x_focus_share=0.0,    # in [0, 1]
      # (stance, swing[, lateral]) gains of the walk's heading hold once the target has handed
      # back (env `heading_hold`, actuation.heading_held; not in the paper, whose walk has no
      # heading input); (0, 0): off, the walk policy as it is.
      heading_hold=(0.0, 0.0),
      # What the start distance measures, training and the evaluations in it (env
      # `start_x_from`): "base" (the shipped run to 30.00M env steps) or "feet" (no start with the
      # toes over the block; the shipped run's last stage, from 30.00M).
      start_x_from="base",
      reward=setup_rewards.default_params(),
      ppo=ml_collections.ConfigDict(dict(
          num_timesteps=16_000_000,   # env steps (all roles); the shipped run went on to 30.00M
          num_envs=128,
          unroll_length=40,
          num_minibatches=4,
          num_updates_per_batch=4,
          learning_rate=1e-4,         # the shipped run: 3e-5 from 15.33M, 2e-5 from 22.70M
          entropy_cost=1e-3,
          gae_lambda=0.95,            # Baselines default (gamma is the target's discount)
          clipping_epsilon=0.2,
          max_grad_norm=0.5,         # (the networks are the walk policy's: its checkpoint says)
          # 1000 control steps, 16.7 s: walk up to 0.7 m to detection, set up, jump (1.6 s), land and
          # walk 3 m to the goal (~190 steps from the target's own start: runs/probes).
          episode_length=1000,
          # The goal does not end a training episode (walk walks on to the time limit or the
          # field's end, 8.7 m past the block): ended there, a switch that reached it would earn
          # less AWTV than one after which the target dithers and falls (docs/history.md, "Setup policy").
          end_on_goal=False,
          eval_every=50,              # iterations between system evaluations (the mean, but
                                      # for eval_sampled_roles)
          num_eval_envs=64,
          eval_horizon=1200,          # the system's goal is past the block: as eval.py
          # Roles that sample in evaluations, e.g. ("walk", "setup"); "switch": the setup policy's
          # switch bit alone (system.SWITCH). The learned switch is a per-step hazard below 1/2,
          # which under the mean never fires, so the evaluations sample the setup policy.
          eval_sampled_roles=("setup",),
          seed=0,
      )),
      checkpoint_minutes=5.0,
      # Wall-clock seconds the run may take, resumes included (training/setup_ppo.py); 0: no limit
      # (a walking target's setup: 7,200, artifacts/base.py WALKING_SETUP).
      wall_clock_budget_s=0.0,
      # The paper's Setup Policy success on this artifact where it gives one (the jump: 82.2%).
      success_criterion=SETUP_SUCCESS.get(terrain, 0.8),
  ))
  config_lib.merge_config(cfg, artifacts.get(terrain).setup or {})
  return cfg


def check_config(cfg) -> None:
  setup_rewards.check(cfg.reward)
  if cfg.init not in ("walk", "random"):
    raise ValueError(f"init must be 'walk' or 'random', got {cfg.init!r}")
  setup_lib.check_switch_prob(cfg.init_switch_prob, "init_switch_prob")
  env_config_lib.check_gait_action_scales(cfg.get("gait_scales", "swing"), "gait_scales")
  if cfg.get("gait_scales", "swing") != "swing" and not cfg.get("gait_control", False):
    raise ValueError(f"gait_scales={cfg.gait_scales!r} scales the gait action: it needs gait_control")
  hold = tuple(cfg.get("heading_hold", (0.0, 0.0)))
  if len(hold) not in (2, 3) or not min(hold) >= 0.0:
    raise ValueError(f"heading_hold must be (stance, swing[, lateral]) gains >= 0, got {hold}")
  env_config_lib.check_start_x_from(cfg.get("start_x_from", "base"), "start_x_from")
  p = cfg.ppo
  system.role_indices(p.eval_sampled_roles)
  if p.num_envs % p.num_minibatches:
    raise ValueError(f"num_envs={p.num_envs} must be a multiple of num_minibatches={p.num_minibatches}")
