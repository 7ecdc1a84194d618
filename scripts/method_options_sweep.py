"""Score one odometry method under several sets of its options, one benchmark run each, and print
t_rel % and ms a frame per sequence: how the README chose the mapping back end's covariance
neighbours. Choose on training towns, not on the held-out ones you report.

    PYTHONPATH=src python scripts/method_options_sweep.py --data /work/data/sim_train --sequences 03 04 \
        --method cv+mapping --out /tmp/sweep neighbors=20 neighbors=10 neighbors=10,downsampling=0.5

Each variant is KEY=VALUE[,KEY=VALUE...] of the method's constructor (`ScanToMap` for the mapping
methods); `default` runs the method as it is. Results go to OUT/<variant>/ (the benchmark's folder).
"""

from __future__ import annotations

import argparse
import inspect
import math
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src"))

from selfvoxelo.errors import SelfVoxeLOError  # noqa: E402
from selfvoxelo.odometry import make_method  # noqa: E402
from selfvoxelo.odometry.benchmark import run_benchmark  # noqa: E402


def parse_variant(text: str) -> dict:
    if text == "default":
        return {}
    options = {}
    for item in text.split(","):
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise SelfVoxeLOError(f"variant {text!r}: expected KEY=VALUE[,KEY=VALUE...] or 'default'")
        try:
            options[key] = int(value)
        except ValueError:
            try:
                options[key] = float(value)
            except ValueError:
                raise SelfVoxeLOError(f"variant {text!r}: {key} must be a number, got {value!r}") from None
    return options


def known_options(method: str) -> set[str]:
    """Keyword arguments of the method's constructors (the benchmark ignores others silently)."""
    names = set()
    for cls in type(make_method(method)).__mro__:
        if "__init__" in vars(cls):
            names |= {
                p.name
                for p in inspect.signature(cls.__init__).parameters.values()
                if p.kind is p.KEYWORD_ONLY or p.kind is p.POSITIONAL_OR_KEYWORD
            }
    return names - {"self"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", required=True)
    parser.add_argument("--sequences", nargs="+", required=True)
    parser.add_argument("--method", default="cv+mapping")
    parser.add_argument("--out", required=True, type=Path)
    parser.add_argument("variants", nargs="+", help="KEY=VALUE[,KEY=VALUE...] or default")
    args = parser.parse_args()
    try:
        variants = {text: parse_variant(text) for text in args.variants}
        known = known_options(args.method)
        for text, options in variants.items():
            unknown = sorted(set(options) - known)
            if unknown:
                raise SelfVoxeLOError(f"variant {text!r}: {args.method} has no option {', '.join(unknown)}")
    except SelfVoxeLOError as error:
        sys.exit(f"error: {error}")
    print(
        f"{'variant':<32}"
        + "".join(f"{seq + ' t_rel %':>12}{seq + ' ms':>10}" for seq in args.sequences)
        + f"{'wall s':>8}"
    )
    for text, options in variants.items():
        start = time.perf_counter()
        try:
            result = run_benchmark(
                args.data,
                args.sequences,
                [args.method],
                args.out / text.replace(",", "_"),
                method_options=options,
                progress=False,
            )[args.method]
        except SelfVoxeLOError as error:
            sys.exit(f"error: {error}")
        row = f"{text:<32}"
        for seq in args.sequences:
            scored = result["sequences"].get(seq, {}).get("t_rel", math.nan)  # none without ground truth
            t_rel = "-" if math.isnan(scored) else f"{scored:.3f}"  # NaN: shorter than 100 m
            row += f"{t_rel:>12}{result['timing'][seq]['ms_per_frame']['total']:>10.1f}"
        print(row + f"{time.perf_counter() - start:>8.0f}", flush=True)


if __name__ == "__main__":
    main()
