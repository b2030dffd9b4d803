"""Evaluate mjx_setup policies: N episodes in one jitted batch from the paper's start distribution.

  python eval.py                       # the shipped jump system: No Setup vs Setup, the paper beside
  python eval.py walk --episodes 100 --json
  python eval.py target --terrain jump --walk-checkpoint assets/policies/walk/best --value-check
  python eval.py single --terrain jump --checkpoint runs/setup_jump/latest --json
  python eval.py sequence --json       # 1000 runs over the five artifacts, shuffled per run
  python eval.py sequence --without jump

Every checkpoint defaults to the shipped policy (assets/policies/<role>_<terrain>/: walk/best,
target_<terrain>/latest, setup_<terrain>/best); single takes the walk and target its setup policy
was trained with (for the jump: the target frozen at 95.27M env steps, the paper's protocol).

walk: the walk policy alone on flat ground; Success % = walked to the goal (10 m) without falling.
target: a target policy alone from its own start distribution in front of the full artifact;
Success % = its artifact file's rule: tau_theta (artifact traversed, both feet down) held for the
run's settle time (the jump), or the goal 3 m past the artifact reached without falling (a walking
target). Distance % is the share of the start-to-goal length covered (for a tau_theta target: to
the artifact's end).
With --walk-checkpoint, target also runs the paper's "No Setup Policy" row: from the paper's start
distribution the walk policy acts until the oracle detects the artifact, then the target policy
(back to walk at tau_theta); Success % = reached the goal past the artifact. --value-check measures
the target value function's TD error on its own states and on the walk policy's near the artifact.
single: the paper's single-terrain table, "No Setup Policy" and "Setup Policy" (the setup
checkpoint, between the walk and target policies its run used, or --walk-checkpoint and
--target-checkpoint), on the same starts from the paper's start distribution, one jitted batch each;
each run records its start, whether, where and how fast it switched, whether the target handed
back to walk, and where it ended (y, heading); --backend c runs both rows in native MuJoCo C.
The setup policy's switch is sampled there, its torques the mean, unless --sampled-roles says
otherwise. --heading-hold STANCE SWING steers the walk
policy back toward the course heading once the target has handed back to it (not in the paper;
docs/training.md, "Heading hold"); --start-x-from feet measures the start distance from the feet instead of
the base (docs/training.md, "Start distance"). Writes single_<terrain>.md/.json/.png to --out.
With --json the last stdout line is {"success": %, "distance": %, ...} (target: with "no_setup"
{"success": %, "distance": %} and "value_check" when asked; single: {"setup": {...}, "no_setup":
{...}}).
sequence: the paper's sequence tables: --episodes runs (default 1000) over every artifact once,
shuffled per run (--without drops some: the paper's second table drops the jump), each run with
and without setup policies on the same terrains and starts, one batch per row (its running runs
packed into smaller batches as the others end). Each
artifact is served by its shipped setup policy and the target it was trained against, else by its
shipped target alone, else by the walk (named in the output). Prints success and distance %,
failures by artifact and on flat ground, and who served each artifact, beside the paper's; writes
sequence_<set>.md/.json/.png to --out; the last stdout line is {"runs": N, "artifacts": [...],
"with_setup": {"success", "distance", "failures", "roles"}, "without_setup": {...}, "seconds":
{"compile", "run"}}; --rows with_setup (or without_setup) runs one row only (files named
*_with_setup). --backend c replays the rows in native MuJoCo C (files named *_native_c).
"""
from __future__ import annotations

import argparse
import pathlib
import sys


