"""Export a trained policy (normaliser + policy network) to plain NumPy `.npz` and to ONNX.

Both compute the deterministic action of `networks.StateDepthMLP` + Brax's tanh-Gaussian head:

  s = (state - mean) / std                       Brax's running mean/std of the "state" key
  d = 2 * avgpool(depth, pool) - 1, flattened    depth pixels in [0, 1]
  f = swish(d @ W_depth + b_depth)
  h = [s, f], then swish(h @ W_i + b_i) for every hidden layer, h @ W_out + b_out last
  action = tanh(h[:, :action_size])              the mode of the tanh-Gaussian

    python -m mjx_setup.policies.export --checkpoint assets/policies/walk/best --out exported/walk

writes policy.npz (weights and metadata) and policy.onnx (inputs "state" (N, 51) and "depth"
(N, 48, 48, 1), output "action" (N, action_size)). `NumpyPolicy` runs the .npz with NumPy alone.
action_size is 12 (the motors) for walk and target policies; a setup policy trained with
`gait_control` has a 13th, its gait amplitude, and its switch logit tau_phi is not exported.
"""
from __future__ import annotations

import argparse
import pathlib

import numpy as np

from mjx_setup import paths
from mjx_setup.policies import networks

NPZ, ONNX = "policy.npz", "policy.onnx"


def policy_arrays(normalizer, policy_params, depth_pool: int) -> dict:
  """The flat arrays of a policy: normaliser, depth encoder, then the MLP layers in order."""
  p = policy_params["params"]
  layers = p["MLP_0"]
  names = networks.layer_names(policy_params)
  arrays = dict(state_mean=np.asarray(normalizer.mean["state"], np.float32),
                state_std=np.asarray(normalizer.std["state"], np.float32),
                depth_kernel=np.asarray(p["depth_encoder"]["kernel"], np.float32),
                depth_bias=np.asarray(p["depth_encoder"]["bias"], np.float32),
                # tanh-Gaussian head: the last layer gives (loc, scale) per action, and a setup
                # policy one more output after them, its switch logit tau_phi
                action_size=np.int64(layers[names[-1]]["kernel"].shape[1] // 2),
                switch_logit=np.int64(layers[names[-1]]["kernel"].shape[1] % 2),
                depth_pool=np.int64(depth_pool),
                num_layers=np.int64(len(names)))
  for i, name in enumerate(names):
    arrays[f"kernel_{i}"] = np.asarray(layers[name]["kernel"], np.float32)
    arrays[f"bias_{i}"] = np.asarray(layers[name]["bias"], np.float32)
  return arrays


def _swish(x):
  return x * (0.5 + 0.5 * np.tanh(0.5 * x))   # x * sigmoid(x), without exp's overflow


class NumpyPolicy:
  """The exported policy in NumPy: `policy(state (N, 51), depth (N, 48, 48, 1)) -> (N, action_size)`."""

  def __init__(self, path):
    path = paths.locate(path)
    if not path.is_file():
      raise FileNotFoundError(f"exported policy not found: {path}")
    with np.load(path) as f:
      self.a = {k: f[k] for k in f.files}

  @classmethod
  def from_arrays(cls, arrays: dict) -> "NumpyPolicy":
    """The policy of `policy_arrays` (what policy.npz holds), in memory."""
    policy = cls.__new__(cls)
    policy.a = arrays
    return policy

  @classmethod
  def from_checkpoint(cls, checkpoint) -> "NumpyPolicy":
    """The policy of a training checkpoint, exported in memory."""
    from mjx_setup.policies import saved
    params, cfg, _ = saved.load_params(checkpoint)
    return cls.from_arrays(policy_arrays(params[0], params[1], int(cfg.ppo.depth_pool)))

  def __call__(self, state, depth):
    """The deterministic action (the mode of the tanh-Gaussian)."""
    return np.tanh(self._outputs(state, depth)[:, :int(self.a["action_size"])])

  def switch_logit(self, state, depth):
    """A setup policy's switch logit tau_phi (it switches where it is > 0, or sampled)."""
    if not int(self.a.get("switch_logit", 0)):
      raise ValueError("this policy has no switch output (only a setup policy does)")
    return self._outputs(state, depth)[:, -1]

  def _outputs(self, state, depth):
    a = self.a
    state = np.asarray(state, np.float32)
    depth = np.asarray(depth, np.float32)
    n, h, w = depth.shape[0], depth.shape[1], depth.shape[2]
    p = int(a["depth_pool"])
    pooled = depth[..., 0].reshape(n, h // p, p, w // p, p).mean(axis=(2, 4)).reshape(n, -1)
    x = np.concatenate([(state - a["state_mean"]) / a["state_std"],
                        _swish((2.0 * pooled - 1.0) @ a["depth_kernel"] + a["depth_bias"])], axis=-1)
    layers = int(a["num_layers"])
    for i in range(layers):
      x = x @ a[f"kernel_{i}"] + a[f"bias_{i}"]
      if i < layers - 1:
        x = _swish(x)
    return x


def to_onnx(arrays: dict, depth_shape=(48, 48, 1)):
  """An onnx.ModelProto computing the same function as NumpyPolicy."""
  import onnx
  from onnx import TensorProto, helper, numpy_helper

  inits, nodes = [], []

  def const(name, value):
    inits.append(numpy_helper.from_array(np.asarray(value), name))
    return name

  def node(op, inputs, name, **attrs):
    nodes.append(helper.make_node(op, inputs, [name], name=name, **attrs))
    return name

  def swish(x, name):
    return node("Mul", [x, node("Sigmoid", [x], f"{name}_sigmoid")], name)

  p = int(arrays["depth_pool"])
  s = node("Div", [node("Sub", ["state", const("state_mean", arrays["state_mean"])], "state_centred"),
                   const("state_std", arrays["state_std"])], "state_normalised")
  d = node("Transpose", ["depth"], "depth_nchw", perm=[0, 3, 1, 2])
  d = node("AveragePool", [d], "depth_pooled", kernel_shape=[p, p], strides=[p, p])
  d = node("Flatten", [d], "depth_flat", axis=1)
  d = node("Sub", [node("Mul", [d, const("two", np.float32(2.0))], "depth_x2"),
                   const("one", np.float32(1.0))], "depth_centred")
  f = swish(node("Gemm", [d, const("depth_kernel", arrays["depth_kernel"]),
                          const("depth_bias", arrays["depth_bias"])], "depth_dense"), "depth_features")
  x = node("Concat", [s, f], "features", axis=1)
  layers = int(arrays["num_layers"])
  for i in range(layers):
    x = node("Gemm", [x, const(f"kernel_{i}", arrays[f"kernel_{i}"]),
                      const(f"bias_{i}", arrays[f"bias_{i}"])], f"dense_{i}")
    if i < layers - 1:
      x = swish(x, f"hidden_{i}")
  n = int(arrays["action_size"])
  loc = node("Slice", [x, const("starts", np.array([0], np.int64)), const("ends", np.array([n], np.int64)),
                       const("axes", np.array([1], np.int64))], "loc")
  node("Tanh", [loc], "action")
  outputs = [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["N", n])]
  if int(arrays.get("switch_logit", 0)):
    width = arrays[f"kernel_{layers - 1}"].shape[1]
    node("Squeeze", [node("Slice", [x, const("switch_start", np.array([width - 1], np.int64)),
                                    const("switch_end", np.array([width], np.int64)),
                                    const("switch_axis", np.array([1], np.int64))], "switch_column"),
                     const("squeeze_axis", np.array([1], np.int64))], "switch_logit")
    outputs.append(helper.make_tensor_value_info("switch_logit", TensorProto.FLOAT, ["N"]))
  graph = helper.make_graph(
      nodes, "mjx_setup_policy",
      [helper.make_tensor_value_info("state", TensorProto.FLOAT, ["N", arrays["state_mean"].shape[0]]),
       helper.make_tensor_value_info("depth", TensorProto.FLOAT, ["N", *depth_shape])],
      outputs, initializer=inits)
  model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)],
                            producer_name="mjx_setup")
  onnx.checker.check_model(model)
  return model


