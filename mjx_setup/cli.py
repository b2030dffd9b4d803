"""Shared by the CLIs: bad input is reported as one line naming it, not a traceback."""
from __future__ import annotations

import sys
from typing import Callable


def run(main: Callable[[], int]) -> int:
  try:
    return main()
  except (ValueError, FileNotFoundError, FileExistsError) as e:  # CheckpointError is a ValueError
    print(f"error: {e}", file=sys.stderr)
    return 2
