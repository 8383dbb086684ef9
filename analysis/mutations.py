"""Mutation check of the test suite: plant each deliberate bug of analysis/mutations.toml,
one at a time, in a temporary copy of the checkout and report which the suite catches.

    .venv/bin/python analysis/mutations.py            # every bug, its mapped tests (-x)
    .venv/bin/python analysis/mutations.py --all      # every bug, the whole suite (-x)
    .venv/bin/python analysis/mutations.py --only ID[,ID...]
    .venv/bin/python analysis/mutations.py --list     # the bugs, and whether each still matches
    make mutations                                    # the first form (not in CI)

The copy (the working tree without .git, .venv, build outputs and caches; .venv linked)
runs with this environment's interpreter; ``pyworkflow`` is imported from the copy
(pytest's ``pythonpath = ["."]``) and the compiled plugin from the installed package
(``pyworkflow/_plugin_path.py``), so only Python files can be mutated.  Each mutation
replaces a text that must occur exactly once in its file; an entry whose text is gone or
ambiguous is reported "stale" (the list must be updated), distinctly from "survived".
Before the mutations, the union of the mapped tests runs once on the unmutated copy
(``--no-baseline`` skips it): a catch means something only if the copy passes.

Output: a table (bug, caught, first failing test, seconds).  Exit status 0 when every
bug is caught, 1 when one survived (or the baseline failed), 2 when none survived but
an entry is stale.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LIST = ROOT / "analysis" / "mutations.toml"
IGNORE = shutil.ignore_patterns(".git", ".venv", "build", "_skbuild", "out", "__pycache__", ".pytest_cache",
                                "*.egg-info", "*.h5", "*.h5.tmp", "*.lammpstrj", "log.lammps", "log.cite",
                                "analysis/out")


def load(path=LIST):
    with open(path, "rb") as f:
        items = tomllib.load(f)["mutation"]
    ids = [m["id"] for m in items]
    dup = {i for i in ids if ids.count(i) > 1}
    if dup:
        raise SystemExit(f"{path}: duplicate ids {sorted(dup)}")
    for m in items:
        missing = {"id", "what", "file", "find", "replace", "tests"} - set(m)
        if missing:
            raise SystemExit(f"{path}: mutation {m.get('id', '?')} lacks {sorted(missing)}")
    return items


def matches(root: Path, m) -> int:
    p = root / m["file"]
    return p.read_text().count(m["find"]) if p.exists() else 0


def copy_checkout(dest: Path):
    shutil.copytree(ROOT, dest, ignore=IGNORE, symlinks=True)
    venv = ROOT / ".venv"
    if venv.exists():
        os.symlink(venv, dest / ".venv")


FAIL_LINE = re.compile(r"^(FAILED|ERROR) (\S+)")


def run_pytest(root: Path, targets, timeout, extra=()):
    """pytest -x on ``targets`` in ``root``; returns (rc, first failing test id, seconds, tail)."""
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    env.pop("PYTHONPATH", None)
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *extra, *targets]
    t = time.perf_counter()
    try:
        r = subprocess.run(cmd, cwd=root, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired as e:
        out = (e.stdout or b"").decode() if isinstance(e.stdout, bytes) else (e.stdout or "")
        return None, "(timeout)", time.perf_counter() - t, out[-2000:]
    wall = time.perf_counter() - t
    first = ""
    for line in r.stdout.splitlines():
        mm = FAIL_LINE.match(line)
        if mm:
            first = mm.group(2)
            break
    if not first and r.returncode not in (0, 5):
        first = "(collection or internal error)"
    return r.returncode, first, wall, (r.stdout + r.stderr)[-2000:]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--all", action="store_true", help="run the whole suite for every bug (slow)")
    ap.add_argument("--only", default="", help="comma-separated ids")
    ap.add_argument("--list", action="store_true", help="list the bugs and whether each matches")
    ap.add_argument("--no-baseline", action="store_true", help="skip the unmutated run")
    ap.add_argument("--timeout", type=float, default=1200.0, help="seconds per pytest run")
    ap.add_argument("--keep", action="store_true", help="keep the temporary copy")
    ap.add_argument("--file", default=str(LIST), help="the list of bugs (TOML)")
    a = ap.parse_args(argv)
    items = load(a.file)
    if a.only:
        want = set(a.only.split(","))
        unknown = want - {m["id"] for m in items}
        if unknown:
            raise SystemExit(f"unknown ids: {sorted(unknown)}")
        items = [m for m in items if m["id"] in want]
    if a.list:
        for m in items:
            n = matches(ROOT, m)
            state = "ok" if n == 1 else ("stale (no match)" if n == 0 else f"stale ({n} matches)")
            print(f"{m['id']:36s} {state:18s} {m['file']:24s} {m['what']}")
        return 0

    tmp = Path(tempfile.mkdtemp(prefix="pyw-mutations-"))
    root = tmp / "checkout"
    copy_checkout(root)
    print(f"copy of {ROOT} in {root}", flush=True)
    rows = []
    try:
        if not a.no_baseline:
            targets = ["tests"] if a.all else sorted({t for m in items for t in m["tests"]})
            rc, first, wall, tail = run_pytest(root, targets, a.timeout)
            print(f"baseline (no mutation): rc {rc}, {wall:.0f} s", flush=True)
            if rc != 0:
                print(tail)
                print("the unmutated copy fails its tests: fix that first", file=sys.stderr)
                return 1
        for m in items:
            path = root / m["file"]
            n = matches(root, m)
            if n != 1:
                status = "stale (no match)" if n == 0 else f"stale ({n} matches)"
                rows.append((m, status, "", 0.0))
                print(f"{m['id']}: {status}", flush=True)
                continue
            original = path.read_text()
            path.write_text(original.replace(m["find"], m["replace"], 1))
            try:
                rc, first, wall, tail = run_pytest(root, ["tests"] if a.all else m["tests"], a.timeout)
            finally:
                path.write_text(original)
            if rc is None:
                status = "caught (timeout)"
            elif rc == 0:
                status = "SURVIVED"
            elif rc == 5:
                status = "error (no tests ran)"
            else:
                status = "caught"
            rows.append((m, status, first, wall))
            print(f"{m['id']}: {status} {first} ({wall:.0f} s)", flush=True)
    finally:
        if not a.keep:
            shutil.rmtree(tmp, ignore_errors=True)

    w = max(len(m["id"]) for m, *_ in rows) if rows else 10
    print()
    print(f"{'bug':{w}s}  {'result':18s}  {'s':>5s}  first failing test")
    print("-" * (w + 90))
    for m, status, first, wall in rows:
        print(f"{m['id']:{w}s}  {status:18s}  {wall:5.0f}  {first}")
    survived = [m["id"] for m, s, *_ in rows if s == "SURVIVED" or s.startswith("error")]
    stale = [m["id"] for m, s, *_ in rows if s.startswith("stale")]
    total = sum(r[3] for r in rows)
    print(f"\n{len(rows)} bugs: {len(rows) - len(survived) - len(stale)} caught, {len(survived)} survived, "
          f"{len(stale)} stale; {total:.0f} s of tests")
    if survived:
        print("survived: " + ", ".join(survived))
        return 1
    if stale:
        print("stale (update analysis/mutations.toml): " + ", ".join(stale))
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