def parse_args(argv=None):
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("kind", nargs="?", default="single",
                 choices=("walk", "target", "single", "sequence", "export"),
                 help="walk: the default policy alone on flat ground; target: a target policy alone; "
                      "single: the switching system with and without the setup policy (default); "
                      "sequence: every artifact in a random order, with and without setup policies; "
                      "export: every role of the switching system to NumPy and ONNX, checked "
                      "against JAX, with system.json (roles, rules, action law; --out, default "
                      "exported/)")
  p.add_argument("--terrain", default=None,
                 help="target, single: the terrain, an artifact whose file declares a target "
                      "(default jump; any other name lists them)")
  p.add_argument("--checkpoint", type=pathlib.Path, default=None,
                 help="checkpoint directory (with manifest.json and params/); default the shipped "
                      "one: assets/policies/walk/best, target_<terrain>/latest or setup_<terrain>/best")
  p.add_argument("--episodes", type=int, default=None,
                 help="episodes, all run in one batch (default 100; sequence 1000, the paper's)")
  p.add_argument("--without", default="",
                 help="sequence: comma-separated artifacts to leave out (e.g. jump: the paper's "
                      "four-artifact table)")
  p.add_argument("--rows", default=None,
                 help="sequence: comma-separated rows of the table to run (without_setup, "
                      "with_setup; default both); one row halves the time, e.g. to re-measure the "
                      "with-setup row after a new setup policy")
  p.add_argument("--start-spread", type=float, nargs=2, default=None, metavar=("Y", "YAW"),
                 help="sequence: the start's side offset and heading, uniform within +-Y m and "
                      "+-YAW rad (default 0.6 0.3, the paper's single-artifact spread; the paper "
                      "gives none for its sequences). The robot state has no heading, so a start "
                      "heading stays with the run: 0 0 measures how much of the drift off the "
                      "field it causes (not the paper's protocol)")
  p.add_argument("--field-width", type=float, default=None, metavar="M",
                 help="sequence: the field's width in m, a multiple of 0.05 (default 5, as the "
                      "single-artifact fields; the paper gives none). A run that walks off the "
                      "field's side falls: a wider field measures what the drift off it costs "
                      "(not the paper's protocol)")
  p.add_argument("--horizon", type=int, default=None,
                 help="policy steps per episode (default: the run's episode_length; 1200 for "
                      "No Setup Policy; sequence: the course at 0.5 m/s)")
  p.add_argument("--seed", type=int, default=123, help="PRNG seed of the starts and terrains")
  p.add_argument("--stochastic", action="store_true", help="sample actions instead of the mean")
  p.add_argument("--assist", type=float, default=0.0,
                 help="walk, target: run under the guided assistance at this fixed level in [0, 1] "
                      "(the training config's forces, assist.py), a diagnostic of how much help the "
                      "policy still needs; the judged result is at 0 (default). Recorded separately")
  p.add_argument("--gif", type=pathlib.Path, default=None,
                 help="also write an animated GIF of one episode here: the first that succeeded, "
                      "else the first (single: of the Setup Policy row; needs OpenGL: OSMesa/EGL)")
  p.add_argument("--strip", type=pathlib.Path, default=None,
                 help="also write a picture sequence (PNG, 8 frames side by side) of that episode; "
                      "sequence: of the With Setup row's (with --rows without_setup, that row's) "
                      "first run that reached the goal (else the farthest of its first 8): the start, the middle of each artifact it "
                      "reached and its end, the camera following the robot")
  p.add_argument("--record", action="store_true",
                 help="also store the results in the checkpoint's manifest.json (key 'evaluation', "
                      "or 'evaluation_stochastic' with --stochastic)")
  p.add_argument("--walk-checkpoint", type=pathlib.Path, default=None,
                 help="target: also evaluate No Setup Policy (walk policy, then this target policy); "
                      "single, sequence: the walk policy (default: the setup run's, else "
                      "the shipped walk)")
  p.add_argument("--setup-checkpoints", default=None, metavar="ARTIFACT=CHECKPOINT,...",
                 help="sequence: serve these artifacts by these setup policies (and the targets they "
                      "were trained against) instead of the shipped ones, e.g. "
                      "stones=runs/setup_stones/best")
  p.add_argument("--target-checkpoint", type=pathlib.Path, default=None,
                 help="single: the target policy (default: the setup run's)")
  p.add_argument("--sampled-roles", default=None,
                 help="single, sequence: comma-separated roles that sample their actions instead of taking "
                      "the mean (walk, setup, target; a sampled setup policy samples its switch too), "
                      "or 'switch': the setup policy's switch bit alone, its torques the mean "
                      "(default 'switch': the switch was learned as a per-step hazard and trained and "
                      "evaluated sampled; '' for the mean of every role)")
  p.add_argument("--heading-hold", type=float, nargs=2, default=None, metavar=("STANCE", "SWING"),
                 help="single, sequence: once a target hands back, steer the walk policy's hip-yaw targets "
                      "toward the course heading, STANCE (stance leg) and SWING (swing leg) rad "
                      "per rad of heading, both >= 0 (not in the paper; default: the setup run's "
                      "config, 0 0 = off; docs/training.md \"Heading hold\"); target: steer the "
                      "target policy alone the same way, throughout (default off)")
  p.add_argument("--heading-hold-lateral", type=float, default=None, metavar="RAD_PER_M",
                 help="with --heading-hold: aim the held heading back at the course's centre line, "
                      "atan(RAD_PER_M x side offset) rad toward it, so a robot that drifted "
                      "sideways walks back to the middle instead of on parallel to the course "
                      "(>= 0; default 0; not in the paper)")
  p.add_argument("--heading-hold-roles", choices=("walk", "gait"), default=None,
                 help="sequence, with --heading-hold: the policies it steers: 'walk', the walk "
                      "policy once a target has handed back (default), or 'gait', every policy "
                      "on the walking gait (walk, setup policies, walking targets) throughout, "
                      "never the jump's keyframed target (not in the paper)")
  p.add_argument("--start-x-from", choices=("base", "feet"), default=None,
                 help="single: what the paper's start distance (0-2.2 m before the block) measures: "
                      "'base', the base's x (the nearest ~0.24 m of starts then stand the robot on "
                      "the block's edge), or 'feet', the gap from the foremost point of the feet to "
                      "the foot of the block's face (default: the setup run's config, else 'base'; "
                      "docs/training.md \"Start distance\")")
  p.add_argument("--out", type=pathlib.Path, default=None,
                 help="single, sequence: directory for the results tables (default runs/eval); export: for the "
                      "exported roles (default exported)")
  p.add_argument("--value-check", action="store_true",
                 help="target (with --walk-checkpoint): TD error of the target's value function on "
                      "its own states and on the walk policy's near the artifact")
  p.add_argument("--save-states", type=pathlib.Path, default=None,
                 help="single: also write the states the setup policy acted in (Setup Policy row, "
                      "before each run ended) to this .npz, as start states for a target fine-tune "
                      "(env config start_states, start_states_share); sequence, with --rows "
                      "with_setup: a directory, one <artifact>.npz each of the states the runs "
                      "handed that artifact's setup policy at its detection (start_states.takeovers), "
                      "as start states for a setup run")
  p.add_argument("--save-states-every", type=int, default=10,
                 help="single, with --save-states: keep every Nth policy step of each run")
  p.add_argument("--save-states-before-switch", type=int, default=None, metavar="K",
                 help="single, with --save-states: keep only each run's switch state (the target's "
                      "first) and the K steps before it, instead of every Nth setup-policy step")
  p.add_argument("--backend", choices=("mjx", "c"), default="mjx",
                 help="walk, target, single, sequence: mjx (jitted batches, default) or c: the "
                      "same starts in native MuJoCo C (mj_step, mj_multiRay depth, over both cores) "
                      "with every role exported to NumPy; the same JSON keys")
  p.add_argument("--c-solver", choices=("converged", "model"), default=None,
                 help="with --backend c: MuJoCo C's constraint solver run to convergence "
                      "(default), or at the model's 3 iterations as MJX runs it (where the two "
                      "engines' truncated solvers part under heavy contact)")
  p.add_argument("--json", action="store_true", help="end with one JSON line of the results")
  return p.parse_args(argv)


