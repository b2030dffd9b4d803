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

