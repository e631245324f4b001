#!/usr/bin/env bash
# Summary of a libFuzzer run: executions, executions per second, coverage (cov/ft), corpus,
# and the findings of the run, each replayed with the gcc build (no libFuzzer) and grouped by
# the first message of the checker or the sanitizers (numbers folded).
# Usage: summary.sh LOG STATUS SECONDS FINDINGS_DIR MARKER REPLAY COVLOG
#   STATUS, SECONDS: the fuzzer's exit status and run time; MARKER: a file made before the
#   run (findings newer than it are this run's); COVLOG: the fuzzer run once over the final
#   corpus (-runs=0), for the coverage at the end. Exits non-zero on a finding or a failure.
log=$1 status=$2 secs=$3 dir=$4 marker=$5 replay=$6 covlog=$7
last=$(grep -E '^#[0-9]+' "$log" | tail -1)
field() { sed -nE "s/.*[ \t]$1:? ([0-9]+).*/\1/p" <<<"$2"; }
execs=$(sed -nE 's/^#([0-9]+).*/\1/p' <<<"$last")
echo "fuzz: ${execs:-0} executions in $secs s, $((${execs:-0} / (secs > 0 ? secs : 1))) exec/s," \
     "cov $(field cov "$last") ft $(field ft "$last"), corpus $(field corp "$last") inputs (log: $log)"
inited=$(grep -m1 -E '^#[0-9]+[[:space:]]+INITED' "$covlog")
edges=$(sed -nE 's/.*Loaded 1 modules +\(([0-9]+) inline 8-bit counters.*/\1/p' "$covlog" | head -1)
[ -z "$inited" ] || echo "fuzz: coverage of the final corpus: cov $(field cov "$inited") of $edges" \
    "edges (firmware and harness), ft $(field ft "$inited"), $(field corp "$inited") inputs"
mapfile -t found < <(find "$dir" -maxdepth 1 -type f -newer "$marker" \
                       \( -name 'crash-*' -o -name 'timeout-*' -o -name 'oom-*' -o -name 'leak-*' \) | sort)
if [ "${#found[@]}" -gt 0 ]; then
    echo "fuzz: ${#found[@]} finding(s) in $dir, by kind (count, message, one input):"
    for f in "${found[@]}"; do
        msg=$(timeout 60 "$replay" "$f" 2>&1 | grep -m1 -E 'fuzz checker:|runtime error:|ERROR: (Address|Leak)Sanitizer' |
              sed -E 's/^==[0-9]+== ?//; s/^==== //')
        printf '%s\t%s\n' "$(sed -E 's/-?[0-9]+(\.[0-9]+)?(e[-+]?[0-9]+)?/N/g' <<<"${msg:-no message on replay (${f##*/}: timeout or memory?)}")" "$f"
    done | sort | awk -F'\t' '
        { key = $1; who = "" }
        match(key, /^fuzz checker: [^:]+: /) {  # one rule, the commands it caught
            who = substr(key, 15, RLENGTH - 16); key = "fuzz checker: " substr(key, RLENGTH + 1) }
        { n[key]++; if (!(key in ex)) ex[key] = $2
          if (who != "" && index(" " cmds[key] ",", " " who ",") == 0) cmds[key] = cmds[key] " " who "," }
        END { for (k in n) printf "%6d  %s%s  (%s)\n", n[k], k,
                  cmds[k] == "" ? "" : "  [" substr(cmds[k], 2, length(cmds[k]) - 2) "]", ex[k] }' |
        sort -rn
    echo "fuzz: reproduce one with $replay FILE"
    exit 1
fi
if [ "$status" -ne 0 ]; then
    echo "fuzz: the fuzzer exited with status $status"
    tail -20 "$log"
    exit 1
fi
echo "fuzz: no finding"
