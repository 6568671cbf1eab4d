"""What every command-line tool shares: one-line errors and exit codes."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from autopilot.config import EXIT_CONFIG_ERROR, ConfigError


def guarded(main):
    """Run ``main(argv)``; a :class:`ConfigError` becomes one line on stderr and exit code 2."""

    def wrapper(argv=None) -> int:
        try:
            return main(argv)
        except ConfigError as err:
            print(f"error: {err}", file=sys.stderr)
            return EXIT_CONFIG_ERROR
        except KeyboardInterrupt:
            return 130
        except BrokenPipeError:
            # the reader went away (e.g. piped into head); not an error of ours
            sys.stderr.close()
            return 0

    wrapper.__doc__ = main.__doc__
    return wrapper


def write_json(obj, target: str | None) -> None:
    """Write ``obj`` as JSON to a file, or to stdout for ``-`` (or None)."""
    text = json.dumps(obj, indent=2, sort_keys=False)
    if target in (None, "-"):
        print(text)
    else:
        Path(target).write_text(text + "\n", encoding="utf-8")
