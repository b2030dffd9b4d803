"""The paper's sequence evaluation: runs over the artifacts in a random order, with and without
setup policies, one batch per row (jitted 1 s chunks; rollouts.make_run packs the runs still
going into smaller batches as the others end).

Each run's terrain holds every named artifact once, shuffled per run, one per 6 m slot
(terrain.py), and the robot starts on flat ground `START_BEFORE` m before the first (the paper
gives no start for its sequences: it walks into each artifact as it would mid-course), with the
paper's lateral and heading randomisation. The walk policy acts until the oracle detects an
artifact; that artifact's setup policy then acts until its switch fires, then its target policy,
which hands back to the walk (the jump's) or keeps control until the oracle detects the next
artifact (controller.py). "Without setup policies" hands each artifact straight to its target at
detection. An artifact without its own policies is walked over by the walk policy, and the
results name every such fallback.

Success = the goal past the last artifact reached without falling; Distance % = the share of the
start-to-goal length covered. A failed run counts against the artifact whose zone holds the base's
x at its end: from the artifact's detection point to `AFTER` m past its end (or the next
artifact's detection point, if nearer); elsewhere against the flat ground.
"""
from __future__ import annotations

import functools
import json
import pathlib
from typing import NamedTuple, Optional

import jax
import ml_collections
import numpy as np

from mjx_setup import artifacts as artifacts_lib
from mjx_setup import paths
from mjx_setup.policies import checkpoints
from mjx_setup.policies import controller
from mjx_setup.policies import saved
from mjx_setup.policies import setup as setup_lib
from mjx_setup.policies import system
from mjx_setup.sim import actuation
from mjx_setup.sim import env as env_lib
from mjx_setup.sim import oracle as oracle_lib
from mjx_setup.sim import terrain as terrain_lib

START_BEFORE = 3.0   # m of flat ground from the start to the first artifact (base x)
AFTER = 1.0          # m past an artifact's end its zone reaches (the landing and first steps)
MIN_SPEED = 0.5      # m/s: the horizon lets a run this slow reach the goal
ROWS = ("without_setup", "with_setup")
ROW_NAMES = {"without_setup": "Without Setup Policies", "with_setup": "With Setup Policies"}
# Tidd et al., Tables "multi_results" and "multi_results_no_jumps", 1000 runs (Success %, Distance %).
PAPER = {"all": {"without_setup": (1.9, 36.3), "with_setup": (71.2, 80.2)},
         "without_jump": {"without_setup": (68.2, 78.1), "with_setup": (76.7, 84.6)}}


class Served(NamedTuple):
  """Which policies serve an artifact in a row: checkpoint paths, None where there is none."""
  setup: Optional[str]
  target: Optional[str]

  def label(self) -> str:
    if self.target is None:
      return "walk (no policy of its own)"
    return "setup -> target" if self.setup else "target (no setup policy)"


def served(names, with_setup: bool, setup_checkpoints: Optional[dict] = None) -> dict:
  """{artifact: Served}: the shipped setup policy of each artifact (or `setup_checkpoints[name]`)
  and the target it was trained against (the paper's protocol: frozen), else the shipped target;
  without setup policies, the same targets and no setup."""
  out = {}
  for name in names:
    setup = (setup_checkpoints or {}).get(name)
    if setup is None and (paths.REPO / paths.shipped_path("setup", name)).is_dir():
      setup = str(paths.shipped_path("setup", name))
    if setup is not None:
      target = checkpoints.frozen_target(setup)
    elif (paths.REPO / paths.shipped_path("target", name)).is_dir():
      target = str(paths.shipped_path("target", name))
    else:
      target = None
    out[name] = Served(setup if with_setup else None, target)
  return out


def parse_setup_checkpoints(text: str, names) -> dict:
  """{artifact: checkpoint} from "stones=PATH,gaps=PATH" (eval.py --setup-checkpoints), each a
  setup run's checkpoint for an artifact of `names`."""
  out = {}
  for item in (i.strip() for i in text.split(",") if i.strip()):
    name, sep, path = item.partition("=")
    if not sep or not path:
      raise ValueError(f"--setup-checkpoints takes ARTIFACT=CHECKPOINT items, got {item!r}")
    if name not in names:
      raise ValueError(f"--setup-checkpoints names {name!r}, not an artifact of this sequence "
                       f"({', '.join(names)})")
    checkpoints.setup_manifest(path, name)
    out[name] = path
  return out


def check_rows(rows) -> tuple:
  """The table's rows to run, in the table's order: some of ROWS, each once."""
  rows = tuple(r for r in rows if r)
  for row in rows:
    if row not in ROWS:
      raise ValueError(f"unknown row {row!r} in --rows; expected some of {', '.join(ROWS)}")
  if not rows or len(set(rows)) != len(rows):
    raise ValueError(f"--rows needs distinct rows, got {','.join(rows) or 'none'}")
  return tuple(r for r in ROWS if r in rows)


