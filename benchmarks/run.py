"""Run the benchmarks and write what they print into the README.

Each ``benchmarks/bench_*.py`` runs in its own process (so one benchmark's caches,
threads and memory do not colour the next one) with the same Python, and prints its
table; its JSON goes to ``benchmarks/results/`` as before. This script keeps each
benchmark's printed output in ``benchmarks/runs/<name>.json`` together with the
command, the commit, the date, the seconds it took and the machine's load average,
and rewrites the part of README.md between the ``benchmarks:begin`` and
``benchmarks:end`` markers from those files. So every figure in that part of the README
is the output of the current code, and a benchmark left out of a run (``--only``)
keeps its last output with the commit that made it.

    .venv/bin/python benchmarks/run.py [--quick] [--only NAME,...] [--pass NAME=ARGS] [--render-only]

``make benchmark`` runs them all at their full settings, which takes a long time on two
cores (tens of minutes); ``--quick`` passes ``--quick`` to every benchmark that has it.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import re
import shlex
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RUNS = HERE / "runs"  # what each printed, kept in git so the README can be rebuilt
README = ROOT / "README.md"
BEGIN, END = "<!-- benchmarks:begin -->", "<!-- benchmarks:end -->"


def benchmarks() -> dict[str, Path]:
    """Every benchmark script by its short name (bench_tsp.py -> tsp)."""
    return {p.stem[len("bench_"):]: p for p in sorted(HERE.glob("bench_*.py"))}


def _summary_line(script: Path) -> str:
    text = script.read_text(encoding="utf-8")
    match = re.search(r'^"""(.*?)$', text, re.M)
    return match.group(1).strip() if match else script.stem


def _commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                             check=True).stdout.strip()
        # the outputs a run writes (these records, the results, the README's table) are not the code it ran
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", ".",
                                ":!benchmarks/runs", ":!benchmarks/results", ":!README.md"], cwd=ROOT,
                               capture_output=True, text=True, check=True).stdout.strip()
        return out + (" (with uncommitted changes)" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def run_one(name: str, script: Path, quick: bool, extra: list[str] = ()) -> dict:
    """Run one benchmark; return its record (also written to runs/<name>.json)."""
    args = [sys.executable, str(script)]
    if quick and "--quick" in script.read_text(encoding="utf-8"):
        args.append("--quick")
    args += list(extra)
    env = dict(os.environ, OMP_WAIT_POLICY=os.environ.get("OMP_WAIT_POLICY", "PASSIVE"),
               PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    load_before = os.getloadavg()[0]
    started = time.perf_counter()
    proc = subprocess.run(args, cwd=ROOT, env=env, capture_output=True, text=True)
    seconds = time.perf_counter() - started
    record = {
        "name": name,
        "summary": _summary_line(script),
        "command": " ".join(["benchmarks/" + script.name] + args[2:]),
        "commit": _commit(),
        "date_utc": dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d %H:%M"),
        "seconds": round(seconds, 1),
        "load_average": [round(load_before, 1), round(os.getloadavg()[0], 1)],
        "exit_code": proc.returncode,
        "output": proc.stdout.rstrip(),
        "error": proc.stderr.strip().splitlines()[-1] if proc.returncode and proc.stderr.strip() else "",
    }
    RUNS.mkdir(exist_ok=True)
    tmp = RUNS / f"{name}.json.tmp"
    tmp.write_text(json.dumps(record, indent=1), encoding="utf-8")
    os.replace(tmp, RUNS / f"{name}.json")
    return record


def render(records: list[dict]) -> str:
    """The README part: one subsection per benchmark with what it printed."""
    parts = [BEGIN, "",
             "Written by `benchmarks/run.py` (`make benchmark`) from the benchmarks' own output; "
             "each block names the command, the commit and the load average (two cores) it ran at.", ""]
    for r in records:
        state = "" if r["exit_code"] == 0 else f" — FAILED (exit {r['exit_code']}: {r['error']})"
        parts += [f"#### {r['name']}: {r['summary']}", "",
                  f"`{r['command']}` at {r['commit']}, {r['date_utc']} UTC, {r['seconds']:g} s, "
                  f"load average {r['load_average'][0]:g} to {r['load_average'][1]:g}{state}", "",
                  "```text", r["output"] or "(no output)", "```", ""]
    parts.append(END)
    return "\n".join(parts)


def write_readme(records: list[dict]) -> None:
    text = README.read_text(encoding="utf-8")
    block = render(records)
    if BEGIN in text and END in text:
        head, rest = text.split(BEGIN, 1)
        text = head + block + rest.split(END, 1)[1]
    else:
        text = text.rstrip("\n") + "\n\n## Benchmark output\n\n" + block + "\n"
    tmp = README.with_suffix(".md.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, README)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="pass --quick to the benchmarks that have it")
    parser.add_argument("--only", default="", help="comma-separated names (e.g. import,fidelity); the others keep "
                                                   "their last output")
    parser.add_argument("--pass", dest="passed", action="append", default=[], metavar="NAME=ARGS",
                        help="extra arguments for one benchmark, e.g. --pass 'fidelity=--only cad-stern'")
    parser.add_argument("--render-only", action="store_true", help="rewrite the README from the stored outputs")
    args = parser.parse_args()
    extra: dict[str, list[str]] = {}
    for item in args.passed:
        name, _, rest = item.partition("=")
        extra[name] = shlex.split(rest)
    scripts = benchmarks()
    only = [n for n in args.only.split(",") if n]
    unknown = sorted((set(only) | set(extra)) - set(scripts))
    if unknown:
        print(f"benchmarks/run.py: no benchmark named {', '.join(unknown)} (have: {', '.join(scripts)})",
              file=sys.stderr)
        return 2
    failed = []
    if not args.render_only:
        for name in only or list(scripts):
            print(f"== {name}", flush=True)
            record = run_one(name, scripts[name], args.quick, extra.get(name, []))
            print(record["output"])
            print(f"   {record['seconds']:g} s, exit {record['exit_code']}", flush=True)
            if record["exit_code"]:
                failed.append(name)
    records = []
    for name in scripts:
        path = RUNS / f"{name}.json"
        if path.exists():
            records.append(json.loads(path.read_text(encoding="utf-8")))
    write_readme(records)
    print(f"README.md: {len(records)} benchmark outputs")
    if failed:
        print(f"failed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
