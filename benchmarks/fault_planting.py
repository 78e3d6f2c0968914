"""Plant faults one at a time in a module and count how many its tests catch (run by hand, not a test).

    python benchmarks/fault_planting.py benchmarks/faults/supervisor.toml [more.toml ...] [--jobs 2]
        [--timeout 600] [--only N,N]

A fault file (TOML) names the module, the tests that exercise it, and the faults:

    file = "offboard/flight/_supervisor.py"
    tests = ["tests/offboard/test_supervisor.py"]
    [[fault]]
    what = "abort error doubled"
    old = "abort_error_m: float = 1.0"
    new = "abort_error_m: float = 2.0"

A fault may name a file of its own (``file = "..."`` next to its ``what``), for a module split into
several files; ``old`` must occur exactly once in the fault's file. Each fault runs in a fresh copy of the
tracked files (so the working tree is never touched), with ``PYTHONPATH`` pointing at the copy; the tests
run first unmodified (they must pass), then once per fault with ``pytest -x``: a fault is caught when they
fail. Prints one line per fault and the catch rate per file.
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import tomllib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _tracked() -> list[str]:
    cmd = ["git", "ls-files", "--cached", "--others", "--exclude-standard"]
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=True).stdout
    return [p for p in out.splitlines() if p and (ROOT / p).is_file()]


def _copy(dest: Path, files: list[str]) -> None:
    for rel in files:
        target = dest / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / rel, target)


def _run_tests(tree: Path, tests: list[str], timeout_s: float) -> tuple[int, str]:
    env = dict(os.environ, PYTHONPATH=str(tree), PYTHONDONTWRITEBYTECODE="1")
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests]
    try:
        proc = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return -1, "timeout"
    lines = [ln for ln in proc.stdout.strip().splitlines() if ln.strip()]
    return proc.returncode, lines[-1] if lines else ""


def _one(spec: dict, fault: dict | None, files: list[str], timeout_s: float) -> tuple[int, str]:
    with tempfile.TemporaryDirectory(prefix="fault-") as tmp:
        tree = Path(tmp)
        _copy(tree, files)
        if fault is not None:
            path = tree / fault.get("file", spec["file"])
            text = path.read_text()
            count = text.count(fault["old"])
            if count != 1:
                return -2, f"'old' occurs {count} times (must be once)"
            path.write_text(text.replace(fault["old"], fault["new"]))
        return _run_tests(tree, spec["tests"], timeout_s)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("faults", nargs="+", type=Path, help="fault files (TOML)")
    ap.add_argument("--jobs", type=int, default=2, help="faults run at once (default 2)")
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds per test run (default 600)")
    ap.add_argument("--only", default=None, help="comma-separated fault numbers (1-based) of each file")
    args = ap.parse_args()
    files = _tracked()
    only = None if args.only is None else {int(x) for x in args.only.split(",")}
    totals: list[tuple[str, int, int]] = []
    for fault_file in args.faults:
        spec = tomllib.loads(fault_file.read_text())
        faults = [(i, f) for i, f in enumerate(spec["fault"], 1) if only is None or i in only]
        rc, tail = _one(spec, None, files, args.timeout)
        if rc != 0:
            print(f"{spec['file']}: the tests fail before any fault is planted ({tail}); skipped")
            continue
        with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
            results = list(pool.map(_one, [spec] * len(faults), [f for _, f in faults],
                                    [files] * len(faults), [args.timeout] * len(faults)))
        caught = 0
        for (i, fault), (rc, tail) in zip(faults, results, strict=True):
            if rc == -2:
                verdict = "BAD FAULT"
            elif rc == 0:
                verdict = "missed"
            else:
                verdict = "caught"
                caught += 1
            print(f"{spec['file']} #{i:2d} {verdict:9s} {fault['what']}  [{tail}]")
        valid = sum(1 for rc, _ in results if rc != -2)
        totals.append((spec["file"], caught, valid))
    print()
    for name, caught, valid in totals:
        print(f"{name}: {caught} of {valid} caught ({100 * caught / max(valid, 1):.0f} %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