def ran(result: dict) -> tuple:
  """The rows a result holds (a run of --rows may hold one)."""
  return tuple(r for r in ROWS if r in result)


def check_names(names) -> tuple:
  names = tuple(names)
  for name in names:
    if name not in artifacts_lib.NAMES:
      raise ValueError(f"unknown artifact {name!r}; expected some of {', '.join(artifacts_lib.NAMES)}")
  if not names or len(set(names)) != len(names):
    raise ValueError(f"a sequence needs distinct artifacts, got {names}")
  return names


def load(names, with_setup: bool, heading_hold=None, setup_checkpoints: Optional[dict] = None,
         walk_checkpoint=None, heading_hold_roles: str = "walk", start_spread=None,
         field_width: Optional[float] = None):
  """(system.Setup, env, {artifact: Served}) of one row: the walk, then per artifact its setup
  and target (module docstring), stacked in one Policies pytree with a role table. The heading
  hold's (stance, swing) gains steer the walk once a target has handed back, or with
  `heading_hold_roles` "gait" every policy on the walking gait throughout (actuation.py).
  `start_spread` (y m, yaw rad) replaces the paper's single-artifact start spread, `field_width`
  (m) the field's 5 m width (the paper gives none)."""
  names = check_names(names)
  serving = served(names, with_setup, setup_checkpoints)
  setup_cfgs = {n: ml_collections.ConfigDict(checkpoints.read_manifest(s.setup)["config"])
                for n, s in serving.items() if s.setup}
  walks = {str(c.walk_checkpoint) for c in setup_cfgs.values()}
  if walk_checkpoint is None and len(walks) > 1:
    raise ValueError(f"the setup policies were trained with different walk policies: {sorted(walks)}")
  walk = walk_checkpoint or (walks.pop() if walks else paths.shipped("walk"))
  gaits = {(bool(c.get("gait_control", False)), c.get("gait_scales", "swing")) for c in setup_cfgs.values()}
  if len(gaits) > 1:
    raise ValueError(f"the setup policies act differently (gait control, scales: {sorted(gaits)})")
  gait = ml_collections.ConfigDict(dict(gait_control=False, gait_scales="swing"))
  if gaits:
    gait.gait_control, gait.gait_scales = gaits.pop()

  walk_params, walk_cfg, _ = saved.load_params(walk)
  targets = {n: saved.load_params(s.target) for n, s in serving.items() if s.target}
  for n, (_, cfg, _) in targets.items():
    if cfg.get("kind") != "target" or cfg.env.terrain != n:
      raise ValueError(f"{serving[n].target} holds a {cfg.get('kind', 'walk')} policy for "
                       f"{cfg.env.terrain!r}, not a target policy for {n!r}")
  # The networks' shapes (every target's are the walk's) come from any target's run config.
  motion_cfg = next(iter(targets.values()))[1] if targets else walk_cfg
  for n, (_, cfg, _) in targets.items():
    if cfg.env.actuation.to_dict() != walk_cfg.env.actuation.to_dict():
      raise ValueError(f"the {n} target acts differently from the walk policy; a switching system "
                       "needs one action space")

  env_cfg = setup_lib.system_env_config(gait, walk_cfg, motion_cfg,
                                        heading_hold if heading_hold is not None else (0.0, 0.0),
                                        "base")
  env_cfg.heading_hold.roles = heading_hold_roles
  env_cfg.terrain, env_cfg.sequence_artifacts = terrain_lib.SEQUENCE, names
  # Every target's expert motion (keyframes, or the gait as its file reshapes it); the single-
  # artifact system's target reward (a setup-training signal) has no meaning over several.
  env_cfg.target_references = {n: cfg.env.reference for n, (_, cfg, _) in targets.items()}
  env_cfg.target_holds = {n: system.trained_hold(cfg) for n, (_, cfg, _) in targets.items()}
  if "target_reward" in env_cfg:
    del env_cfg["target_reward"]
  env_cfg.start_x = (START_BEFORE, START_BEFORE)
  if start_spread is not None:
    env_cfg.start_y, env_cfg.start_yaw = map(float, start_spread)
  if field_width is not None:
    env_cfg.field_width = float(field_width)
  env = env_lib.BipedEnv(env_cfg)
  nets = setup_lib.make_networks(env, walk_cfg, motion_cfg)
  pad = functools.partial(setup_lib.frozen_outputs, gait)

  entries = [(walk_params[0], pad(walk_params[1]))]
  entry = [0]
  for n in names:
    if n not in targets:
      entry += [0, 0]
      continue
    (t_norm, t_policy, _), _, _ = targets[n]
    if serving[n].setup:
      like = setup_lib.initial_params(setup_cfgs[n], nets, walk_params, jax.random.PRNGKey(0))
      s_norm, s_policy, _ = checkpoints.load(serving[n].setup, like=like)
      entries.append((s_norm, s_policy))
    else:
      entries.append((t_norm, pad(t_policy, system.ALWAYS_SWITCH_LOGIT)))
    entries.append((t_norm, pad(t_policy)))
    entry += [len(entries) - 2, len(entries) - 1]
  table = system.table(env.config, names, [n in targets for n in names], entry)
  setup = system.Setup(controller.stack(*entries), nets.setup.policy_network.apply,
                       nets.setup.parametric_action_distribution, (system.SWITCH,), table)
  return setup, env, serving


