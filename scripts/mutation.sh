#!/usr/bin/env bash
# Mutation testing (mutmut) of the numerical core, the Session and the event log against the fast
# tests that exercise each. Not part of CI: it takes tens of minutes on 2 cores.
#
#   scripts/mutation.sh [model] [session] [events]      (default: all three)
#   scripts/mutation.sh --rescore SCRATCH_REPO TARGET     (score a kept copy again)
#   scripts/mutation.sh --recheck SCRATCH_REPO TARGET     (its survivors against today's tests)
#
# Each target runs in its own scratch copy of the working tree (uncommitted changes included; the
# repository itself is never touched), with ../shared linked beside it so the pbdlib conformance
# tests find their data. For each target it prints the survivors with their diffs, then the score:
#   killed / (mutants - skipped - equivalent), timeouts counted as killed,
# where the equivalent mutants are those listed in scripts/mutation-equivalent.txt (matched on the
# function and the mutated line, so the list survives unrelated edits; a listed mutant that no
# longer exists or is killed is reported as stale).
#
# Environment: PYTHON (default .venv/bin/python, which needs the `mutation` extra), MUTATION_SHARED
# (the folder holding data/pbdlib, default ../shared),
# MUTATION_JOBS (parallel mutants, default: number of CPUs), MUTATION_CHECKED_ONLY=1 (--recheck
# leaves the mutants an interrupted run never checked alone), MUTATION_KEEP=1 keeps the scratch
# copies (their path is printed; `cd` there and run `python -m mutmut show NAME` or `browse`).
set -euo pipefail

repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
python=${PYTHON:-$repo/.venv/bin/python}
jobs=${MUTATION_JOBS:-$(nproc)}
equivalent=$repo/scripts/mutation-equivalent.txt

if ! "$python" -c "import mutmut" 2>/dev/null; then
    echo "mutation.sh: mutmut is not installed for $python; run: $python -m pip install -e '.[mutation]'" >&2
    exit 2
fi

# score DIR TARGET: classify the mutants of the mutmut run in DIR, print the survivors (with their
# diffs) on stderr and the score line on stdout
score() {
    (cd "$1" && "$python" - "$equivalent" "$2" <<'EOF'
"""Classify the mutants of this run; print survivors (with diffs) and the score line."""
import re, subprocess, sys
equivalent_file, target = sys.argv[1:]
out = subprocess.run([sys.executable, "-m", "mutmut", "results", "--all", "true"],
                     capture_output=True, text=True, check=True).stdout
status = dict(re.findall(r"^\s+(\S+): (.+)$", out, flags=re.M))

def key(name: str) -> tuple[str, str]:
    """(module.function, mutated line) of a mutant, stable across unrelated edits."""
    diff = subprocess.run([sys.executable, "-m", "mutmut", "show", name],
                          capture_output=True, text=True).stdout
    added = [l[1:].strip() for l in diff.splitlines() if l.startswith("+") and not l.startswith("+++")]
    function = re.sub(r"__mutmut_\d+$", "", name).replace("x_", "", 1).replace("xǁ", "").replace("ǁ", ".")
    return function, (added[0] if added else ""), diff

listed = []
try:
    for raw in open(equivalent_file, encoding="utf-8"):
        if raw.strip() and not raw.startswith("#"):
            function, rest = raw.rstrip("\n").split(" | ", 1)
            line, reason = rest.rsplit(" | ", 1)  # the mutated line itself may hold " | "
            listed.append((function.strip(), line.strip(), reason.strip()))
except FileNotFoundError:
    pass
counts = {}
for s in status.values():
    counts[s] = counts.get(s, 0) + 1
survivors = [n for n, s in status.items() if s in ("survived", "no tests", "suspicious", "not checked")]
used = set()
real = []
from concurrent.futures import ThreadPoolExecutor  # one `mutmut show` process per survivor
with ThreadPoolExecutor(max_workers=4) as pool:
    checked = [n for n in survivors if status[n] != "not checked"]
    keys = dict(zip(checked, pool.map(key, checked)))
for name in survivors:
    if status[name] == "not checked":
        real.append((name, status[name], ""))
        continue
    function, line, diff = keys[name]
    match = next((i for i, (f, l, _) in enumerate(listed) if f == function and l == line), None)
    if match is None:
        real.append((name, status[name], diff))
    else:
        used.add(match)
for name, s, diff in real:
    if s == "not checked":
        continue
    print(f"--- SURVIVED ({s}) {name}", file=sys.stderr)
    print(diff.strip(), file=sys.stderr)
for i, (f, l, _) in enumerate(listed):
    if i not in used and f.startswith({"model": "workbench.model.", "session": "workbench.session.",
                                       "events": "workbench.recording.events."}[target]):
        print(f"note: equivalent-list entry not matched (stale?): {f} | {l}", file=sys.stderr)
unchecked = counts.get("not checked", 0)
if unchecked:
    print(f"warning: {unchecked} mutants were not checked (an interrupted run?); they count as survivors",
          file=sys.stderr)
total = len(status)
skipped = counts.get("skipped", 0)
killed = counts.get("killed", 0) + counts.get("timeout", 0)
n_equivalent = len(survivors) - len(real)
scored = total - skipped - n_equivalent
score = 100.0 * killed / scored if scored else 0.0
print(f"{target}: {score:.1f}% killed ({killed} of {scored} non-equivalent; {total} mutants, "
      f"{n_equivalent} equivalent, {skipped} skipped, {len(real)} surviving)")
if unchecked:
    checked = scored - unchecked
    print(f"{target} (partial, {unchecked} mutants not checked): {100.0 * killed / max(checked, 1):.1f}% "
          f"of the {checked} checked non-equivalent mutants killed")
EOF
    )
}