def main(argv=None):
  args = parse_args(argv)
  import jax
  from mjx_setup import cli
  from mjx_setup import paths
  from mjx_setup.evaluation import results
  from mjx_setup.policies import saved
  from mjx_setup.policies import system
  from mjx_setup.sim import env as env_lib
  from mjx_setup.sim import actuation
  from mjx_setup.sim import reference
  from mjx_setup.sim import rollouts
  from mjx_setup.training import config as training_config
  cli.use_compilation_cache()

  if args.episodes is None:
    args.episodes = 1000 if args.kind == "sequence" else 100
  if args.episodes < 1:
    raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
  if args.without and args.kind != "sequence":
    raise ValueError(f"--without goes with sequence, not {args.kind}")
  if args.rows is not None and args.kind != "sequence":
    raise ValueError(f"--rows goes with sequence, not {args.kind}")
  if args.start_spread is not None:
    if args.kind != "sequence":
      raise ValueError(f"--start-spread goes with sequence, not {args.kind}")
    if not all(v >= 0.0 for v in args.start_spread):
      raise ValueError(f"--start-spread must be >= 0 (m, rad), got {' '.join(map(str, args.start_spread))}")
  if args.field_width is not None:
    if args.kind != "sequence":
      raise ValueError(f"--field-width goes with sequence, not {args.kind}")
    from mjx_setup.sim import terrain as terrain_lib
    cell = terrain_lib.SEQUENCE_GRID.cell
    if not args.field_width > 0 or abs(args.field_width / cell - round(args.field_width / cell)) > 1e-6:
      raise ValueError(f"--field-width must be a positive multiple of the heightfield's {cell:g} m "
                       f"cells, got {args.field_width:g}")
  if args.c_solver is not None and args.backend != "c":
    raise ValueError(f"--c-solver goes with --backend c, not --backend {args.backend}")
  args.c_solver = args.c_solver or "converged"
  if args.heading_hold_lateral is not None:
    if args.heading_hold is None:
      raise ValueError("--heading-hold-lateral goes with --heading-hold")
    if not args.heading_hold_lateral >= 0.0:
      raise ValueError(f"--heading-hold-lateral must be >= 0 (rad per m), got {args.heading_hold_lateral}")
    args.heading_hold = (*args.heading_hold, args.heading_hold_lateral)
  if args.heading_hold_roles is not None and (args.kind != "sequence" or args.heading_hold is None):
    raise ValueError("--heading-hold-roles goes with sequence and --heading-hold")
  if args.heading_hold_roles == "gait" and args.backend == "c":
    raise ValueError("--heading-hold-roles gait is built for --backend mjx")
  if args.kind == "sequence":
    return sequence_eval(args)
  if args.kind in ("target", "single", "export") and args.terrain is None:
    args.terrain = training_config.TARGET_TERRAINS[0]   # the first artifact with a target: the jump
  if args.kind in ("target", "single", "export") and args.terrain not in training_config.TARGET_TERRAINS:
    raise ValueError(f"unknown terrain {args.terrain!r} for {args.kind} (one of: "
                     f"{', '.join(training_config.TARGET_TERRAINS)})")
  if args.backend == "c" and args.kind not in ("walk", "target", "single"):
    raise ValueError(f"--backend c is built for walk, target, single and sequence, not for {args.kind}")
  if args.kind == "single":
    return single(args)
  if args.kind == "export":
    return export_system(args)
  if args.target_checkpoint is not None or args.out is not None or args.sampled_roles is not None \
      or args.save_states:
    raise ValueError("--target-checkpoint, --sampled-roles, --out and --save-states go with single")
  if args.value_check and args.walk_checkpoint is None:
    raise ValueError("--value-check needs --walk-checkpoint (the walk policy's states)")
  if not 0.0 <= args.assist <= 1.0:
    raise ValueError(f"--assist must be in [0, 1], got {args.assist}")
  if args.assist and args.walk_checkpoint is not None:
    raise ValueError("--assist applies to the policy alone, not to the No Setup row "
                     "(--walk-checkpoint)")
  if args.start_x_from is not None and args.kind != "single":
    raise ValueError(f"--start-x-from goes with single, not {args.kind}")
  if args.heading_hold is not None and args.kind == "walk":
    raise ValueError("--heading-hold goes with target, single or sequence, not walk")
  if args.heading_hold is not None and (args.walk_checkpoint is not None or args.backend == "c"):
    raise ValueError("--heading-hold with target steers the target policy alone in MJX, "
                     "without --walk-checkpoint or --backend c")
  if args.kind == "walk" and args.walk_checkpoint is not None:
    raise ValueError("--walk-checkpoint goes with target (the No Setup Policy row), not walk")
  checkpoint = args.checkpoint or paths.shipped(args.kind, args.terrain)
  policy, cfg, manifest = saved.load_policy(checkpoint, deterministic=not args.stochastic)
  trained_as = cfg.get("kind", "walk")
  if trained_as != args.kind or (args.kind == "target" and cfg.env.terrain != args.terrain):
    raise ValueError(f"{checkpoint} holds a {trained_as} policy for terrain {cfg.env.terrain!r}, "
                     f"not a {args.kind} policy{' for ' + repr(args.terrain) if args.terrain else ''}")
  env_cfg = training_config.eval_env_config(cfg.env)   # full terrain, no curriculum
  if args.heading_hold is not None:
    env_cfg.heading_hold = actuation.heading_hold(args.heading_hold, from_handback=False)
    actuation.check_heading_hold(env_cfg.heading_hold, env_cfg.actuation)
  env = env_lib.BipedEnv(env_cfg)
  horizon = args.horizon or int(cfg.ppo.episode_length)
  assist = {"assist": jax.numpy.full((args.episodes,), args.assist)} if args.assist else None
  if args.backend == "c":
    if args.stochastic or args.assist or args.walk_checkpoint or args.gif or args.strip:
      raise ValueError("--backend c runs the mean actions, unassisted, with no pictures")
    from mjx_setup.evaluation import replay
    from mjx_setup.policies import export
    episodes = replay.replay(env, export.NumpyPolicy.from_checkpoint(checkpoint),
                             jax.random.PRNGKey(args.seed), args.episodes, horizon,
                             replay.WORKERS, solver=args.c_solver)[0]
  else:
    episodes = rollouts.rollout(env, policy, jax.random.PRNGKey(args.seed), args.episodes, horizon,
                                assist)
  result = episodes.summary()
  if args.kind == "target":
    result["failed_where"] = episodes.failed_where()
    result["failed_at_the_side"] = round(100.0 * float(episodes.at_the_side(env.grid.width / 2).mean()), 1)
    print(f"failed runs, by where the base ended: {where(result['failed_where'], args.terrain)}; "
          f"{result['failed_at_the_side']:.1f}% at the field's side (walked off course)")
  pictures(args, env.grid, episodes)
  result.update(checkpoint=str(checkpoint), env_steps=manifest.get("env_steps"),
                terrain=cfg.env.terrain, seed=args.seed, horizon=horizon, engine=engine())
  if args.kind == "walk":
    result.update(reference_speed=round(reference.speed(cfg.env.reference), 3))
  if args.kind == "target" and args.walk_checkpoint is not None:
    from mjx_setup.evaluation import value_check
    from mjx_setup.policies import system_rollout
    setup, system_env = system.load(args.walk_checkpoint, checkpoint)
    no_setup, switches = system_rollout.rollout(system_env, setup, jax.random.PRNGKey(args.seed),
                                        args.episodes, int(args.horizon or 1200))
    result["no_setup"] = system_rollout.switch_summary(no_setup, switches)
    paper = results.PAPER_SINGLE.get(args.terrain, {}).get("no_setup")
    print(f"no setup policy on {cfg.env.terrain}: Success {result['no_setup']['success']:.1f}%  "
          f"Distance {result['no_setup']['distance']:.1f}%  "
          f"({'paper: %.1f%% / %.1f%%' % paper if paper else 'the paper gives no single-artifact row'}); "
          f"failed runs: {where(result['no_setup']['failed_where'], args.terrain)}")
    if args.value_check:
      result["value_check"] = value_check.check(args.walk_checkpoint, checkpoint,
                                                jax.random.PRNGKey(args.seed + 1), args.episodes)
      print(f"value check: {result['value_check']}")
  result.update(actions="sampled" if args.stochastic else "mean", **backend(args))
  record_as = ("native_c_replay" if args.backend == "c" else
               "evaluation_stochastic" if args.stochastic else "evaluation")
  title = (f"{args.kind} on {cfg.env.terrain} ({result['actions']} actions"
           + (", native MuJoCo C)" if args.backend == "c" else ")"))
  trained_hold = system.trained_hold(cfg) if args.kind == "target" else (0.0, 0.0, 0.0)
  if args.heading_hold is not None:
    result.update(heading_hold=list(args.heading_hold))
    record_as += "_heading_hold" + lateral_suffix(args.heading_hold_lateral)
    title += f" with a heading hold {actuation.hold_words(args.heading_hold)} (not in the paper)"
  elif any(trained_hold):   # a target trained under a hold runs with it (alone and in the system)
    result.update(heading_hold=list(trained_hold), heading_hold_from="training")
    title += (f" with the heading hold {actuation.hold_words(trained_hold)} it was trained under "
              "(not in the paper)")
  if args.assist:
    result.update(assist=args.assist)
    record_as += f"_assist{args.assist:g}"
    title += f" under assistance {args.assist:g}"
  results.report(title, result, checkpoint, record_as, args.record, args.json)
  return 0


