#!/usr/bin/env bash
# Sets everything up and passes every test: the release build under ctest, the same tests
# under AddressSanitizer + UndefinedBehaviorSanitizer, then each fuzz target for a while.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh

fuzz_seconds=${TRUNNION_FUZZ_SECONDS:-10}

echo "== release build and tests"
cmake --preset release >/dev/null
cmake --build --preset release
ctest --preset release | tee build/release/ctest.log

echo "== ASan + UBSan build and tests"
cmake --preset asan >/dev/null
cmake --build --preset asan
ctest --preset asan | tee build/asan/ctest.log

echo "== fuzz targets, ${fuzz_seconds}s each"
cmake --preset fuzz >/dev/null
cmake --build --preset fuzz --target fuzzers
for fuzzer in build/fuzz/tests/fuzz/*_fuzz; do
  name=$(basename "$fuzzer" _fuzz)
  work=build/fuzz/corpus/$name
  mkdir -p "$work"
  "$fuzzer" -max_total_time="$fuzz_seconds" -print_final_stats=1 "$work" "tests/fuzz/corpus/$name" 2>build/fuzz/$name.log \
    || { tail -50 build/fuzz/$name.log; echo "fuzz target $name failed"; exit 1; }
  echo "fuzz $name: $(sed -n 's/^stat::number_of_executed_units: *//p' build/fuzz/$name.log) inputs in ${fuzz_seconds}s, no crash"
done
fuzzers=$(ls build/fuzz/tests/fuzz/*_fuzz | wc -l)
ran=$(cat build/release/ctest.log build/asan/ctest.log | sed -n 's/.*tests passed, 0 tests failed out of \([0-9]*\)$/\1/p' | awk '{ n += $1 } END { print n + 0 }')
echo "tests: $((ran + fuzzers)) passed, 0 failed"
