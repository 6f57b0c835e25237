"""Command line: ``ctc-gym reproduce [--config FILE|CASE ...] [--out DIR] [--import MODULE ...]``.

Bad input (a config, ``--out``) ends with one line ``ctc-gym: error: <message>`` on stderr and
exit code 2, before anything is simulated.
"""

from __future__ import annotations

import argparse
import sys

from . import __version__


def _reproduce(args: argparse.Namespace) -> int:
    from .config import Config
    from .plugins import import_modules
    from .reproduce import check_out, default_configs, format_table, reproduce

    import_modules(args.imports)  # systems of your own, before the configs name them
    out = check_out(args.out)  # before the configs and the (long) simulation
    configs = [Config.from_yaml(p) for p in args.config] if args.config else default_configs()
    names = [c.name for c in configs]
    if len(set(names)) != len(names):
        raise ValueError(f"case names must be unique; got {names}")
    results = reproduce(configs, out, figures=not args.no_figures)
    print(format_table(results))
    ext = ".csv/.png" if not args.no_figures else ".csv"
    print(f"\nwrote {out}/reproduce.json and " + ", ".join(f"{n}{ext}" for n in names))
    return 0


def _one_line(message: object, limit: int = 400) -> str:
    text = " ".join(str(message).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``ctc-gym`` console script."""
    from .plugins import add_import_option

    parser = argparse.ArgumentParser(prog="ctc-gym", description=__doc__)
    parser.add_argument("--version", action="version", version=f"ctc-gym {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    rep = sub.add_parser("reproduce", help="reproduce the paper's Fig. 3 / Fig. 4 runs")
    rep.add_argument(
        "--config",
        action="append",
        metavar="FILE|CASE",
        help="case config: a YAML file or a bundled case (paper, paper_saturated, crane_hoist, uav, "
        "shaft, shaft_saturated, acroboter); repeatable; default: both paper cases",
    )
    rep.add_argument(
        "--out",
        default="results/reproduce",
        metavar="DIR",
        help="output folder (default: results/reproduce)",
    )
    add_import_option(rep)
    rep.add_argument(
        "--no-figures", action="store_true", help="skip the PNGs and the paper's ε-method reference"
    )
    args = parser.parse_args(argv)
    try:
        return _reproduce(args)
    except (ValueError, OSError) as exc:
        print(f"ctc-gym: error: {_one_line(exc)}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
