"""``python -m phri_sim.subjects list | sample``: the named virtual subjects, or new ones drawn from the population.

A module of its own (not ``phri_sim/subjects/__init__.py``), so that ``-m`` runs it without re-executing the
library that ``import phri_sim`` has already loaded.
"""

from __future__ import annotations

import re
import sys

import numpy as np

from phri_sim._cli import OneLineParser, names_list
from phri_sim.errors import ConfigError
from phri_sim.subjects import load_population, load_subjects, to_toml

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    """``python -m phri_sim.subjects list | sample --seed N --names A,B``."""
    parser = OneLineParser(prog="python -m phri_sim.subjects", description="List or sample virtual subjects.")
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="the named subjects and their main traits")
    sample = sub.add_parser("sample", help="draw new subjects from the population model; prints TOML")
    sample.add_argument("--seed", type=int, required=True, help="seed of the draw (0 or more)")
    sample.add_argument(
        "--names", type=str, required=True, help="comma-separated names of the new subjects (letters, digits, _ and -)"
    )
    args = parser.parse_args(argv)
    names = []
    if args.command == "sample":
        if args.seed < 0:  # numpy refuses negative seeds
            parser.error(f"--seed must be 0 or more, not {args.seed}")
        names = names_list(parser, "--names", args.names, "S6,S7")
        # Each name becomes a [subjects.<name>] header: a bare TOML key, or the output would not parse.
        bad = [name for name in names if not re.fullmatch(r"[A-Za-z0-9_-]+", name)]
        if bad:
            parser.error(f"--names: names are letters, digits, _ and -, not {', '.join(map(repr, bad))}")
    try:
        if args.command == "list":
            from phri_sim.experiments import load_experiment

            used = {}  # which experiments each subject takes part in
            for name in ("A", "B", "C"):
                for subject in load_experiment(name).subjects:
                    used.setdefault(subject, []).append(name)
            print(
                "The virtual subjects (operators/subjects.toml): the duration each plans for a 20 cm reach to a large "
                "(IoD 3) and a small (IoD 5) target, and when its planned speed peaks, as a share of the primary "
                "movement (before the slow final approach; the profile's skew, with its fall no steeper than its rise)."
            )
            for s in load_subjects().values():
                runs = used.get(s.name, [])
                where = f"Experiment{'s' if len(runs) > 1 else ''} {' and '.join(runs)}" if runs else "no experiment"
                peak = 100 * (s.profile_rise - 1) / (s.profile_rise + max(s.profile_decay, s.profile_rise) - 2)
                print(
                    f"{s.name} ({where}): plans {s.planned_duration_s(3, 0.2):.1f} s (large) and "
                    f"{s.planned_duration_s(5, 0.2):.1f} s (small); peak speed at {peak:.0f} % of the primary"
                )
            return 0
        population = load_population()
        known = [name for name in names if name in load_subjects()]
        if known:  # stdout stays TOML; the note goes to stderr
            print(
                f"note: {', '.join(known)} already in operators/subjects.toml: paste under another name, or this "
                "replaces it",
                file=sys.stderr,
            )
        rng = np.random.default_rng(args.seed)
        for name in names:
            print(to_toml(population.sample(rng, name), f"drawn from population.toml, seed {args.seed}"))
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
