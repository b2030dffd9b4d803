"""Bad input to every command line (train.py, eval.py, the export and replay modules) is one line
naming the bad value, exit status 2, never a traceback. Each case is its own subprocess, as are
the check that --host-devices' split of the CPU gives devices a pmap runs on and the config a
resumed run takes."""
import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.parametrize("args, message", [
    (["train.py", "walk", "--config", "no/such.json"], "config file not found: no/such.json"),
    (["train.py", "target", "--terrain", "flat"], "no target policy for terrain 'flat'"),
    (["train.py", "target"], "target needs --terrain"),
    (["eval.py", "target", "--terrain", "jump", "--value-check"], "--value-check needs --walk-checkpoint"),
    (["eval.py", "walk", "--checkpoint", "no/such/dir"], "no checkpoint at no/such/dir"),
    (["eval.py", "target", "--terrain", "jump", "--assist", "1.5"], "--assist must be in [0, 1], got 1.5"),
    (["eval.py", "walk", "--heading-hold", "0.2", "0.2"],
     "--heading-hold goes with target, single or sequence, not walk"),
    (["eval.py", "target", "--terrain", "jump", "--heading-hold", "0.2", "0.2", "--walk-checkpoint",
      "assets/policies/walk/best"], "--heading-hold with target steers the target policy alone"),
    (["eval.py", "target", "--terrain", "jump", "--heading-hold", "-0.1", "0"],
     "heading_hold.stance must be >= 0 (rad per rad), got -0.1"),
    (["eval.py", "walk", "--start-x-from", "feet"], "--start-x-from goes with single, not walk"),
    (["train.py", "walk", "--heading-hold", "0.2", "0.2"], "--heading-hold applies to target and setup"),
    (["train.py", "target", "--terrain", "hurdles", "--heading-hold", "0", "-0.2", "--print-config"],
     "heading_hold.swing must be >= 0 (rad per rad), got -0.2"),
    (["train.py", "setup", "--terrain", "jump", "--heading-hold", "-0.1", "0", "--print-config"],
     "heading_hold must be (stance, swing[, lateral]) gains >= 0, got (-0.1, 0.0)"),
    (["train.py", "target", "--terrain", "hurdles", "--heading-hold-lateral", "0.5", "--print-config"],
     "--heading-hold-lateral goes with --heading-hold"),
    (["train.py", "target", "--terrain", "hurdles", "--heading-hold", "0.2", "0.2",
      "--heading-hold-lateral", "-1", "--print-config"], "--heading-hold-lateral must be >= 0 (rad per m), got -1.0"),
    (["-m", "mjx_setup.policies.export", "--checkpoint", "no/such/dir", "--out", "/tmp/x"],
     "no checkpoint at no/such/dir"),
    (["-m", "mjx_setup.evaluation.replay", "--policy", "no/such.npz"], "exported policy not found: no/such.npz"),
    (["eval.py", "single", "--terrain", "flat"], "unknown terrain 'flat' for single"),
    (["eval.py", "export", "--backend", "c"], "--backend c is built for walk, target, single and sequence, not for export"),
    (["eval.py", "walk", "--c-solver", "model"], "--c-solver goes with --backend c, not --backend mjx"),
    (["eval.py", "sequence", "--without", "ramps"], "unknown artifact 'ramps' in --without"),
    (["eval.py", "sequence", "--setup-checkpoints", "stones"],
     "--setup-checkpoints takes ARTIFACT=CHECKPOINT items, got 'stones'"),
    (["eval.py", "sequence", "--without", "jump", "--setup-checkpoints", "jump=x"],
     "--setup-checkpoints names 'jump', not an artifact of this sequence"),
    (["eval.py", "sequence", "--setup-checkpoints", "stones=assets/policies/setup_gaps/best"],
     "holds a setup policy for 'gaps', not a setup policy for 'stones'"),
    (["eval.py", "sequence", "--save-states", "states"],
     "--save-states with sequence records the MJX With Setup row alone: pass --rows with_setup"),
    (["eval.py", "sequence", "--backend", "c", "--strip", "s.png"],
     "--strip does not go with --backend c (the C replay keeps no trajectory)"),
    (["train.py", "walk", "--run-dir", "assets/policies/walk"],
     "assets/policies/walk already holds a run (latest, best, config.json); pass --resume"),
    (["train.py", "walk", "--resume", "--run-dir", "no/such/run"], "nothing to resume in no/such/run"),
    (["train.py", "target", "--terrain", "jump", "--init-from", "no/such/ckpt", "--run-dir", "/tmp/none"],
     "no checkpoint at no/such/ckpt"),
    (["train.py", "setup", "--terrain", "jump", "--init-from", "x"], "--init-from applies to walk and target"),
    (["train.py", "walk", "--host-devices", "0"], "--host-devices must be in [1, "),
    (["train.py", "setup", "--terrain", "jump", "--host-devices", "2"],
     "--host-devices applies to walk and target"),
    pytest.param(["train.py", "target", "--terrain", "gaps", "--host-devices", "2", "--num-envs", "255",
                  "--run-dir", "/tmp/mjx_setup_no_such_run"],
                 "ppo.num_envs=255 is not a multiple of the 2 JAX devices",
                 marks=pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="needs 2 CPU cores")),
])
def test_cli_bad_input_is_one_line_not_a_traceback(args, message):
  done = subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True)
  assert done.returncode == 2
  assert message in done.stderr and "Traceback" not in done.stderr