# `--rescore DIR TARGET`: score a kept scratch copy again (e.g. after `python -m mutmut run NAMES`
# there with new tests copied in)
if [ "${1:-}" = --rescore ]; then
    score "$2" "$3"
    exit
fi

# the tests of each target: the fast ones that exercise it (browser and slow tests excluded)
tests_for() {
    (cd "$repo" && case $1 in  # the globs name the repository's test files
    model) echo tests/test_model_*.py tests/test_reference_*.py tests/test_conformance_pbdlib.py \
        tests/test_paper_dust.py ;;
    session) echo tests/test_session*.py tests/test_execution*.py tests/test_replay_agreement.py \
        tests/test_reference_checks.py ;;
    events) echo tests/test_recording.py tests/test_recording_errors.py tests/test_recording_roundtrip.py \
        tests/test_recording_events.py tests/test_recording_retention.py ;;
    *) exit 1 ;;
    esac)
}

only_for() {
    case $1 in
    model) echo '"workbench/model/*.py"' ;;
    session)  # a module, or a package once it is split
        if [ -d "$repo/workbench/session" ]; then echo '"workbench/session/*.py"'; else echo '"workbench/session.py"'; fi ;;
    events) echo '"workbench/recording/events.py"' ;;
    esac
}

# `--recheck DIR TARGET`: check the survivors of a kept scratch copy again against the
# repository's tests of TARGET as they are now (after adding tests), then score it
if [ "${1:-}" = --recheck ]; then
    tests=$(tests_for "$3") || { echo "mutation.sh: unknown target '$3'" >&2; exit 2; }
    # shellcheck disable=SC2086
    "$python" "$repo/scripts/mutation_recheck.py" ${MUTATION_CHECKED_ONLY:+--checked-only} "$2" "$repo" $tests
    score "$2" "$3"
    exit
fi

targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(model session events)
status=0
summary=()
for target in "${targets[@]}"; do
    if ! tests=$(tests_for "$target"); then
        echo "mutation.sh: unknown target '$target'; choose from: model session events" >&2
        exit 2
    fi
    scratch=$(mktemp -d "${TMPDIR:-/tmp}/mutation-$target.XXXXXX")
    copy=$scratch/repo
    mkdir -p "$copy"
    (cd "$repo" && git ls-files -co --exclude-standard -z | xargs -0 cp --parents -t "$copy" 2>/dev/null || true)
    shared=${MUTATION_SHARED:-$repo/../shared}  # the pbdlib conformance data lives in shared/
    if [ -d "$shared" ]; then
        ln -s "$(cd "$shared" && pwd)" "$copy/shared"  # mutants/tests look at ../shared
    else
        echo "mutation.sh: no $shared: the pbdlib conformance tests will skip (set MUTATION_SHARED)" >&2
    fi
    existing_tests=()
    for file in $tests; do [ -f "$copy/$file" ] && existing_tests+=("\"$file\"")
    done
    # this target's mutmut section replaces the repository's defaults
    "$python" - "$copy/pyproject.toml" "$(only_for "$target")" "$(IFS=,; echo "${existing_tests[*]}")" <<'EOF'
import re, sys
path, only, tests = sys.argv[1:]
text = open(path).read()
text = re.sub(r"\n\[tool\.mutmut\]\n(?:(?!\n\[).)*", "\n", text, flags=re.S)
text += (
    "\n[tool.mutmut]\n"
    'source_paths = ["workbench/"]\n'
    f"only_mutate = [{only}]\n"
    'do_not_mutate = ["workbench/model/reference.py"]\n'  # the tests' loop-by-loop oracle
    'also_copy = ["static/"]\n'
    'pytest_add_cli_args = ["-p", "no:cacheprovider", "-m", "not browser and not slow"]\n'
    f"pytest_add_cli_args_test_selection = [{tests}]\n"
    # the limit is CPU seconds, so a loaded machine does not trip it: 8x the mutant's tests'
    # own time (+ 8 s) is plenty, where mutmut's default 30x (+ 30 s) spent hours on mutants
    # that loop forever (the robot's and the playback's stepping)
    "timeout_multiplier = 4.0\n"
)
open(path, "w").write(text)
EOF
    # a failing hypothesis test would shrink its example for a minute: a killed mutant needs no
    # minimal example, so the scratch copy's tests run without the shrink phase
    cat >>"$copy/tests/conftest.py" <<'CONFTEST'

from hypothesis import Phase, settings as _hypothesis_settings  # noqa: E402

_hypothesis_settings.register_profile(
    "mutation", phases=[Phase.explicit, Phase.reuse, Phase.generate], database=None
)
_hypothesis_settings.load_profile("mutation")
CONFTEST
    echo "== $target: mutating $(only_for "$target") against$(printf ' %s' "${existing_tests[@]}") ($copy)"
    if ! (cd "$copy" && "$python" -m mutmut run --max-children "$jobs" >"$scratch/run.log" 2>&1); then
        echo "mutation.sh: mutmut run failed for $target; see $scratch/run.log" >&2
        tail -30 "$scratch/run.log" >&2
        status=1
        continue
    fi
    line=$(score "$copy" "$target")
    echo "$line"
    summary+=("$line")
    if [ "${MUTATION_KEEP:-0}" != 1 ]; then rm -rf "$scratch"; else echo "   kept $copy"; fi
done
echo "== mutation scores"
printf '%s\n' "${summary[@]}"
exit $status
