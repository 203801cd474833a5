#!/usr/bin/env python3
"""The mutation check: each mutation of tests/mutations.txt is applied alone to a scratch copy
of this tree, which is rebuilt and tested; a mutation the suite does not fail is a survivor.

    scripts/mutate [ID ...]          all mutations, or only those named
    scripts/mutate --list [BUILD]    the list, checked (every `from` is in its file once; with a
                                     build directory, every `tests` matches one of its tests)

A mutation's `tests` (a ctest -R regex) are run first, so that a kill is quick; a mutation
that passes them is then run through the whole suite, and only one that passes that too is
reported as surviving. A mutation that does not build is reported as invalid (the list is
wrong, not the tests). Exit status: 0 when every mutation is killed.
Environment: MUTATE_DIR (scratch copy, default /tmp/rinknav-mutate), JOBS.
"""
import os
import re
import shutil
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LIST = os.path.join(ROOT, "tests", "mutations.txt")
SCRATCH = os.environ.get("MUTATE_DIR", "/tmp/rinknav-mutate")
JOBS = os.environ.get("JOBS", str(os.cpu_count() or 2))


def read_list(path):
    """Blocks of `[id]` then `key = value` lines (file, from, to, tests, why)."""
    mutations, current = [], None
    with open(path, encoding="utf-8") as f:
        for number, raw in enumerate(f, 1):
            line = raw.rstrip("\n")
            if not line.strip() or line.lstrip().startswith("#"):
                continue
            m = re.fullmatch(r"\[([a-z0-9._-]+)\]", line.strip())
            if m:
                current = {"id": m.group(1), "line": number}
                mutations.append(current)
                continue
            m = re.fullmatch(r"(file|from|to|tests|why)(\+?)\s*=\s?(.*)", line)
            if not m or current is None:
                sys.exit(f"{path}:{number}: expected [id] or file/from/to/tests/why = VALUE")
            key, more, value = m.groups()
            if more:  # `from+ =` / `to+ =`: the text goes on in the next line of the file
                if key not in ("from", "to") or key not in current:
                    sys.exit(f"{path}:{number}: {key}+ continues a {key} line")
                current[key] += "\n" + value
            else:
                current[key] = value
    ids = set()
    for mu in mutations:
        for key in ("file", "from", "to", "why"):
            if key not in mu:
                sys.exit(f"{path}:{mu['line']}: mutation {mu['id']} has no {key}")
        if mu["id"] in ids:
            sys.exit(f"{path}:{mu['line']}: mutation {mu['id']} listed twice")
        ids.add(mu["id"])
    return mutations


def check_applies(mu, root):
    text = open(os.path.join(root, mu["file"]), encoding="utf-8").read()
    n = text.count(mu["from"])
    if n != 1:
        return f"{mu['file']}: `{mu['from']}` found {n} times (must be once: the list is stale)"
    if mu["from"] == mu["to"]:
        return "`from` and `to` are the same"
    return None


def test_names(build):
    """The names ctest lists in a build directory."""
    out = subprocess.run(["ctest", "--test-dir", build, "-N"], capture_output=True, text=True, check=True).stdout
    return [m.group(1) for m in re.finditer(r"^\s*Test\s+#\d+: (.*)$", out, re.M)]


def check_hint(mu, names):
    """A `tests` regex that matches no test sends every kill through the whole suite."""
    if "tests" in mu and not any(re.search(mu["tests"], n) for n in names):
        return f"tests `{mu['tests']}` matches no test (a ctest -R regex: alternatives with |)"
    return None


def run(cmd, cwd, log):
    with open(log, "w") as out:
        return subprocess.run(cmd, cwd=cwd, stdout=out, stderr=subprocess.STDOUT).returncode