def test_an_interrupted_command_ends_in_one_line(capsys):
  from mjx_setup import cli

  def interrupted():
    raise KeyboardInterrupt
  assert cli.run(interrupted) == 130
  err = capsys.readouterr().err
  assert err.startswith("interrupted:") and err.count("\n") == 1


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="needs 2 CPU cores")
def test_host_devices_split_the_cpu_into_devices_that_pmap_runs_on():
  code = ("from mjx_setup import cli; cli.use_host_devices(2); import jax, jax.numpy as jnp; "
          "print(jax.device_count(), jax.pmap(lambda x: x.sum())(jnp.arange(6.0).reshape(2, 3)).tolist())")
  done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
  assert done.returncode == 0, done.stderr[-2000:]
  assert done.stdout.split("\n")[-2] == "2 [3.0, 12.0]"


def test_a_resumed_run_takes_its_own_config_unless_one_is_given(tmp_path):
  saved = json.loads(subprocess.run(
      [sys.executable, "train.py", "target", "--terrain", "hurdles", "--heading-hold", "0.2", "0.2",
       "--num-evals", "7", "--print-config"], cwd=ROOT, capture_output=True, text=True, check=True).stdout)
  (tmp_path / "config.json").write_text(json.dumps(saved))

  def printed(*flags):
    done = subprocess.run([sys.executable, "train.py", "target", "--terrain", "hurdles", "--run-dir",
                           str(tmp_path), "--print-config", *flags], cwd=ROOT, capture_output=True,
                          text=True, check=True)
    return json.loads(done.stdout)
  resumed = printed("--resume")
  assert resumed == saved and resumed["env"]["heading_hold"]["stance"] == 0.2
  assert printed()["env"]["heading_hold"] != saved["env"]["heading_hold"]   # a new run: the defaults
  given = tmp_path / "given.json"
  given.write_text(json.dumps({"ppo": {"num_evals": 3}}))
  assert printed("--resume", "--config", str(given))["ppo"]["num_evals"] == 3


def test_a_resumed_setup_run_takes_its_own_config(tmp_path):
  setup = [sys.executable, "train.py", "setup", "--terrain", "jump", "--print-config"]
  saved = json.loads(subprocess.run([*setup, "--heading-hold", "0.2", "0.2"], cwd=ROOT,
                                    capture_output=True, text=True, check=True).stdout)
  (tmp_path / "config.json").write_text(json.dumps(saved))
  done = subprocess.run([*setup, "--run-dir", str(tmp_path), "--resume"], cwd=ROOT,
                        capture_output=True, text=True, check=True)
  assert json.loads(done.stdout) == saved
