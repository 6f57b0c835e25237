"""Command line: ``ctc-gym reproduce [--config FILE ...] [--out DIR]``."""

from __future__ import annotations

import argparse
import sys

from . import __version__


def _reproduce(args: argparse.Namespace) -> int:
    from .config import Config
    from .reproduce import default_configs, format_table, reproduce

    configs = [Config.from_yaml(p) for p in args.config] if args.config else default_configs()
    names = [c.name for c in configs]
    if len(set(names)) != len(names):
        raise ValueError(f"case names must be unique; got {names}")
    results = reproduce(configs, args.out, figures=not args.no_figures)
    print(format_table(results))
    print(f"\nwrote {args.out}/reproduce.json and " + ", ".join(f"{n}.csv/.png" for n in names))
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``ctc-gym`` console script."""
    parser = argparse.ArgumentParser(prog="ctc-gym", description=__doc__)
    parser.add_argument("--version", action="version", version=f"ctc-gym {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    rep = sub.add_parser("reproduce", help="reproduce the paper's Fig. 3 / Fig. 4 runs")
    rep.add_argument(
        "--config",
        action="append",
        metavar="FILE",
        help="case config (YAML); repeatable; default: both paper cases",
    )
    rep.add_argument(
        "--out",
        default="results/reproduce",
        metavar="DIR",
        help="output folder (default: results/reproduce)",
    )
    rep.add_argument(
        "--no-figures", action="store_true", help="skip the PNGs and the paper's ε-method reference"
    )
    args = parser.parse_args(argv)
    try:
        return _reproduce(args)
    except (ValueError, FileNotFoundError) as exc:
        print(f"ctc-gym: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
