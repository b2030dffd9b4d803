"""Shared by the CLIs: bad input is reported as one line naming it, not a traceback."""
from __future__ import annotations

import sys
from typing import Callable


def run(main: Callable[[], int]) -> int:
  from mjx_setup.checkpoints import CheckpointError
  try:
    return main()
  except (ValueError, FileNotFoundError, FileExistsError, CheckpointError) as e:
    print(f"error: {e}", file=sys.stderr)
    return 2
