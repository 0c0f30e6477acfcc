#!/usr/bin/env bash
# The newcomer's path: clones this repository's HEAD into a fresh directory with its own, empty
# target directory, then runs the README's two commands in a newcomer's order, timing each, and
# lists the crates the test command compiles that the run command had not (it should be the
# workspace's own crates and what the tests add, nothing of rerun's or rapier's tree); then every
# command of the getting-started page as written (docs/getting-started.md, through
# scripts/docs/check_snippets.py: the Python install and run, a benchmark row, the docs build),
# timed.
#
# Usage: scripts/newcomer.sh [WORKDIR]     (default: a new directory under ${TMPDIR:-/tmp})
# Env:   NEWCOMER_PAGE  also write the summary as a results page there (docs/results/newcomer.md),
#                       with the date, commit and machine it was measured on
# Crates already in ~/.cargo/registry are not downloaded again; everything is compiled.
# Headless: the run command's viewer falls back to a saved .rrd as on any machine without a
# display. Writes WORKDIR/{run,test}.log and prints a summary.
set -euo pipefail
src="$(cd "$(dirname "$0")/.." && pwd)"
work="${1:-$(mktemp -d "${TMPDIR:-/tmp}/ibuvs-newcomer.XXXXXX")}"
mkdir -p "$work"
git clone --quiet --no-hardlinks "$src" "$work/repo"
cd "$work/repo"
unset CARGO_TARGET_DIR
export CARGO_TERM_COLOR=never

timed() {
    local log=$1
    shift
    local t0 rc=0
    t0=$(date +%s.%N)
    "$@" >"$log" 2>&1 || rc=$?
    awk -v a="$t0" -v b="$(date +%s.%N)" 'BEGIN { s = b - a; printf "%d min %02d s (%.0f s)", s / 60, s % 60, s }'
    return "$rc"
}

# Everything below is also the summary (the page, with NEWCOMER_PAGE).
exec 3>&1 > >(tee "$work/summary.txt")
tee_pid=$!
page="${NEWCOMER_PAGE:+$(realpath -m "$src/$NEWCOMER_PAGE")}"
commit=$(git rev-parse --short HEAD)
load0=$(cut -d' ' -f1-3 /proc/loadavg)
echo "clone: $work/repo at $commit; $(nproc) cores; load $load0"
run_time=$(timed "$work/run.log" cargo run --bin testbed -- --scenario eth_cam2) || {
    echo "run command FAILED after $run_time; see $work/run.log"
    exit 1
}
echo "run command  (cargo run --bin testbed -- --scenario eth_cam2): $run_time"
test_time=$(timed "$work/test.log" ./scripts/test.sh) || {
    echo "test command FAILED after $test_time; see $work/test.log"
    exit 1
}
echo "test command (./scripts/test.sh): $test_time"
page_time=$(timed "$work/page.log" python3 scripts/docs/check_snippets.py --only docs/getting-started.md) || {
    echo "getting-started page FAILED after $page_time; see $work/page.log"
    exit 1
}
echo "getting-started page (every command as written): $page_time"
grep -E '^(passed|FAILED|snippets:)' "$work/page.log" | sed 's/^/  /'
echo "crates the test command compiled after the run command:"
grep -E '^\s*Compiling ' "$work/test.log" | awk '{ print $2 }' | sort -u | tr '\n' ' '
echo
grep -E '^test result:' "$work/test.log" | awk '{ p += $4; f += $6 } END { printf "tests: %d passed, %d failed\n", p, f }'
grep -E '^(=+ )?[0-9]+ (passed|failed)' "$work/test.log" | tail -1 || true
exec 1>&3
wait "$tee_pid" 2>/dev/null || true
[ -z "$page" ] || {
    cpu=$(awk -F': ' '/model name/ { print $2; exit }' /proc/cpuinfo)
    {
        echo "# A newcomer's path"
        echo
        echo "From a fresh clone with an empty target directory: the README's run command, its test"
        echo "command, then every command of [getting started](../getting-started.md) as written."
        echo
        echo "- **Command**: \`NEWCOMER_PAGE=docs/results/newcomer.md scripts/newcomer.sh\` (it writes this page)."
        echo "- **Provenance**: $(date -u +%Y-%m-%d), commit $commit, $(uname -m), $(nproc) cores ($cpu),"
        echo "  load average $load0 at the start, $(cut -d' ' -f1-3 /proc/loadavg) at the end (other work shares"
        echo "  the cores: the times are a loaded machine's)."
        echo
        echo '```text'
        cat "$work/summary.txt"
        echo '```'
    } >"$page"
    echo "wrote $page" >&2
}

