#!/usr/bin/env bash
# The GPU check (docs/benchmarks.md, "On a GPU"): π0.5 and GR00T at full size with random weights (no
# download) timed beside ψ + one π_F step on one GPU; writes the JSON report with overhead_vs_backend.
#
#   bash scripts/gpu_check.sh [REPORT.json] [--device cuda|cpu] [--tiny] [--deadline-s S] [--backend NAME]...
#                             [--overwrite]   (an existing report is refused without it)
#
# The report goes to $OUT/gpu_check.json when $OUT is set, else to REPORT.json (the first argument).
# Refuses (exit 2) without a CUDA device unless given --device cpu --tiny (the CPU test of this script).
# The run is time-boxed at --deadline-s (default 450 s) and killed at 470 s (under 8 min in all); the
# report is rewritten after every step, so it always holds what was measured. Needs the repository's .venv.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-8}"
export HF_HUB_OFFLINE=1
export TOKENIZERS_PARALLELISM=false

if [[ -n "${OUT:-}" ]]; then
    if [[ $# -gt 0 && "$1" != -* ]]; then
        echo "gpu_check.sh: \$OUT is set, so the report goes to \$OUT/gpu_check.json; drop the path $1" >&2
        exit 2
    fi
    report="$OUT/gpu_check.json"
elif [[ $# -gt 0 && "$1" != -* ]]; then
    report="$1"
    shift
else
    echo "gpu_check.sh: no report path: set \$OUT or give REPORT.json as the first argument" >&2
    exit 2
fi
if [[ ! -x .venv/bin/python ]]; then
    echo "gpu_check.sh: $ROOT/.venv/bin/python not found (bootstrap the venv with scripts/bootstrap.sh)" >&2
    exit 2
fi
exec timeout -k 5 470 .venv/bin/python -m fp2.bench.gpu_check "$report" "$@"