def engine() -> str:
  """The simulator versions a result was measured with (MJX results move with them)."""
  from importlib import metadata
  return f"mujoco {metadata.version('mujoco')}, mujoco-mjx {metadata.version('mujoco-mjx')}"


def backend(args) -> dict:
  """The engine keys of a result: its backend, and for MuJoCo C its solver setting."""
  return {"backend": args.backend, **({"c_solver": args.c_solver} if args.backend == "c" else {})}


def where(failed: dict, terrain: str) -> str:
  """Episodes.failed_where as words."""
  return (f"{failed['before']:.1f}% before the {terrain} artifact, {failed['over']:.1f}% over it, "
          f"{failed['past']:.1f}% past its end")


def lateral_suffix(lateral) -> str:
  """'_lateral<k>' for a heading hold aimed at the centre line: results files and keys apart."""
  return f"_lateral{lateral:g}" if lateral else ""


def pictures(args, grid, episodes):
  """--gif and --strip: the shown episode (rollouts.Episodes.shown) as a GIF and a picture sequence."""
  if not (args.gif or args.strip):
    return
  from mjx_setup.sim import render
  which = (f"episode {episodes.shown} ("
           f"{'succeeded' if episodes.success[episodes.shown] else 'no episode succeeded'})")
  if args.gif:
    frames = render.episode_gif(grid, episodes.heights, episodes.trajectory, args.gif)
    print(f"wrote {args.gif} ({frames} frames of {which})")
  if args.strip:
    times = render.episode_strip(grid, episodes.heights, episodes.trajectory, args.strip)
    print(f"wrote {args.strip} ({which} at t = {', '.join(f'{t:.2f}' for t in times)} s)")


