#!/usr/bin/env bash
# All of rgc's tests: set-up (scripts/setup.sh), the C++ suite under ctest, then pytest against the
# installed package. Exits non-zero if anything fails.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
JOBS="$(nproc 2>/dev/null || echo 2)"
cmake -S . -B build/tests -DRGC_BUILD_TESTS=ON -DRGC_BUILD_PYTHON=OFF -DCMAKE_BUILD_TYPE=Release
cmake --build build/tests -j "$JOBS"
ctest --test-dir build/tests --output-on-failure -j "$JOBS"
.venv/bin/python -m pytest -q tests/python "$@"