def copy_tree():
    """The working tree as it is (tracked and new files, not ignored ones) into SCRATCH."""
    files = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                           capture_output=True, check=True).stdout.decode().split("\0")
    for rel in filter(None, files):
        src, dst = os.path.join(ROOT, rel), os.path.join(SCRATCH, rel)
        if not os.path.isfile(src):
            continue
        os.makedirs(os.path.dirname(dst), exist_ok=True)
        if not os.path.exists(dst) or open(src, "rb").read() != open(dst, "rb").read():
            shutil.copyfile(src, dst)  # a new mtime: the scratch build must see the change
    # The browser test's playwright-core, installed by scripts/test, is not copied but linked.
    modules = os.path.join(ROOT, "tests", "browser", "node_modules")
    link = os.path.join(SCRATCH, "tests", "browser", "node_modules")
    if os.path.isdir(modules) and not os.path.exists(link):
        os.symlink(modules, link)


def main(argv):
    mutations = read_list(LIST)
    if argv[:1] == ["--list"]:
        names = test_names(argv[1]) if len(argv) > 1 else None
        bad = 0
        for mu in mutations:
            problem = check_applies(mu, ROOT) or (check_hint(mu, names) if names is not None else None)
            bad += problem is not None
            print(f"{mu['id']:32} {mu['file']}" + (f"  STALE: {problem}" if problem else ""))
        print(f"{len(mutations)} mutations, {bad} stale")
        return 1 if bad else 0
    if argv:
        unknown = set(argv) - {m["id"] for m in mutations}
        if unknown:
            sys.exit(f"unknown mutation ids: {' '.join(sorted(unknown))}")
        mutations = [m for m in mutations if m["id"] in argv]
    for mu in mutations:
        problem = check_applies(mu, ROOT)
        if problem:
            sys.exit(f"mutation {mu['id']}: {problem}")

    os.makedirs(SCRATCH, exist_ok=True)
    copy_tree()
    build = os.path.join(SCRATCH, "build")
    logs = os.path.join(SCRATCH, "logs")
    os.makedirs(logs, exist_ok=True)
    if not os.path.exists(os.path.join(build, "build.ninja")):
        subprocess.run(["cmake", "-S", SCRATCH, "-B", build, "-G", "Ninja", "-DCMAKE_BUILD_TYPE=Release"], check=True,
                       stdout=subprocess.DEVNULL)
    ctest = ["ctest", "--test-dir", build, "-j", JOBS, "--timeout", "600", "--output-on-failure"]
    print(f"== baseline: building and testing the unmutated copy in {SCRATCH}", flush=True)
    if run(["cmake", "--build", build, "-j", JOBS], SCRATCH, os.path.join(logs, "baseline-build.log")) != 0:
        sys.exit(f"the unmutated tree does not build: {logs}/baseline-build.log")
    if run(ctest, SCRATCH, os.path.join(logs, "baseline-test.log")) != 0:
        sys.exit(f"the unmutated tree fails its tests: {logs}/baseline-test.log")

    results = []
    for i, mu in enumerate(mutations, 1):
        path = os.path.join(SCRATCH, mu["file"])
        original = open(path, encoding="utf-8").read()
        start = time.monotonic()
        try:
            with open(path, "w", encoding="utf-8") as f:
                f.write(original.replace(mu["from"], mu["to"], 1))
            log = os.path.join(logs, mu["id"])
            if run(["cmake", "--build", build, "-j", JOBS], SCRATCH, log + ".build.log") != 0:
                outcome = "invalid (does not build)"
            else:
                outcome = "survived"
                if mu.get("tests") and run(ctest + ["-R", mu["tests"]], SCRATCH, log + ".hinted.log") != 0:
                    outcome = "killed"
                elif run(ctest, SCRATCH, log + ".test.log") != 0:
                    outcome = "killed"
        finally:
            with open(path, "w", encoding="utf-8") as f:
                f.write(original)
        results.append((mu, outcome))
        print(f"[{i}/{len(mutations)}] {mu['id']}: {outcome} ({time.monotonic() - start:.0f} s)", flush=True)

    killed = sum(1 for _, o in results if o == "killed")
    print(f"\n{killed} of {len(results)} mutations killed")
    for mu, outcome in results:
        if outcome != "killed":
            print(f"  {outcome}: {mu['id']} ({mu['file']}): {mu['why']}")
    # Leave the scratch build as the tree is, for the next run's incremental build.
    run(["cmake", "--build", build, "-j", JOBS], SCRATCH, os.path.join(logs, "restore-build.log"))
    return 0 if killed == len(results) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
