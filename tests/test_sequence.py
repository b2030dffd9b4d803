"""The sequence evaluation on the shipped policies: who serves each artifact, one short jitted row,
its bookkeeping, and bad input."""
import jax
import numpy as np
import pytest

from mjx_setup import artifacts
from mjx_setup.evaluation import sequence
from mjx_setup.policies import system_rollout
from mjx_setup.sim import rollouts
from mjx_setup.sim import terrain as T

# 32 runs over 12 s, up to their second artifact: those that fail on the way end early, the others
# run on. The packing level comes from the unpacked row's own count of running runs, so the packed
# row packs once whatever share the shipped policies win.
EPISODES, HORIZON = 32, 720


@pytest.fixture(scope="module")
def with_setup_row():
  setup, env, serving = sequence.load(artifacts.NAMES, with_setup=True)
  setup = setup._replace(sampled=())   # the mean of every role: packing then changes nothing
  rollout = lambda: system_rollout.make_rollout(env, setup.apply_fn, setup.distribution, EPISODES, HORIZON,
                                        setup.sampled, table=setup.table)
  levels, share = rollouts.BATCH_LEVELS, rollouts.PACK_SHARE
  running = []   # (steps done, runs still running) after each chunk of the unpacked row
  try:
    rollouts.BATCH_LEVELS = (10 ** 6,)   # no level below the batch: one batch throughout
    whole = rollout()(setup.policies, jax.random.PRNGKey(5),
                      progress=lambda done, _, n: running.append((done, n)))
    # The fewest still running before the last chunk, and the picture's candidates: the packed
    # row packs into that level once, after the first chunk with that few running.
    packed_after, fewest = min(running[:-1], key=lambda r: (r[1], r[0]))
    level = fewest + rollouts.SHOWN_CANDIDATES
    assert level < EPISODES, f"too few runs ended early to pack: {running}"
    rollouts.BATCH_LEVELS, rollouts.PACK_SHARE = (level,), 1.0
    packed = rollout()
    first = packed(setup.policies, jax.random.PRNGKey(5))
  finally:
    rollouts.BATCH_LEVELS, rollouts.PACK_SHARE = levels, share
  return setup, env, serving, first, whole, packed, level, packed_after


def test_each_artifact_is_served_by_its_own_policies_or_named_as_a_fallback(with_setup_row):
  setup, env, serving = with_setup_row[:3]
  table = setup.table
  assert table.artifacts == artifacts.NAMES and env.slots == len(artifacts.NAMES)
  for pair, name in enumerate(table.artifacts):
    has = serving[name].target is not None
    assert table.engages[pair] == has
    assert table.hands_back[pair] == artifacts.get(name).hands_back
    # A fallback's roles are the walk's entry; an artifact with policies has two entries of its own.
    entries = table.entry[1 + 2 * pair: 3 + 2 * pair]
    assert (entries == (0, 0)) == (not has)
    assert serving[name].label() == ("setup -> target" if serving[name].setup else
                                     "target (no setup policy)" if has else "walk (no policy of its own)")
  assert serving["jump"].setup and serving["jump"].target.endswith("target_jump/frozen")
  stacked = jax.tree.leaves(setup.policies.params)[0].shape[0]
  assert stacked == 1 + 2 * sum(table.engages)
  # Without setup policies the same targets act, each straight from detection.
  _, _, plain = sequence.load(artifacts.NAMES, with_setup=False)
  assert {n: s.target for n, s in plain.items()} == {n: s.target for n, s in serving.items()}
  assert all(s.setup is None for s in plain.values())


def test_packing_the_running_episodes_keeps_every_outcome(with_setup_row):
  _, _, _, (packed, packed_switches), (whole, whole_switches), rollout, level, packed_after = with_setup_row
  assert rollout.timing["compile_seconds"] > 0.0
  assert rollout.timing["batch_sizes"] == [EPISODES, level]   # it did pack, once
  # Runs that ended before the packing are the same to the bit: their outcomes were scattered back.
  before = whole.steps <= packed_after
  assert before.sum() == EPISODES - (level - rollouts.SHOWN_CANDIDATES)
  for field in ("success", "fell", "steps", "end_x", "end_y", "max_x", "distance"):
    np.testing.assert_array_equal(getattr(packed, field)[before], getattr(whole, field)[before],
                                  err_msg=field)
  np.testing.assert_array_equal(packed_switches["targeted"][before], whole_switches["targeted"][before])
  # The packed ones ran in a smaller batch, whose XLA kernels may round differently (4 of 400
  # five-artifact runs ended a few steps apart, bench/sequence_eval.py): close, not bit-equal.
  after = ~before
  assert np.abs(packed.steps[after] - whole.steps[after]).max() <= 10
  assert (packed.success == whole.success).mean() >= 0.9


