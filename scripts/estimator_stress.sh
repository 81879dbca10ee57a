#!/usr/bin/env bash
# Estimator under random and hostile input (issue 5 item 5): ESTIMATOR_STEPS random valid reads,
# then as many with 20 % bad ones (NaN, ±inf, RSSI/phase/frequency out of range, non-finite
# times) mixed in, per filter kind; every estimate and every hypothesis checked after every read
# (see tests/estimator_robustness.rs). Prints steps, estimates, refusals = the bank's counter.
#
#   scripts/estimator_stress.sh                        # 10,000,000 + 10,000,000, MHUKF and MHEKF
#   ESTIMATOR_STEPS=1000000 ESTIMATOR_KINDS=mhukf scripts/estimator_stress.sh
set -euo pipefail
cd "$(dirname "$0")/.."
export ESTIMATOR_STEPS=${ESTIMATOR_STEPS:-10000000}
cargo test --locked --test estimator_robustness -- --ignored --nocapture --exact estimator_stress 2>&1 |
    grep -v -E '^(running|test result|$)|Running|Finished|Compiling'
