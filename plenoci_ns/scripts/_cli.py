"""What every ``ns-plenoci-*`` command does with an input error: one line on stderr naming the file and the fix,
exit status 2, no Python traceback (``PLENOCI_TRACEBACK=1`` shows it, for bug reports)."""

from __future__ import annotations

import os
import sys
from typing import Any, Callable

#: Exceptions that mean "the input is wrong" (raised with a message that names the file and the fix). Matched by
#: class name along the exception's MRO, so this module imports none of the (heavy) modules that define them.
INPUT_ERRORS = frozenset({
    "DiffInputError", "EvalError", "ScenePairError", "CheckpointError", "RunConfigError", "FeatureBackendError",
    "MaskSourceError", "RegistrationError", "MitsubaUnavailable", "ViewInputError",
    "FileExistsError", "FileNotFoundError", "NotADirectoryError", "IsADirectoryError", "PermissionError",
})


def is_input_error(e: BaseException) -> bool:
    return any(c.__name__ in INPUT_ERRORS for c in type(e).__mro__)


def one_line(e: BaseException) -> str:
    msg = " ".join(str(e).split()) or type(e).__name__
    return msg if not isinstance(e, OSError) or e.filename is None or str(e.filename) in msg else f"{e.filename}: {msg}"


def run(name: str, fn: Callable[..., Any], *args: Any) -> Any:
    """``fn(*args)``; an input error (or Ctrl-C) ends the process with one line and status 2 (130)."""
    try:
        return fn(*args)
    except KeyboardInterrupt:
        print(f"{name}: interrupted", file=sys.stderr)
        sys.exit(130)
    except Exception as e:  # noqa: BLE001 - filtered by is_input_error, everything else re-raised
        if not is_input_error(e) or os.environ.get("PLENOCI_TRACEBACK"):
            raise
        print(f"{name}: error: {one_line(e)}", file=sys.stderr)
        sys.exit(2)
