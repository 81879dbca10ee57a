#!/usr/bin/env bash
# The whole accuracy matrix of issue 27 (tests/common/matrix.rs): 6 trajectories × 4 read rates
# × 2 phase noises, the shipped bank against an oracle EKF told the truth, 20 fixed-seed runs per
# case. Prints the table (errors in mm) and its summary; fails if a case misses a requirement
# (mean error ≤ 1.25 × the oracle's; no worst error over 5 cm after 5 s and final error ≤ 1 cm
# where the oracle meets those). Then bank = "paper" with the paper's settings for S1-S4 on
# their four trajectories, beside it.
#
#   scripts/accuracy_matrix.sh
#   M6E_MATRIX_RUNS=50 scripts/accuracy_matrix.sh      # more runs per case
#   M6E_MATRIX_HYPOTHESES=200 scripts/accuracy_matrix.sh   # the bank with n_f = 200
set -euo pipefail
cd "$(dirname "$0")/.."
# Both tests run, whatever the first says; the script fails if either does.
status=0
for t in full_matrix_meets_the_requirements paper_bank_beside_the_robust_one; do
    set +e
    M6E_MATRIX=full cargo test --release --locked --test accuracy_matrix -- \
        --nocapture --test-threads 1 --exact "$t" 2>&1 |
        grep -v -E '^(running|test result|$)|Running|Finished|Compiling|^ +[0-9]+: |^ +at '
    codes=("${PIPESTATUS[@]}")
    set -e
    [ "${codes[0]}" -eq 0 ] || status=1
done
exit "$status"
