"""Shared by the CLIs: bad input is reported as one line naming it, not a traceback."""
from __future__ import annotations

import json
import sys
from typing import Callable


def run(main: Callable[[], int]) -> int:
  try:
    return main()
  except (ValueError, FileNotFoundError, FileExistsError) as e:  # CheckpointError is a ValueError
    print(f"error: {e}", file=sys.stderr)
    return 2


def report(label: str, result: dict, checkpoint, record_key: str, record: bool, as_json: bool) -> None:
  """Prints an evaluation summary (`result` from Episodes.summary plus horizon); optionally stores
  `result` in the checkpoint's manifest under `record_key`; with `as_json` ends with it as JSON."""
  reference = f" (reference {result['reference_speed']:.2f})" if "reference_speed" in result else ""
  print(f"{label}: Success {result['success']:.1f}%  Distance {result['distance']:.1f}%  mean speed "
        f"{result['mean_speed']:.2f} m/s{reference}  ({result['episodes']} episodes, "
        f"{result['horizon']} steps)")
  if record:
    from mjx_setup import checkpoints
    checkpoints.record(checkpoint, record_key, result)
  if as_json:
    print(json.dumps(result))
