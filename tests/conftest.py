"""Shared test setup: OSMesa for offscreen rendering, a persistent JAX compilation cache."""
import os

# Before anything imports mujoco: its offscreen renderer picks the GL backend at import.
os.environ.setdefault("MUJOCO_GL", "osmesa")
# XLA logs a spurious "machine type" error for every program loaded from the cache (as the CLIs).
os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")
# Before jax starts its CPU backend: most of the suite's time is XLA compiling functions that then
# run on small batches, and LLVM's optimisation passes are most of a compile. Without them two
# env tests took 41 s instead of 74 s; the programs run slower, the results are the same programs'.
os.environ.setdefault("XLA_FLAGS",
                      "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true")

from mjx_setup import cli  # noqa: E402

# One cache per user, not per clone: a fresh clone, a worktree or CI on the same machine reuses the
# programs an earlier run compiled (the key is the program and the jax/XLA versions and flags).
cli.use_compilation_cache()