def test_a_row_counts_every_run_once(with_setup_row):
  setup, env, serving, (episodes, switches) = with_setup_row[:4]
  result = sequence.summarise(episodes, switches, serving, env.grid)
  failed = EPISODES - int(episodes.success.sum())
  assert sum(result["failures"].values()) == failed
  # Each run's terrain holds the five artifacts once, shuffled, and it starts before the first.
  assert episodes.artifact_types.shape == (EPISODES, 5)
  assert np.all(np.sort(episodes.artifact_types, axis=1) == np.sort(T.ARTIFACT_TYPES))
  np.testing.assert_allclose(episodes.artifact_starts[:, 0] - episodes.start_x, sequence.START_BEFORE,
                             atol=1e-5)
  # A target acts only on an artifact with policies, and only on one a run reached.
  for name, roles in result["roles"].items():
    assert 0 <= roles["target_acted"] <= roles["reached"] <= EPISODES
    if serving[name].target is None:
      assert roles["target_acted"] == 0
  # By what came before: every run meets each artifact once, after the start or one other artifact.
  for name, before in result["by_predecessor"].items():
    assert name not in before and set(before) <= {"start", *serving}
    assert sum(r for r, _ in before.values()) == result["roles"][name]["reached"]
    assert sum(f for _, f in before.values()) == result["failures"][name]
  assert sum(before["start"][0] for before in result["by_predecessor"].values()) <= EPISODES
  assert episodes.steps.max() <= HORIZON


def test_a_heading_hold_on_every_gait_role_is_set_and_labelled(with_setup_row):
  _, env, serving, (episodes, switches) = with_setup_row[:4]
  _, held, _ = sequence.load(artifacts.NAMES, with_setup=False, heading_hold=(0.2, 0.1),
                             heading_hold_roles="gait")
  assert held.config.heading_hold.to_dict() == dict(stance=0.2, swing=0.1, lateral=0.0,
                                                    from_handback=True, roles="gait")
  assert env.config.heading_hold.stance == 0.0   # off unless asked
  result = {"artifacts": list(artifacts.NAMES), "runs": EPISODES, "seed": 5}
  for row in sequence.ROWS:
    result[row] = sequence.summarise(episodes, switches, serving, env.grid)
  assert "heading hold" not in sequence.markdown(result)
  for row in sequence.ROWS:
    result[row].update(heading_hold=[0.2, 0.1], heading_hold_roles="gait")
  assert ("heading hold 0.2 / 0.1 on every policy on the walking gait: not in the paper"
          in sequence.markdown(result).splitlines()[0])
  for row in sequence.ROWS:
    result[row].update(heading_hold=[0.2, 0.1, 0.5])
  assert ("heading hold 0.2 / 0.1, lateral 0.5 rad/m on every policy on the walking gait"
          in sequence.markdown(result).splitlines()[0])


def test_a_start_spread_replaces_the_papers_and_is_labelled(with_setup_row):
  _, env, serving, (episodes, switches) = with_setup_row[:4]
  assert (env.config.start_y, env.config.start_yaw) == (0.6, 0.3)   # the paper's, unless asked
  _, straight, _ = sequence.load(artifacts.NAMES, with_setup=False, start_spread=(0.0, 0.1))
  assert (straight.config.start_y, straight.config.start_yaw) == (0.0, 0.1)
  result = {"artifacts": list(artifacts.NAMES), "runs": EPISODES, "seed": 5,
            "with_setup": sequence.summarise(episodes, switches, serving, env.grid),
            "start": "3.0 m before the first artifact, side +-0 m, heading +-0.1 rad"}
  assert sequence.markdown(result).splitlines()[-1] == f"Start: {result['start']}."


def test_a_wider_field_reaches_the_model_and_is_labelled(with_setup_row):
  _, env, serving, (episodes, switches) = with_setup_row[:4]
  assert env.grid.width == 5.0 and env.grid == T.SEQUENCE_GRID   # unless asked
  _, wide, _ = sequence.load(artifacts.NAMES, with_setup=False, field_width=12.0)
  assert wide.grid.width == 12.0 and wide.grid.length == env.grid.length
  hfield = wide.mj_model.hfield_size[0]
  assert (wide.mj_model.hfield_nrow[0], hfield[1]) == (241, 6.0)   # the MuJoCo field, +-6 m
  terrain = T.make_sequence(jax.random.PRNGKey(0), 1.0, wide.grid)
  assert terrain.heights.shape == (241, env.grid.ncol)
  result = {"artifacts": list(artifacts.NAMES), "runs": EPISODES, "seed": 5, "field_width": 12.0,
            "with_setup": sequence.summarise(episodes, switches, serving, env.grid), "start": "x"}
  assert sequence.markdown(result).splitlines()[-2:] == [
      "Start: x.", "Field: 12 m wide (the paper gives no width)."]