def export_system(args):
  """eval.py export: the switching system's roles, each checked against JAX (see the docstring)."""
  import json
  from mjx_setup import paths
  from mjx_setup.policies import export
  checkpoint = args.checkpoint or paths.shipped("setup", args.terrain)
  out = args.out or pathlib.Path("exported")
  summary = export.export_system(checkpoint, out, args.walk_checkpoint, args.target_checkpoint)
  for name, role in summary["roles"].items():
    worst = max(summary["check"][name].values())
    print(f"{name} ({role['role']}, {role['checkpoint']}): {out / role['files']['npz']}, "
          f"{out / role['files']['onnx']}; max |NumPy or ONNX - JAX| {worst:.1e}")
  print(f"wrote {out / export.SYSTEM}")
  if args.json:
    print(json.dumps({"out": str(out), "roles": list(summary["roles"]), "check": summary["check"]}))
  return 0


def sequence_eval(args):
  """eval.py sequence: both rows of the paper's sequence table (see the docstring)."""
  import json
  import jax
  from tqdm import tqdm
  from mjx_setup import artifacts
  from mjx_setup.evaluation import sequence
  from mjx_setup.policies import system
  import time
  from mjx_setup import paths
  from mjx_setup.policies import system_rollout
  from mjx_setup.sim import start_states
  from mjx_setup.sim import terrain as terrain_lib
  for flag, value in (("--terrain", args.terrain), ("--checkpoint", args.checkpoint),
                      ("--target-checkpoint", args.target_checkpoint), ("--start-x-from", args.start_x_from),
                      ("--gif", args.gif)):
    if value is not None:
      raise ValueError(f"{flag} does not go with sequence")
  if args.stochastic or args.value_check or args.assist or args.record:
    raise ValueError("--stochastic, --value-check, --assist and --record do not go with sequence")
  left_out = [n for n in args.without.split(",") if n]
  for name in left_out:
    if name not in artifacts.NAMES:
      raise ValueError(f"unknown artifact {name!r} in --without; expected some of "
                       f"{', '.join(artifacts.NAMES)}")
  names = tuple(n for n in artifacts.NAMES if n not in left_out)
  roles = "switch" if args.sampled_roles is None else args.sampled_roles
  sampled = system.role_indices([r for r in roles.split(",") if r])
  if args.backend == "c" and set(sampled) - {system.SWITCH}:
    raise ValueError("--backend c runs the mean torques (the switch sampled or not)")
  if args.backend == "c" and args.strip:
    raise ValueError("--strip does not go with --backend c (the C replay keeps no trajectory)")
  rows = sequence.check_rows(args.rows.split(",") if args.rows else sequence.ROWS)
  setup_checkpoints = sequence.parse_setup_checkpoints(args.setup_checkpoints or "", names)
  if args.save_states is not None and (tuple(rows) != ("with_setup",) or args.backend == "c"):
    raise ValueError("--save-states with sequence records the MJX With Setup row alone: pass "
                     f"--rows with_setup (got --rows {','.join(rows)}, --backend {args.backend})")
  key = jax.random.PRNGKey(args.seed)
  result = {"runs": args.episodes, "artifacts": list(names), "seed": args.seed}
  seconds = {"compile": 0.0, "run": 0.0}
  shown = grid = None
  for row in rows:
    setup, env, serving = sequence.load(names, row == "with_setup", args.heading_hold,
                                        setup_checkpoints=setup_checkpoints,
                                        walk_checkpoint=args.walk_checkpoint,
                                        heading_hold_roles=args.heading_hold_roles or "walk",
                                        start_spread=args.start_spread, field_width=args.field_width)
    setup = setup._replace(sampled=sampled)
    horizon = args.horizon or sequence.horizon_for(env)
    record = start_states.recorder(env.grid, engaged=True) if args.save_states else None
    rollout = system_rollout.make_rollout(env, setup.apply_fn, setup.distribution, args.episodes, horizon,
                                  setup.sampled, record=record, table=setup.table)
    fallbacks = [n for n, s in serving.items() if s.target is None]
    print(f"{sequence.ROW_NAMES[row]}: " + ", ".join(f"{n}: {s.label()}" for n, s in serving.items()))
    if fallbacks:
      print(f"  no policies of their own, walked over by the walk policy: {', '.join(fallbacks)}")
    if args.backend == "c":
      from mjx_setup.evaluation import replay
      from mjx_setup.policies import saved
      walk = args.walk_checkpoint or paths.shipped("walk")
      c_roles = replay.system_roles(setup, int(saved.checkpoint_config(walk).ppo.depth_pool),
                                    setup.table, bool(sampled))
      t0 = time.time()
      episodes, switches = replay.replay(env, c_roles, key, args.episodes, horizon,
                                         replay.WORKERS, args.seed, args.c_solver)
      compile_s, run_s = 0.0, time.time() - t0   # (the C replay's per-process jit is in its run)
    else:
      rollout.compile(setup.policies, key)
      with tqdm(total=horizon, unit="step", desc=f"{row} ({args.episodes} runs)", dynamic_ncols=True,
                file=sys.stderr) as bar:
        def progress(done, total, running):
          bar.update(done - bar.n)
          bar.set_postfix(running=running)
        episodes, switches = rollout(setup.policies, key, progress)
      # Compiling ahead of the run and for each packed batch, and the run without it.
      compile_s, run_s = rollout.timing["compile_seconds"], rollout.timing["run_seconds"]
    seconds["compile"] = round(seconds["compile"] + compile_s, 1)
    seconds["run"] = round(seconds["run"] + run_s, 1)
    result[row] = sequence.summarise(episodes, switches, serving, env.grid)
    result[row]["horizon"] = horizon
    result[row]["heading_hold"] = list(args.heading_hold or (0.0, 0.0))
    result[row]["heading_hold_roles"] = env.config.heading_hold.roles
    print(f"{sequence.ROW_NAMES[row]}: Success {result[row]['success']:.1f}%  Distance "
          f"{result[row]['distance']:.1f}%  failures {result[row]['failures']}  "
          f"({compile_s:.0f} s compile, {run_s:.0f} s run)")
    if row == "with_setup" or shown is None:
      shown, grid = episodes, env.grid
    if args.save_states:
      for pair, name in enumerate(setup.table.artifacts):
        if serving[name].setup:
          snapshots = start_states.takeovers(episodes.recorded, episodes.steps, pair)
          print(f"wrote {start_states.save(args.save_states / f'{name}.npz', snapshots)} "
                f"({len(snapshots.qpos)} states handed to the {name} setup policy)")
  result.update(seconds=seconds, sampled_roles=[system.SAMPLED_NAMES[r] for r in sampled],
                start=(f"{sequence.START_BEFORE} m before the first artifact, side +-"
                       f"{env.config.start_y:g} m, heading +-{env.config.start_yaw:g} rad"),
                field_width=grid.width, engine=engine(), **backend(args))
  held = ("_heading_hold" + ("_gait" if args.heading_hold_roles == "gait" else "")
          + lateral_suffix(args.heading_hold_lateral) if any(args.heading_hold or ()) else "")
  # A one-row run is named by its row, so it never stands in for a two-row table.
  course = ("_start{:g}_{:g}".format(*args.start_spread) if args.start_spread is not None else "")
  course += f"_field{args.field_width:g}" if args.field_width is not None else ""
  written = sequence.write(args.out or pathlib.Path("runs") / "eval", result, shown, grid,
                           held + course + ("_native_c" if args.backend == "c" else "")
                           + (f"_{rows[0]}" if len(rows) == 1 else ""))
  print(written["md"].read_text(), end="")
  print(f"wrote {', '.join(str(p) for p in written.values())}")
  if args.strip:
    from mjx_setup.sim import render
    run = shown.shown
    course = [(str(terrain_lib.TERRAIN_NAMES[kind]), float(start), float(end)) for kind, start, end in
              zip(shown.artifact_types[run], shown.artifact_starts[run], shown.artifact_ends[run])
              if kind != terrain_lib.FLAT]
    labels = render.course_strip(grid, shown.heights, shown.trajectory, course, args.strip)
    print(f"wrote {args.strip} (run {run}, {'reached the goal' if shown.success[run] else 'failed'}: "
          f"{'; '.join(labels)})")
  if args.json:
    print(json.dumps(result))
  return 0