def horizon_for(env: env_lib.BipedEnv) -> int:
  """Policy steps for a run at MIN_SPEED over the longest course of the env's artifacts."""
  codes = env._sequence_codes
  longest = max(artifacts_lib.ALL[c].max_length for c in codes)
  course = START_BEFORE + (len(codes) - 1) * terrain_lib.SLOT_LENGTH + longest + terrain_lib.GOAL_MARGIN
  return int(np.ceil(course / MIN_SPEED / env.dt))


def zones(episodes) -> tuple:
  """(lo, hi) x of each run's artifact zones, (N, K) each (module docstring)."""
  detection = np.asarray(oracle_lib.DETECTION_BY_CODE)
  lo = episodes.artifact_starts - detection[np.asarray(episodes.artifact_types)]
  hi = episodes.artifact_ends + AFTER
  hi[:, :-1] = np.minimum(hi[:, :-1], lo[:, 1:])
  return lo, hi


def summarise(episodes, switches: dict, serving: dict, grid) -> dict:
  """A row's results: success and distance %, failures by artifact and on flat ground (and how
  many failed runs walked off course, rollouts.Episodes.at_the_side), per artifact the policies
  that served it, how many runs reached it and how many of those a target acted on, and per
  artifact and what came before it [runs that reached it, runs that failed in its zone] ("start":
  walked in from the start; else the artifact before it, whose target brought the robot on, or
  for the jump the walk after its hand-back)."""
  lo, hi = zones(episodes)
  failed = ~episodes.success
  end = episodes.end_x[:, None]
  at = (end >= lo) & (end < hi)                                   # (N, K)
  kinds = np.asarray(terrain_lib.TERRAIN_NAMES)[episodes.artifact_types]
  failures = {n: int((failed[:, None] & at & (kinds == n)).sum()) for n in serving}
  failures["flat"] = int((failed & ~at.any(axis=1)).sum())
  reached = episodes.max_x[:, None] >= lo
  targeted = np.asarray(switches["targeted"], bool)
  roles = {n: {"policies": s.label(), "setup": s.setup, "target": s.target,
               "reached": int((reached & (kinds == n)).sum()),
               "target_acted": int((targeted & reached & (kinds == n)).sum())}
           for n, s in serving.items()}
  before = np.concatenate([np.full((len(kinds), 1), "start"), kinds[:, :-1]], axis=1)
  by_predecessor = {n: {b: [int((reached & (kinds == n) & (before == b)).sum()),
                            int((failed[:, None] & at & (kinds == n) & (before == b)).sum())]
                        for b in ("start", *serving) if b != n}
                    for n in serving}
  summary = episodes.summary()
  return {"success": summary["success"], "distance": summary["distance"], "fell": summary["fell"],
          "failures": failures, "failed_at_the_side": int(episodes.at_the_side(grid.width / 2).sum()),
          "roles": roles, "by_predecessor": by_predecessor}


def key_set(names) -> str:
  """The key of a set of artifacts in the paper's tables: "all", "without_<name>" for all but
  one ("without_jump" is the paper's four-artifact table), else "custom"."""
  missing = set(artifacts_lib.NAMES) - set(names)
  if set(names) - set(artifacts_lib.NAMES) or len(missing) > 1:
    return "custom"
  return f"without_{missing.pop()}" if missing else "all"


def paper_failures(names) -> dict:
  """{row: {artifact: failures}} from the paper's failure tables for this set, where it has one."""
  which = key_set(names)
  out = {row: {} for row in ROWS}
  for n in names:
    counts = (artifacts_lib.get(n).paper or {}).get("sequence_failures", {}).get(which)
    if counts:
      for row, count in zip(ROWS, counts):
        out[row][n] = count
  return out


