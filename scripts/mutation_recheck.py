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


def survivors(mutants: Path, unchecked: bool = True) -> list[tuple[Path, str]]:
    """``(meta file, mutant name)`` of every mutant whose last result is one of :data:`RECHECKED`
    (without ``unchecked``: not the mutants an interrupted run never checked)."""
    found = []
    for meta in sorted(mutants.rglob("*.py.meta")):
        codes = json.loads(meta.read_text())["exit_code_by_key"]
        found += [(meta, name) for name, code in codes.items()
                  if code in RECHECKED and (unchecked or code is not None)]
    return found


def run_one(name: str, tests: list[str], timeout: int, failed_ids: Path | None = None) -> int:
    """Exit code of the tests with mutant ``name`` switched on, in a forked child; with
    ``failed_ids``, the node ids of the failing tests are written there (one per line)."""
    pid = os.fork()
    if pid == 0:  # the child: never returns
        signal.alarm(timeout)
        from mutmut.mutation.trampoline import set_mutant_under_test

        set_mutant_under_test(name)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        import pytest

        class FailedIds:
            ids: list[str] = []

            def pytest_runtest_logreport(self, report) -> None:
                if report.failed:
                    self.ids.append(report.nodeid)

        collector = FailedIds()
        stop = [] if failed_ids is not None else ["-x"]
        code = pytest.main([*stop, "-q", "-p", "no:cacheprovider", "-p", "no:randomly",
                            "-m", "not browser and not slow", *tests], plugins=[collector])
        if failed_ids is not None:
            failed_ids.write_text("".join(f"{i}\n" for i in collector.ids))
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
    parser.add_argument("--checked-only", action="store_true",
                        help="leave the mutants an interrupted run never checked as they are")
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
    todo = survivors(mutants, unchecked=not args.checked_only)
    os.chdir(mutants)
    sys.path.insert(0, str(mutants))
    import pytest  # noqa: F401 -- warm: every child inherits the imports

    import workbench  # noqa: F401

    # A test that fails without any mutant (it needs code newer than the copy) would count every
    # survivor as killed: it is left out, and said so.
    failed = args.scratch / "recheck-clean-failures.txt"
    clean = run_one("", args.tests, 10 * args.timeout, failed_ids=failed)
    left_out = failed.read_text().split() if failed.is_file() else []
    if clean not in (0, 1) or (clean == 1 and not left_out):
        print(f"the tests fail to run on the copy's unmutated code (exit {clean})", file=sys.stderr)
        return 1
    for node in left_out:
        print(f"left out (fails on the copy's unmutated code): {node}", file=sys.stderr)
    args.tests = [*args.tests, *(f"--deselect={node}" for node in left_out)]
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
