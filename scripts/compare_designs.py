"""Run every design in designs/ on two versions of optilc and compare their summary.json.

Behaviour is unchanged when every number agrees to ``--rtol`` (default 1e-12, with an absolute
floor of ``--atol``), every other value is equal and no key is lost. Keys that only the later
run has are listed as additions (summary.json welcomes extra keys); ``--no-additions`` fails on
them too. Wall-clock times, the date and the paths of the runs are left out (``IGNORED_KEYS``). The base version is checked out with ``git worktree``
into a temporary folder and run from there (``PYTHONPATH`` set to it), so one virtual
environment serves both.

Usage::

    python scripts/compare_designs.py --base 231ad89          # base commit against this checkout
    python scripts/compare_designs.py --before DIR --after DIR  # two folders of earlier runs

Prints one line per design and exits 1 when any design differs or failed on one side only.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

#: Keys whose values are timings, dates, versions or paths of the run, not results.
IGNORED_KEYS = frozenset({"date", "solve_time", "trial_seconds", "build_time", "seconds", "spec_path",
                          "optilc_version", "library_versions", "versions"})


def run_designs(source: Path, out: Path) -> dict[str, int]:
    """Design every spec of ``source/designs`` with the optilc of ``source``; returns exit codes."""
    env = dict(os.environ, PYTHONPATH=str(source))
    codes = {}
    for spec in sorted((source / "designs").glob("*.yaml")):
        started = time.perf_counter()
        result = subprocess.run([sys.executable, "-m", "optilc.cli", "design", str(spec), "--out",
                                 str(out / spec.stem), "--force", "--quiet"], cwd=source, env=env,
                                capture_output=True, text=True)
        (out / f"{spec.stem}.log").write_text(result.stdout + result.stderr)
        codes[spec.stem] = result.returncode
        print(f"  {source.name}: {spec.stem} exit {result.returncode} in {time.perf_counter() - started:.1f} s",
              file=sys.stderr)
    return codes


def differences(before, after, *, rtol: float, atol: float, path: str = "") -> list[str]:
    """Where two JSON values differ: numbers beyond the tolerance, other values not equal."""
    if isinstance(before, dict) and isinstance(after, dict):
        found = []
        for key in sorted(set(before) | set(after)):
            if key in IGNORED_KEYS:
                continue
            if key not in before:
                found.append(f"{path}.{key}: added")
                continue
            if key not in after:
                found.append(f"{path}.{key}: removed")
                continue
            found += differences(before[key], after[key], rtol=rtol, atol=atol, path=f"{path}.{key}")
        return found
    if isinstance(before, list) and isinstance(after, list):
        if len(before) != len(after):
            return [f"{path}: length {len(before)} -> {len(after)}"]
        found = []
        for index, (b, a) in enumerate(zip(before, after, strict=True)):
            found += differences(b, a, rtol=rtol, atol=atol, path=f"{path}[{index}]")
        return found
    numbers = (int, float)
    if isinstance(before, numbers) and isinstance(after, numbers) and not isinstance(before, bool) \
            and not isinstance(after, bool):
        if math.isnan(before) and math.isnan(after):
            return []
        if before == after or abs(after - before) <= atol + rtol * abs(before):
            return []
        return [f"{path}: {before!r} -> {after!r}"]
    return [] if before == after else [f"{path}: {before!r} -> {after!r}"]


def compare(before_dir: Path, after_dir: Path, names, *, rtol: float, atol: float, additions: bool = True,
            codes: tuple[dict, dict] | None = None) -> int:
    """Print the comparison of every design; returns how many differ (additions count unless allowed).

    ``codes`` (exit codes of the runs before and after, by design) makes a design that failed on
    one side only a difference, and one that failed on both a line of its own.
    """
    failed = 0
    for name in names:
        if codes is not None and (codes[0].get(name), codes[1].get(name)) != (0, 0):
            both = codes[0].get(name) == codes[1].get(name)
            print(f"{name}: exit {codes[0].get(name)} before, {codes[1].get(name)} after"
                  + (" (the same failure on both sides)" if both else ""))
            failed += not both
            continue
        files = [folder / name / "summary.json" for folder in (before_dir, after_dir)]
        if not all(f.exists() for f in files):
            print(f"{name}: summary.json missing ({', '.join(str(f) for f in files if not f.exists())})")
            failed += 1
            continue
        before, after = (json.loads(f.read_text()) for f in files)
        found = differences(before, after, rtol=rtol, atol=atol)
        added = [line for line in found if line.endswith(": added")]
        changed = [line for line in found if not line.endswith(": added")]
        numbers = _count_numbers(before)
        if changed or (added and not additions):
            failed += 1
            print(f"{name}: {len(changed)} difference(s) among the {numbers} numbers before, {len(added)} key(s) added")
            for line in (changed + added)[:30]:
                print(f"    {line}")
        else:
            print(f"{name}: equal ({numbers} numbers before, rtol {rtol:g})"
                  + (f"; {len(added)} key(s) added: {', '.join(line[:-7] for line in added[:6])}"
                     + (" ..." if len(added) > 6 else "") if added else ""))
    return failed


def _count_numbers(value) -> int:
    if isinstance(value, dict):
        return sum(_count_numbers(v) for k, v in value.items() if k not in IGNORED_KEYS)
    if isinstance(value, list):
        return sum(_count_numbers(v) for v in value)
    return int(isinstance(value, (int, float)) and not isinstance(value, bool))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--base", help="git revision to compare this checkout against")
    parser.add_argument("--before", type=Path, help="folder of earlier runs (one sub-folder per design)")
    parser.add_argument("--after", type=Path, help="folder of later runs (default: run this checkout)")
    parser.add_argument("--rtol", type=float, default=1e-12)
    parser.add_argument("--atol", type=float, default=1e-12)
    parser.add_argument("--no-additions", action="store_true", help="count added keys as differences")
    args = parser.parse_args(argv)
    if (args.base is None) == (args.before is None):
        parser.error("give --base REV or --before DIR")
    with tempfile.TemporaryDirectory(prefix="optilc-compare-") as scratch:
        scratch = Path(scratch)
        before, codes = args.before, None
        if args.base is not None:
            tree = scratch / "base"
            subprocess.run(["git", "worktree", "add", "--detach", str(tree), args.base], cwd=REPO, check=True,
                           capture_output=True)
            try:
                before = scratch / "before"
                codes = (run_designs(tree, before), {})
            finally:
                subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=REPO, capture_output=True)
        after = args.after
        if after is None:
            after = scratch / "after"
            after_codes = run_designs(REPO, after)
            codes = (codes[0], after_codes) if codes is not None else None
        elif codes is not None:
            codes = None
        names = sorted(p.stem for p in (REPO / "designs").glob("*.yaml"))
        failed = compare(before, after, names, rtol=args.rtol, atol=args.atol, additions=not args.no_additions,
                         codes=codes)
    print(f"{len(names) - failed} of {len(names)} designs equal")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
