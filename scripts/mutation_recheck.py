"""Check the surviving mutants of a kept mutmut copy again, against the repository's tests now.

``scripts/mutation.sh --recheck SCRATCH_REPO TARGET`` runs this after a full run, when tests were
added since: a full run of a large target takes an hour on two cores, the survivors a few minutes.
Only the target's test files that are new or changed since the run are copied from the
repository into the copy's ``mutants/tests`` and run (every survivor passed the others already);
for each survivor (survived, no tests, suspicious or not checked), a child forked from this warm
process (pytest, numpy and the package already imported) switches the mutant on and runs them
until the first failure (once they are seen to pass with no mutant). A failure kills the
mutant, and its exit code is written into the copy's mutmut results, so that ``mutation.sh
--rescore`` (run right after) counts it. A child that runs longer than ``--timeout`` seconds
counts as a timeout (killed), as in mutmut.

Usage: ``python scripts/mutation_recheck.py SCRATCH_REPO REPO TEST_FILE... [--timeout 120]``
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import sys
from pathlib import Path

RECHECKED = {0: "survived", 5: "no tests", 33: "no tests", 35: "suspicious", None: "not checked"}
"""mutmut exit codes of the mutants worth checking again."""
KILLED, TIMEOUT = 1, 36


def survivors(mutants: Path) -> list[tuple[Path, str]]:
    """``(meta file, mutant name)`` of every mutant whose last result is one of :data:`RECHECKED`."""
    found = []
    for meta in sorted(mutants.rglob("*.py.meta")):
        codes = json.loads(meta.read_text())["exit_code_by_key"]
        found += [(meta, name) for name, code in codes.items() if code in RECHECKED]
    return found


def run_one(name: str, tests: list[str], timeout: int) -> int:
    """Exit code of the tests with mutant ``name`` switched on, in a forked child."""
    pid = os.fork()
    if pid == 0:  # the child: never returns
        signal.alarm(timeout)
        from mutmut.mutation.trampoline import set_mutant_under_test

        set_mutant_under_test(name)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        import pytest

        code = pytest.main(["-x", "-q", "-p", "no:cacheprovider", "-p", "no:randomly",
                            "-m", "not browser and not slow", *tests])
        os._exit(int(code))
    _, status = os.waitpid(pid, 0)
    if os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGALRM:
        return TIMEOUT
    return os.waitstatus_to_exitcode(status)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scratch", type=Path, help="the kept copy (holds mutants/)")
    parser.add_argument("repo", type=Path, help="the repository whose tests are used")
    parser.add_argument("tests", nargs="+", help="test files, relative to the repository")
    parser.add_argument("--timeout", type=int, default=120, help="seconds per mutant")
    args = parser.parse_args(argv)
    mutants = args.scratch / "mutants"
    changed = [test for test in args.tests if not (mutants / test).is_file()
               or (mutants / test).read_bytes() != (args.repo / test).read_bytes()]
    if not changed:
        print("no test file is new or changed since the run: nothing to check again")
        return 0
    print(f"checking the survivors again against {' '.join(changed)}", file=sys.stderr)
    for test in changed:
        shutil.copy2(args.repo / test, mutants / test)
    args.tests = changed
    todo = survivors(mutants)
    os.chdir(mutants)
    sys.path.insert(0, str(mutants))
    import pytest  # noqa: F401 -- warm: every child inherits the imports

    import workbench  # noqa: F401

    clean = run_one("", args.tests, args.timeout)
    if clean != 0:  # a failure without any mutant would count every survivor as killed
        print(f"the tests {' '.join(args.tests)} fail (exit {clean}) on the copy's unmutated code "
              "(do they need code newer than the copy?); nothing was changed", file=sys.stderr)
        return 1
    killed: dict[Path, dict[str, int]] = {}
    for number, (meta, name) in enumerate(todo, 1):
        code = run_one(name, args.tests, args.timeout)
        if code in (KILLED, TIMEOUT):
            killed.setdefault(meta, {})[name] = code
        print(f"\r{number}/{len(todo)} rechecked, {sum(map(len, killed.values()))} killed",
              end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)
    for meta, codes in killed.items():
        data = json.loads(meta.read_text())
        data["exit_code_by_key"].update(codes)
        meta.write_text(json.dumps(data))
    print(f"rechecked {len(todo)} surviving mutants: {sum(map(len, killed.values()))} now killed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