def single(args):
  """eval.py single: No Setup Policy and Setup Policy on the same starts (see the docstring)."""
  import jax
  import numpy as np
  from mjx_setup import paths
  from mjx_setup.evaluation import results
  from mjx_setup.policies import checkpoints
  from mjx_setup.policies import setup as setup_lib
  from mjx_setup.policies import system
  from mjx_setup.policies import system_rollout
  from mjx_setup.sim import actuation
  from mjx_setup.sim import start_states
  if args.stochastic or args.value_check or args.assist:
    raise ValueError("--stochastic, --value-check and --assist do not apply to single")
  if args.save_states_every < 1:
    raise ValueError(f"--save-states-every must be >= 1, got {args.save_states_every}")
  if args.save_states_before_switch is not None and args.save_states_before_switch < 0:
    raise ValueError("--save-states-before-switch must be >= 0, got "
                     f"{args.save_states_before_switch}")
  checkpoint = args.checkpoint or paths.shipped("setup", args.terrain)
  manifest = checkpoints.setup_manifest(checkpoint, args.terrain)
  cfg = manifest["config"]
  walk = args.walk_checkpoint or pathlib.Path(cfg["walk_checkpoint"])
  target = args.target_checkpoint or pathlib.Path(checkpoints.frozen_target(checkpoint))
  key, horizon = jax.random.PRNGKey(args.seed), int(args.horizon or 1200)
  roles = "switch" if args.sampled_roles is None else args.sampled_roles
  sampled = system.role_indices([r for r in roles.split(",") if r])
  rows, episodes, runs = {}, {}, {}
  # Both rows alike: the same heading hold and the same starts.
  hold = tuple(args.heading_hold or cfg.get("heading_hold", (0.0, 0.0)))
  start_x_from = args.start_x_from or cfg.get("start_x_from", "base")
  if args.backend == "c" and (args.save_states or args.gif or args.strip
                              or set(sampled) - {system.SWITCH}):
    raise ValueError("--backend c runs the mean torques (the switch sampled or not), with no "
                     "pictures or saved states")
  for row, (setup, env) in (("no_setup", system.load(walk, target, hold, start_x_from)),
                            ("setup", setup_lib.load(walk, target, checkpoint, hold, start_x_from))):
    setup = setup._replace(sampled=sampled)
    record = start_states.recorder(env.grid) if args.save_states and row == "setup" else None
    if args.backend == "c":
      from mjx_setup.evaluation import replay
      from mjx_setup.policies import saved
      roles = replay.system_roles(setup, int(saved.checkpoint_config(walk).ppo.depth_pool),
                                  system.single_table(env.config), bool(sampled))
      episodes[row], switches = replay.replay(env, roles, key, args.episodes, horizon,
                                              replay.WORKERS, args.seed, args.c_solver)
    else:
      episodes[row], switches = system_rollout.rollout(env, setup, key, args.episodes, horizon, record)
    rows[row] = system_rollout.switch_summary(episodes[row], switches)
    # Per run: where it started (m before the artifact), success, distance, where it switched (x
    # from the artifact's start, m; None: never) and how fast it walked there (m/s), and where it
    # ended (x from the artifact's start and y, m; heading, rad).
    e = episodes[row]
    runs[row] = [dict(start=round(float(a - x0), 3), success=bool(s), distance=round(float(d), 4),
                      switch_x=None if np.isnan(x) else round(float(x), 3),
                      switch_speed=None if np.isnan(v) else round(float(v), 3), returned=bool(r),
                      end_x=round(float(ex - a), 3), end_y=round(float(y), 3),
                      end_yaw=round(float(yaw), 3))
                 for a, x0, s, d, x, v, r, ex, y, yaw in zip(
                     e.artifact_x, e.start_x, e.success, e.distance, switches["switch_x"],
                     switches["switch_speed"], switches["returned"], e.end_x, e.end_y, e.end_yaw)]
    print(f"{results.ROW_NAMES[row]}: Success {rows[row]['success']:.1f}%  Distance "
          f"{rows[row]['distance']:.1f}%  switched {rows[row]['switched']:.1f}%")
  settings = {"checkpoint": str(checkpoint), "walk_checkpoint": str(walk),
              "target_checkpoint": str(target), "env_steps": manifest.get("env_steps"),
              "terrain": args.terrain, "seed": args.seed, "horizon": horizon,
              "sampled_roles": [system.SAMPLED_NAMES[r] for r in sampled],
              "heading_hold": actuation.heading_hold_of(env.config).to_dict(),
              "start_x_from": env.config.start_x_from, "engine": engine(), **backend(args)}
  written = results.write_single(args.out or pathlib.Path("runs") / "eval", args.terrain, rows,
                                 runs, settings)
  print(written["md"].read_text(), end="")
  print(f"wrote {', '.join(str(p) for p in written.values())}")
  pictures(args, env.grid, episodes["setup"])
  if args.save_states:
    snapshots = start_states.select(episodes["setup"].recorded, episodes["setup"].steps,
                                    args.save_states_every,
                                    before_switch=args.save_states_before_switch)
    print(f"wrote {start_states.save(args.save_states, snapshots)} ({len(snapshots.qpos)} start "
          "states of the setup policy)")
  report = {**rows, **settings}
  if args.record:   # one key per protocol: start reading, heading hold, a target not the run's
    hold_cfg = actuation.heading_hold_of(env.config)
    held = actuation.heading_hold_on(hold_cfg)
    other_target = paths.locate(target).resolve() != paths.locate(cfg["target_checkpoint"]).resolve()
    checkpoints.record(checkpoint, f"evaluation_single_{start_x_from}_start"
                       + ("_heading_hold" + lateral_suffix(hold_cfg.get("lateral", 0.0)) if held else "")
                       + (f"_target_{pathlib.Path(target).name}" if other_target else "")
                       + ("_native_c" if args.backend == "c" else ""), report)
  if args.json:
    import json
    print(json.dumps(report))
  return 0


if __name__ == "__main__":
  import os   # before jax: a program loaded back from the compilation cache logs a spurious XLA:CPU
  os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")   # "machine type" error per load; fatal only
  from mjx_setup import cli
  sys.exit(cli.run(main))
