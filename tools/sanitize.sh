#!/usr/bin/env bash
# The C++ core under AddressSanitizer + UndefinedBehaviorSanitizer (issue 15; `make sanitize`, run by .ci/run):
#   1. builds the core, padpose_selftest, the fuzz target and the Python module with both sanitizers, with
#      clang and libFuzzer when they are there (Debian: clang libclang-rt-14-dev), else with gcc and the fuzz
#      target's seeded random driver;
#   2. runs padpose_selftest;
#   3. runs the fuzz target on the committed corpus (cpp/fuzz/corpus and cpp/fuzz/found.tar.gz; what it finds new
#      is kept in BUILD/fuzz-corpus, never in the repository), each input limited to 10 s and 1 GB: with FUZZ_RUNS
#      set, that many inputs from the fixed seed FUZZ_SEED (default 1), the same inputs on every run (what CI runs:
#      a gate that gives the same answer for the same code); else for FUZZ_SECONDS from a new seed each time (the
#      exploring run, `make fuzz`, that looks for new failures);
#   4. runs the bindings smoke test: tests/test_core_inputs.py through the sanitized padpose._core.
# Prints one line per step with its counts. Usage: tools/sanitize.sh [FUZZ_SECONDS (default 60)]
# Environment: BUILD (default build-sanitize), JOBS (default 2), PYTHON (default .venv/bin/python), FUZZ_RUNS and
# FUZZ_SEED (above). Example: FUZZ_RUNS=6000 tools/sanitize.sh (CI); tools/sanitize.sh 1800 (half an hour exploring).
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
secs=${1:-60}
build=${BUILD:-build-sanitize}
jobs=${JOBS:-2}
py=${PYTHON:-.venv/bin/python}
[ -x "$py" ] || py=$(command -v python3)
t0=$(date +%s)

fuzz=OFF
cxx=${CXX:-}
if [ -z "$cxx" ] && command -v clang++ >/dev/null; then
    probe=$(mktemp -d)
    echo 'extern "C" int LLVMFuzzerTestOneInput(const unsigned char*, unsigned long) { return 0; }' > "$probe/p.cpp"
    if clang++ -fsanitize=fuzzer,address,undefined "$probe/p.cpp" -o "$probe/p" 2>/dev/null; then
        cxx=clang++
        fuzz=ON
    fi
    rm -rf "$probe"
fi
cxx=${cxx:-g++}
echo "sanitize: $cxx, libFuzzer $fuzz, build folder $build"

# -O1 keeps the sanitized build quick to compile and the fuzzing fast; no LTO (pybind11's) under the sanitizers.
cmake -S . -B "$build" -DCMAKE_CXX_COMPILER="$cxx" -DCMAKE_BUILD_TYPE=RelWithDebInfo \
      "-DCMAKE_CXX_FLAGS_RELWITHDEBINFO=-O1 -gline-tables-only" -DCMAKE_INTERPROCEDURAL_OPTIMIZATION=OFF \
      -DPython_EXECUTABLE="$py" -DPADPOSE_BUILD_TESTS=ON -DPADPOSE_BUILD_PYTHON=ON -DPADPOSE_ASAN=ON \
      -DPADPOSE_FUZZ=$fuzz >/dev/null
nice -n 10 cmake --build "$build" -j"$jobs" >/dev/null
t1=$(date +%s)
echo "sanitize: built in $((t1 - t0)) s"

export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=0:abort_on_error=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
"$build/padpose_selftest" > "$build/selftest.log" 2>&1 || { tail -40 "$build/selftest.log"; exit 1; }
echo "sanitize: padpose_selftest: $(tail -1 "$build/selftest.log") under ASan + UBSan"

# The corpus: the seeds (cpp/fuzz/corpus) and libFuzzer's earlier finds (cpp/fuzz/found.tar.gz, unpacked by CMake
# into BUILD/fuzz-found); this run's new finds go to BUILD/fuzz-corpus (a maintainer merges them in: see cpp/fuzz/README.md).
mkdir -p "$build/fuzz-corpus"
n_corpus=$(( $(ls cpp/fuzz/corpus | wc -l) + $(ls "$build/fuzz-found" | wc -l) ))
runs_given=${FUZZ_RUNS:-}
seed=${FUZZ_SEED:-1}
if [ -n "$runs_given" ]; then
    budget="-runs=$runs_given -seed=$seed"
    what="fixed seed $seed"
else
    seed=$(date +%s)
    budget="-max_total_time=$secs -seed=$seed"
    what="$secs s, seed $seed"
fi
if [ "$fuzz" = ON ]; then
    # shellcheck disable=SC2086
    (cd "$build" && ./padpose_fuzz $budget -timeout=10 -rss_limit_mb=2048 -malloc_limit_mb=1024 \
        -max_len=2048 -print_final_stats=1 fuzz-corpus fuzz-found "$root/cpp/fuzz/corpus" > fuzz.log 2>&1) \
        || { grep -v "^#\|NEW_FUNC" "$build/fuzz.log" | tail -60; echo "sanitize: the fuzz target failed (its input: $build/crash-*, timeout-*, oom-*)"; exit 1; }
    runs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$build/fuzz.log")
    cov=$(grep -o 'cov: [0-9]*' "$build/fuzz.log" | tail -1)
    echo "sanitize: padpose_fuzz (libFuzzer): $runs inputs ($what) from $n_corpus corpus files, $cov, 0 failures"
else
    if [ -n "$runs_given" ]; then budget="-runs=$runs_given -seed=$seed"; else budget="-max_total_time=$secs -runs=100000000 -seed=$seed"; fi
    # shellcheck disable=SC2086
    "$build/padpose_fuzz" $budget "$build/fuzz-found" cpp/fuzz/corpus \
        > "$build/fuzz.log" 2>&1 \
        || { tail -40 "$build/fuzz.log"; exit 1; }
    echo "sanitize: $(tail -1 "$build/fuzz.log")"
fi

# The module is sanitized, the interpreter is not: the sanitizer runtime is preloaded.
if [ "$cxx" = clang++ ]; then
    rt=$(clang++ -print-file-name=libclang_rt.asan-x86_64.so)
else
    rt=$(g++ -print-file-name=libasan.so):$(g++ -print-file-name=libubsan.so)
fi
LD_PRELOAD="$rt" PYTHONPATH="$build/python" "$py" -m pytest -q -p no:cacheprovider tests/test_core_inputs.py \
    > "$build/bindings.log" 2>&1 || { tail -60 "$build/bindings.log"; exit 1; }
echo "sanitize: bindings smoke test (tests/test_core_inputs.py): $(tail -1 "$build/bindings.log") under ASan + UBSan"
echo "sanitize: done in $(( $(date +%s) - t0 )) s"