def markdown(result: dict) -> str:
  """The sequence table beside the paper's, the failures by artifact, and who served each."""
  names, runs = result["artifacts"], result["runs"]
  paper = PAPER.get(key_set(names), {})
  engine = ", native MuJoCo C" if result.get("backend") == "c" else ""
  rows = ran(result)
  hold = result[rows[0]].get("heading_hold", (0.0, 0.0))
  if any(hold):
    steered = ("every policy on the walking gait" if result[rows[0]].get("heading_hold_roles") == "gait"
               else "the walk after a hand-back")
    engine += f", heading hold {actuation.hold_words(hold)} on {steered}: not in the paper"
  lines = [f"| {len(names)} artifacts, {runs} runs (seed {result['seed']}{engine}) | Success % | Distance % "
           "| paper Success % | paper Distance % |", "|---|---|---|---|---|"]
  for row in rows:
    r, (ps, pd) = result[row], paper.get(row, ("-", "-"))
    lines.append(f"| {ROW_NAMES[row]} | {r['success']:.1f} | {r['distance']:.1f} | {ps} | {pd} |")
  pf = paper_failures(names)
  lines += ["", "| failures (ours / paper) | " + " | ".join(names) + " | flat |",
            "|---|" + "---|" * (len(names) + 1)]
  for row in rows:
    f = result[row]["failures"]
    lines.append(f"| {ROW_NAMES[row]} | " + " | ".join(
        f"{f[n]} / {pf[row].get(n, '-')}" for n in names) + f" | {f['flat']} / - |")
  lines += ["", "| served by | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
  for row in rows:
    roles = result[row]["roles"]
    lines.append(f"| {ROW_NAMES[row]} | " + " | ".join(
        f"{roles[n]['policies']}; target acted on {roles[n]['target_acted']} of {roles[n]['reached']} reached"
        for n in names) + " |")
  if "start" in result:
    lines += ["", f"Start: {result['start']}."]
  if "field_width" in result:
    lines += [f"Field: {result['field_width']:g} m wide (the paper gives no width)."]
  return "\n".join(lines) + "\n"


def plot(result: dict, episodes, grid, path: pathlib.Path) -> pathlib.Path:
  """A PNG: the terrain of one run seen from above with its base path, and failures by artifact
  (ours and the paper's) per row."""
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  names, rows = list(result["artifacts"]) + ["flat"], ran(result)
  pf = paper_failures(result["artifacts"])
  fig, (top, bars) = plt.subplots(2, 1, figsize=(11, 6.5), gridspec_kw=dict(height_ratios=[1, 1.4]))
  extent = (grid.x_min, grid.x_max, -grid.width / 2, grid.width / 2)
  top.imshow(np.clip(episodes.heights, -0.3, 0.6), origin="lower", extent=extent, cmap="terrain",
             aspect="auto")
  path_xy = episodes.trajectory[:, :2]
  top.plot(path_xy[:, 0], path_xy[:, 1], "r-", lw=1.5)
  shown = episodes.shown
  kinds = np.asarray(terrain_lib.TERRAIN_NAMES)[episodes.artifact_types[shown]]
  for x, name in zip(episodes.artifact_starts[shown], kinds):
    top.text(x, grid.width / 2 - 0.4, name, fontsize=8)
  top.set_title(f"run {shown} ({'reached the goal' if episodes.success[shown] else 'failed'}), "
                f"{ROW_NAMES[rows[-1]].lower()}: terrain from above and the base's path")
  top.set_xlabel("x (m)")
  width = 0.2
  for i, (row, label) in enumerate((("without_setup", "without setup"), ("with_setup", "with setup"))):
    if row not in rows:
      continue
    ours = [result[row]["failures"][n] for n in names]
    theirs = [pf[row].get(n, 0) for n in names]
    xs = np.arange(len(names)) + (2 * i - 1.5) * width
    bars.bar(xs, ours, width, label=f"ours, {label}")
    bars.bar(xs + width, theirs, width, label=f"paper, {label}", alpha=0.5)
  bars.set_xticks(np.arange(len(names)), names)
  bars.set_ylabel(f"failures of {result['runs']} runs")
  bars.legend(fontsize=8)
  fig.tight_layout()
  path.parent.mkdir(parents=True, exist_ok=True)
  fig.savefig(path, dpi=110)
  plt.close(fig)
  return path


def write(out: pathlib.Path, result: dict, episodes, grid, suffix: str = "") -> dict:
  """sequence_<set><suffix>.md/.json/.png in `out`; returns their paths."""
  out.mkdir(parents=True, exist_ok=True)
  stem = f"sequence_{key_set(result['artifacts'])}{suffix}"
  md, js = out / f"{stem}.md", out / f"{stem}.json"
  md.write_text(markdown(result))
  js.write_text(json.dumps(result, indent=2))
  return {"md": md, "json": js, "png": plot(result, episodes, grid, out / f"{stem}.png")}