def test_a_one_row_table_names_only_that_row(with_setup_row, tmp_path):
  _, env, serving, (episodes, switches) = with_setup_row[:4]
  result = {"artifacts": list(artifacts.NAMES), "runs": EPISODES, "seed": 5,
            "with_setup": sequence.summarise(episodes, switches, serving, env.grid)}
  assert sequence.ran(result) == ("with_setup",)
  table = sequence.markdown(result)
  assert "| With Setup Policies |" in table and "Without Setup Policies" not in table
  written = sequence.write(tmp_path, result, episodes, env.grid)
  assert written["png"].stat().st_size > 0 and "With Setup" in written["md"].read_text()
  assert sequence.check_rows(["with_setup", "without_setup"]) == sequence.ROWS   # the table's order
  with pytest.raises(ValueError, match="unknown row 'setup' in --rows"):
    sequence.check_rows(["setup"])
  with pytest.raises(ValueError, match="distinct rows"):
    sequence.check_rows(["with_setup", "with_setup"])


def test_zones_reach_from_detection_to_past_the_end_and_do_not_overlap():
  starts = np.array([[3.0, 9.0, 15.0]])
  ends = np.array([[6.7, 9.3, 17.0]])
  ep = type("E", (), dict(artifact_types=np.array([[4, 1, 2]]), artifact_starts=starts,
                          artifact_ends=ends))
  lo, hi = sequence.zones(ep)
  np.testing.assert_allclose(lo, starts - artifacts.DETECTION_DISTANCE)
  np.testing.assert_allclose(hi, [[7.5, 10.3, 18.0]])   # the stairs' zone stops at the jump's


def test_the_paper_tables_are_matched_by_artifact_set():
  assert sequence.key_set(artifacts.NAMES) == "all"
  assert sequence.key_set([n for n in artifacts.NAMES if n != "jump"]) == "without_jump"
  assert sequence.paper_failures(artifacts.NAMES)["without_setup"]["jump"] == 782
  assert sequence.paper_failures(["gaps", "hurdles", "stairs", "stones"])["with_setup"]["stones"] == 90


def test_bad_sequence_input_is_one_line_naming_it(capsys):
  import eval as eval_cli
  from mjx_setup import cli
  with pytest.raises(ValueError, match="unknown artifact 'tau'"):
    sequence.check_names(["jump", "tau"])
  with pytest.raises(ValueError, match="distinct artifacts"):
    sequence.check_names(["jump", "jump"])
  assert cli.run(lambda: eval_cli.main(["sequence", "--without", "ramps"])) == 2
  assert "unknown artifact 'ramps' in --without" in capsys.readouterr().err
  for width in ("0", "12.03"):
    assert cli.run(lambda: eval_cli.main(["sequence", "--field-width", width])) == 2
    assert f"--field-width must be a positive multiple of the heightfield's 0.05 m cells, got {width}" in (
        capsys.readouterr().err)
  assert cli.run(lambda: eval_cli.main(["single", "--terrain", "jump", "--field-width", "12"])) == 2
  assert "--field-width goes with sequence, not single" in capsys.readouterr().err
  assert cli.run(lambda: eval_cli.main(["single", "--without", "jump"])) == 2
  assert "--without goes with sequence" in capsys.readouterr().err
  assert cli.run(lambda: eval_cli.main(["target", "--rows", "with_setup"])) == 2
  assert "--rows goes with sequence, not target" in capsys.readouterr().err
  assert cli.run(lambda: eval_cli.main(["sequence", "--heading-hold-roles", "gait"])) == 2
  assert "--heading-hold-roles goes with sequence and --heading-hold" in capsys.readouterr().err
  assert cli.run(lambda: eval_cli.main(["sequence", "--heading-hold", "0.2", "0.2", "--heading-hold-roles",
                                        "gait", "--backend", "c"])) == 2
  assert "--heading-hold-roles gait is built for --backend mjx" in capsys.readouterr().err
  assert cli.run(lambda: eval_cli.main(["sequence", "--episodes", "0"])) == 2
  assert "--episodes must be >= 1, got 0" in capsys.readouterr().err
  assert cli.run(lambda: eval_cli.main(["sequence", "--start-spread", "0.6", "-0.1"])) == 2
  assert "--start-spread must be >= 0 (m, rad), got 0.6 -0.1" in capsys.readouterr().err
  assert cli.run(lambda: eval_cli.main(["single", "--start-spread", "0", "0"])) == 2
  assert "--start-spread goes with sequence, not single" in capsys.readouterr().err
  with pytest.raises(ValueError, match="unknown artifact 'ramps' in config.sequence_artifacts"):
    sequence.env_lib.make(terrain="sequence", sequence_artifacts=("jump", "ramps"))
