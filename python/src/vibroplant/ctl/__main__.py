"""``python -m vibroplant.ctl [--prefix P] pause|resume|reset|status|set KEY=VALUE...``:
the control plane from a shell, like ``vibroplant ctl``."""

from __future__ import annotations

import argparse
import sys
from typing import List, Optional, Sequence

from ..errors import ControlRefused, VibroplantError
from ..schemas import DEFAULT_PREFIX, Op
from . import DEFAULT_CONTROL_TIMEOUT_S, Control


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``python -m vibroplant.ctl [--prefix P] pause|resume|reset|status|set K=V...``.

    Exit 0 when every request was carried out, 1 when the server refused one
    (nothing after it is sent), 2 when no server answered."""
    parser = argparse.ArgumentParser(
        prog="python -m vibroplant.ctl",
        description="Control a running vibroplant server (like `vibroplant ctl`).",
    )
    parser.add_argument("--prefix", default=DEFAULT_PREFIX, help="the server's service prefix")
    parser.add_argument(
        "--timeout-s", type=float, default=DEFAULT_CONTROL_TIMEOUT_S, help="wait per request, s"
    )
    parser.add_argument("command", choices=["pause", "resume", "reset", "status", "set"])
    parser.add_argument("assignments", nargs="*", metavar="KEY=VALUE", help="for set")
    args = parser.parse_args(argv)
    if args.command == "set" and not args.assignments:
        parser.error("set needs at least one KEY=VALUE")
    if args.command != "set" and args.assignments:
        parser.error(f"{args.command} takes no KEY=VALUE")
    requests: List[tuple] = []
    for assignment in args.assignments:
        key, sep, value = assignment.partition("=")
        if not sep or not key:
            parser.error(f"`{assignment}`: expected KEY=VALUE")
        requests.append((Op.SET, key, value))
    if not requests:
        requests.append((Op[args.command.upper()], "", ""))
    try:
        with Control(args.prefix, timeout=args.timeout_s) as ctl:
            for op, key, value in requests:
                print(ctl.request(op, key, value))
    except ControlRefused as e:
        print(f"vibroplant.ctl: {e}", file=sys.stderr)
        return 1
    except ValueError as e:
        print(f"vibroplant.ctl: {e}", file=sys.stderr)
        return 1
    except VibroplantError as e:
        print(f"vibroplant.ctl: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