def export(checkpoint, out) -> dict:
  """Writes policy.npz and policy.onnx for a training checkpoint; returns their paths."""
  import onnx

  arrays = NumpyPolicy.from_checkpoint(checkpoint).a
  out = pathlib.Path(out)
  out.mkdir(parents=True, exist_ok=True)
  np.savez(out / NPZ, **arrays)
  onnx.save(to_onnx(arrays), str(out / ONNX))
  return {"npz": str(out / NPZ), "onnx": str(out / ONNX)}


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--checkpoint", required=True, help="a checkpoint directory (e.g. assets/policies/walk/best)")
  p.add_argument("--out", required=True, help="directory for policy.npz and policy.onnx")
  args = p.parse_args(argv)
  for kind, path in export(args.checkpoint, args.out).items():
    print(f"wrote {kind}: {path}")
  return 0


if __name__ == "__main__":
  import sys
  from mjx_setup import cli
  sys.exit(cli.run(main))


SYSTEM = "system.json"


def export_system(setup_checkpoint, out, walk_checkpoint=None, target_checkpoint=None,
                  check_batch: int = 32, seed: int = 0) -> dict:
  """Every role of a switching system, as the controller stacks them: one policy.npz and
  policy.onnx per role (actions and switch logit; walk's and target's is the constant "never
  switch" the controller pads them with), each checked against the JAX network on `check_batch`
  random observations with NumPy and onnxruntime, and system.json: the role table, the switch and
  hand-back rules, the action law and the env the system runs in. Returns the summary written
  there ("check": max |difference| per role and output)."""
  import json

  import jax
  import onnx
  import onnxruntime as ort
  from mjx_setup import artifacts
  from mjx_setup.policies import checkpoints
  from mjx_setup.policies import controller
  from mjx_setup.policies import saved
  from mjx_setup.policies import setup as setup_lib
  from mjx_setup.sim import env as env_lib
  from mjx_setup.sim import env_config as env_config_lib

  manifest = checkpoints.read_manifest(setup_checkpoint)
  cfg = manifest.get("config", {})
  if cfg.get("kind") != "setup":
    raise ValueError(f"{setup_checkpoint} holds a {cfg.get('kind', 'walk')} policy, not a setup policy")
  walk = str(walk_checkpoint or cfg["walk_checkpoint"])
  target = str(target_checkpoint or checkpoints.frozen_target(setup_checkpoint))
  setup, env = setup_lib.load(walk, target, setup_checkpoint)
  depth_pool = int(saved.checkpoint_config(walk).ppo.depth_pool)   # the roles share the networks
  k_state, k_depth = jax.random.split(jax.random.PRNGKey(seed))
  obs = {networks.STATE_KEY: 2.0 * jax.random.normal(k_state, (check_batch,) + env.observation_size[networks.STATE_KEY]),
         networks.DEPTH_KEY: jax.random.uniform(k_depth, (check_batch,) + env.observation_size[networks.DEPTH_KEY])}
  outputs = np.asarray(controller.role_outputs(setup.apply_fn, setup.policies, obs))
  state, depth = np.asarray(obs[networks.STATE_KEY]), np.asarray(obs[networks.DEPTH_KEY])
  out = pathlib.Path(out)
  names = {controller.DEFAULT: "walk", controller.SETUP: f"setup_{cfg['terrain']}",
           controller.TARGET: f"target_{cfg['terrain']}"}
  sources = {controller.DEFAULT: walk, controller.SETUP: str(setup_checkpoint),
             controller.TARGET: target}
  roles, check = {}, {}
  for role, name in names.items():
    normalizer, params = jax.tree.map(lambda x: x[role], tuple(setup.policies))
    arrays = policy_arrays(normalizer, params, depth_pool)
    (out / name).mkdir(parents=True, exist_ok=True)
    np.savez(out / name / NPZ, **arrays)
    onnx.save(to_onnx(arrays), str(out / name / ONNX))
    policy = NumpyPolicy.from_arrays(arrays)
    want_action = np.tanh(outputs[role][:, :int(arrays["action_size"])])
    want_logit = outputs[role][:, -1]
    session = ort.InferenceSession(str(out / name / ONNX), providers=["CPUExecutionProvider"])
    onnx_action, onnx_logit = session.run(["action", "switch_logit"], {"state": state, "depth": depth})
    check[name] = {
        "numpy_action": float(np.abs(policy(state, depth) - want_action).max()),
        "numpy_switch_logit": float(np.abs(policy.switch_logit(state, depth) - want_logit).max()),
        "onnx_action": float(np.abs(onnx_action - want_action).max()),
        "onnx_switch_logit": float(np.abs(onnx_logit - want_logit).max())}
    roles[name] = {"role": controller.ROLES[role], "index": role, "checkpoint": sources[role],
                   "files": {"npz": f"{name}/{NPZ}", "onnx": f"{name}/{ONNX}"},
                   "action_size": int(arrays["action_size"])}
  artifact = artifacts.get(cfg["terrain"])
  distance = env.config.detection_distance or artifact.detection_distance
  summary = {
      "roles": roles,
      "artifact": cfg["terrain"],
      "rules": {
          "walk -> setup": f"the oracle detects the artifact within {distance} m",
          "setup -> target": "the setup policy's switch fires: sigmoid(switch_logit) sampled per "
                             "step (the shipped evaluation), or switch_logit > 0 (its mean)",
          "target -> walk": "tau_theta (every sole sphere past the artifact, both feet in contact) "
                            f"once the target's motion phase has reached {artifact.handback_phase}",
          "selection": "one role acts per step; the others' outputs are discarded"},
      "action_law": {
          "actuation": env.config.actuation.to_dict(),
          "walk_and_setup_motion": env.config.reference.to_dict(),
          "target_motions": {n: r.to_dict() for n, r in env.config.target_references.items()},
          "target_motion_restarts_at_the_switch": {
              n: env_lib.own_clock(r) for n, r in env.config.target_references.items()},
          "heading_hold": env.config.heading_hold.to_dict(),
          # (stance, swing, lateral) of the hold each target was trained under, steering it while
          # it acts (zeros: none; actuation.heading_held)
          "target_heading_holds": {n: list(g) for n, g in
                                   (env.config.get("target_holds", None) or {}).items()}},
      "observation": {"state": list(env.observation_size[networks.STATE_KEY]),
                      "depth": list(env.observation_size[networks.DEPTH_KEY]),
                      "camera": env.config.camera.to_dict(),
                      "depth_every_physics_steps": env_config_lib.DEPTH_EVERY},
      "physics": {"substeps": int(env.config.substeps), "timestep_s": env_config_lib.PHYSICS_DT},
      "env": env.config.to_dict(),
      "check": check,
  }
  (out / SYSTEM).write_text(json.dumps(summary, indent=2, default=str))
  return summary
