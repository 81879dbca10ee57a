#!/usr/bin/env bash
# The whole accuracy matrix of issue 27 (tests/common/matrix.rs): 6 trajectories × 4 read rates
# × 2 phase noises, the shipped bank against an oracle EKF told the truth, 20 fixed-seed runs per
# case. Prints the table (errors in mm) and its summary; fails if a case misses a requirement
# (mean error ≤ 1.25 × the oracle's, no worst error over 5 cm after 5 s, final error ≤ 1 cm).
#
#   scripts/accuracy_matrix.sh
#   M6E_MATRIX_RUNS=50 scripts/accuracy_matrix.sh      # more runs per case
#   M6E_MATRIX_HYPOTHESES=200 scripts/accuracy_matrix.sh   # the bank with n_f = 200
set -euo pipefail
cd "$(dirname "$0")/.."
M6E_MATRIX=full cargo test --release --locked --test accuracy_matrix -- \
    --nocapture --test-threads 1 --exact full_matrix_meets_the_requirements 2>&1 |
    grep -v -E '^(running|test result|$)|Running|Finished|Compiling'
