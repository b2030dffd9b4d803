"""Episodes through the switching system (policies/system.py), in one jitted batch per call: each
env's role chosen per step by the controller, its action by masked selection over the stacked
frozen policies, and where each run switched, handed back and which artifacts a target served."""
from __future__ import annotations

import numpy as np

from mjx_setup.policies import controller
from mjx_setup.policies import system
from mjx_setup.sim import env as env_lib
from mjx_setup.sim import rollouts


def make_rollout(env: env_lib.BipedEnv, apply_fn, distribution, episodes: int, horizon: int,
                 sampled: tuple = (), record=None, table: controller.RoleTable | None = None):
  """`rollout(policies, key) -> (Episodes, per-env dict)`, compiled once for any policies: episodes
  through the switching system; the dict says where each switched to the target (base x minus the
  artifact's start; nan if never), its forward speed there (m/s, heading frame; nan if never) and
  whether tau_theta handed back to the walk policy, and per artifact slot whether a target acted
  there. `record`: see rollouts.make_run; `table`: the roles (default: the env's single artifact)."""
  run = rollouts.make_run(env, system.policy_act(env, apply_fn, distribution, sampled, table), episodes,
                          horizon, system.initial_info(episodes, env.slots), record)

  def rollout_with(policies, key, progress=None):
    result, final = run(policies, key, progress)
    switch = np.where(np.isfinite(final["switch_x"]), final["switch_x"] - result.artifact_x, np.nan)
    return result, {"switch_x": switch, "switch_speed": np.asarray(final["switch_speed"]),
                    "returned": final["returned"], "targeted": final["targeted"]}
  rollout_with.compile, rollout_with.timing = run.compile, run.timing
  return rollout_with


def rollout(env: env_lib.BipedEnv, setup: system.Setup, key, episodes: int, horizon: int, record=None):
  """`make_rollout` run once on the setup's policies."""
  return make_rollout(env, setup.apply_fn, setup.distribution, episodes, horizon,
                      setup.sampled, record, setup.table)(setup.policies, key)


def switch_summary(result: rollouts.Episodes, switches: dict) -> dict:
  """A system rollout's summary with where its failed runs ended, how often and where (m before the
  artifact) it switched, how often the target handed back to walk, and how often a run failed
  after that hand-back (the walk policy's share of the failures)."""
  switched = np.isfinite(switches["switch_x"])
  returned = np.asarray(switches["returned"], bool)
  return {**result.summary(), "failed_where": result.failed_where(),
          "switched": round(100.0 * float(switched.mean()), 1),
          "mean_switch_x": round(float(np.nanmean(switches["switch_x"])), 3) if switched.any() else None,
          "returned_to_walk": round(100.0 * float(returned.mean()), 1),
          "failed_after_handback": round(100.0 * float((returned & ~result.success).mean()), 1)}
