"""Shared by the CLIs: bad input is reported as one line naming it, not a traceback."""
from __future__ import annotations

import sys
from typing import Callable


def use_compilation_cache() -> str:
  """Keeps compiled XLA programs across runs, one cache per user (MJX_SETUP_JAX_CACHE overrides
  ~/.cache/mjx_setup/jax): a second evaluation skips most of its compile. Returns the directory."""
  import os
  import pathlib
  import jax
  cache = os.environ.get("MJX_SETUP_JAX_CACHE", str(
      pathlib.Path(os.environ.get("XDG_CACHE_HOME", pathlib.Path.home() / ".cache")) / "mjx_setup" / "jax"))
  jax.config.update("jax_compilation_cache_dir", cache)
  jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
  return cache


def use_host_devices(count: int) -> None:
  """Splits the CPU into `count` JAX devices, before JAX starts its backend; Brax's PPO then pmaps
  its envs and batch over them. Whether that pays depends on the host and the loop (on one 2-core
  host 1.36x in the bench and 1.58x in a training run; 1.05x before training's env pooled the depth
  image; docs/simulation.md "Benchmarks"): measure it."""
  import os
  import jax
  cores = os.cpu_count() or 1
  if not 1 <= count <= cores:
    raise ValueError(f"--host-devices must be in [1, {cores}] (this machine's CPU cores), got {count}")
  jax.config.update("jax_num_cpu_devices", count)
  if jax.device_count() != count:   # the backend had started before: the setting came too late
    raise RuntimeError(f"JAX has {jax.device_count()} devices, not the {count} asked for")


def run(main: Callable[[], int]) -> int:
  try:
    return main()
  except (ValueError, FileNotFoundError, FileExistsError) as e:  # CheckpointError is a ValueError
    print(f"error: {e}", file=sys.stderr)
    return 2
  except KeyboardInterrupt:
    # Checkpoint writes are atomic, so a run stopped here keeps its last complete checkpoint.
    print("interrupted: a training run keeps its last checkpoint (--resume continues it)",
          file=sys.stderr)
    return 130

