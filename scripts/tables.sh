#!/usr/bin/env bash
# The paper's Table I / Table II analogues in sim, one command each: every demo, training and eval command
# (printed as it runs), then `fp2 report`, which writes OUT/tableN.json and OUT/tableN.md.
#
#   bash scripts/tables.sh --which 1|2 --out DIR [--quick | --tiny] [--overwrite] [--dry-run]
#
# Table I: tasks insert_peg, flip_box, wipe_curve, insert_ev_charger × backends toy, oracle × methods
#   foundation        `fp2 eval --no-fp2` (the stage-1 RFM alone, impedance only)
#   fp2               `fp2 eval` with π_F variant fp2
#   force_aware_rfm   the toy pre-trained (stage 0) and adapted (stage 1) with wrench_token=true, evaluated
#                     alone; the eval feeds it the measured wrench (toy only: the oracle reads no input)
#   force_policy_like `fp2 eval --regen` with π_F fp2_wrist+regen (wrist camera + denoising a_F)
#   The toy's two stage-0 models (with and without the wrench token) are pre-trained here on the same demos
#   of all four tasks with the same seed and steps, so the two differ only in the wrench token.
# Table II: flip_box on the toy (the shipped foundation adapted in stage 1): every π_F variant of
#   `fp2 train force-policy --variant`, each on the seen object and every held-out variant of the task
#   (+regen variants with `fp2 eval --regen`).
# Sizes: default = `fp2 pipeline`'s (40 demos per task, 25 trials); --quick = a smoke form for a reader
# (few demos, steps and trials; see docs/evaluation.md for its measured wall time); --tiny = the test
# suite's (one task or two variants, a handful of steps; its numbers mean nothing).
# Work files go to DIR/work; a re-run continues where an interrupted one stopped (finished steps are
# skipped); an existing table is refused unless --overwrite; --dry-run prints the commands and runs
# none. Needs the repository's .venv.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
FP2="$ROOT/.venv/bin/fp2"
PY="$ROOT/.venv/bin/python"
export MUJOCO_GL="${MUJOCO_GL:-egl}" OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"

usage() {
    echo "usage: scripts/tables.sh --which 1|2 --out DIR [--quick | --tiny] [--overwrite] [--dry-run]" >&2
    exit 2
}
which="" out="" size=full overwrite=() dry=0
while [[ $# -gt 0 ]]; do
    case "$1" in
        --which) which="${2:-}"; shift 2 ;;
        --out) out="${2:-}"; shift 2 ;;
        --quick) size=quick; shift ;;
        --tiny) size=tiny; shift ;;
        --overwrite) overwrite=(--overwrite); shift ;;
        --dry-run) dry=1; shift ;;
        *) echo "tables.sh: unknown argument $1" >&2; usage ;;
    esac
done
[[ "$which" == 1 || "$which" == 2 ]] || { echo "tables.sh: --which: expected 1 or 2, got '$which'" >&2; usage; }
[[ -n "$out" ]] || { echo "tables.sh: --out DIR is required" >&2; usage; }
for f in "$out/table$which.json" "$out/table$which.md"; do
    if [[ -e "$f" && ${#overwrite[@]} -eq 0 ]]; then
        echo "tables.sh: $f already exists; pass --overwrite to replace it" >&2
        exit 2
    fi
done

# --- sizes ------------------------------------------------------------------------------------------
TASKS=(insert_peg flip_box wipe_curve insert_ev_charger) BACKENDS=(toy oracle)
IMAGE=64 TOY=(--set image_size=64 --set d_model=64 --set num_layers=2 --set num_heads=4)  # fp2 pipeline's toy
PSI=() PI=() EVAL_SET=()
case "$size" in
    # TRIALS: Table I's, Table II's (72 evals); JOBS evals at a time, each with WORKERS trial processes
    full) EPISODES=40 PRETRAIN=1500 ADAPT=600 PSI_STEPS=600 POLICY=1500 TRIALS=(25 25) JOBS=1 WORKERS=2 ;;
    quick) EPISODES=6 PRETRAIN=150 ADAPT=80 PSI_STEPS=80 POLICY=200 TRIALS=(2 1) JOBS=2 WORKERS=1 ;;
    tiny)
        EPISODES=2 PRETRAIN=2 ADAPT=2 PSI_STEPS=2 POLICY=2 TRIALS=(1 1) JOBS=2 WORKERS=1 IMAGE=16
        TASKS=(insert_peg) BACKENDS=(toy) EVAL_SET=(--set episode_steps=40)
        TOY=(--set image_size=16 --set patch_size=4 --set d_model=32 --set num_layers=1 --set num_heads=2
             --set chunk_length=4 --set conv_channels=8 --set num_keypoints=4)
        PSI=(--set latent_dim=16 --set num_heads=2 --set decoder_dim=16) PI=(--set history_steps=10) ;;
esac
TRIALS="${TRIALS[$((which - 1))]}"
SEED=100000  # test worlds: seeds SEED … SEED + TRIALS − 1, never used for demos
W="$out/work"

# --- helpers ----------------------------------------------------------------------------------------
finished() { grep -qs '"state": "complete"' "$1/.fp2-output.json"; }
say() { printf '+ %s\n' "$*" >&2; }
step() {  # OUT_DIR CMD...: run CMD unless OUT_DIR holds its finished output
    local dir="$1"; shift
    if finished "$dir"; then return 0; fi
    say "$@"
    [[ $dry == 1 ]] && return 0
    mkdir -p "$(dirname "$dir")"
    "$@" >"$dir.log" 2>&1 || { echo "tables.sh: failed (log: $dir.log): $*" >&2; tail -5 "$dir.log" >&2; exit 1; }
}
EVALS=() EVAL_DIRS=()
queue_eval() {  # OUT_DIR fp2-eval-args...: evaluated later, JOBS at a time
    local dir="$1"; shift
    EVAL_DIRS+=("$dir")
    finished "$dir" && return 0
    [[ $dry == 1 ]] || mkdir -p "$(dirname "$dir")"
    EVALS+=("$(printf '%q ' "$FP2" eval --trials "$TRIALS" --seed "$SEED" --workers "$WORKERS" \
        ${EVAL_SET[@]+"${EVAL_SET[@]}"} --out "$dir" "$@")>$(printf '%q' "$dir.log") 2>&1")
}
run_evals() {
    local cmd
    for cmd in ${EVALS[@]+"${EVALS[@]}"}; do say "$cmd"; done
    if [[ ${#EVALS[@]} -gt 0 && $dry == 0 ]]; then
        # exit 255 stops xargs at the first failed eval (its log: the eval's --out + .log)
        printf '%s\0' "${EVALS[@]}" | xargs -0 -n 1 -P "$JOBS" bash -c 'eval "$1" || { echo "tables.sh: failed: $1" >&2; exit 255; }' _
    fi
}
demos() {  # TASK INDEX
    step "$W/demos/$1" "$FP2" demos --task "$1" --episodes "$EPISODES" --seed "$((1000 * $2))" \
        --image-size "$IMAGE" --out "$W/demos/$1"
}
train_stack() {  # RUN_DIR TASK VARIANT...: ψ on RUN_DIR/s1, then one π_F per variant
    local run="$1" task="$2" v; shift 2
    step "$run/s2" "$FP2" train compressor --adapted "$run/s1" --dataset "$W/demos/$task" --out "$run/s2" \
        --steps "$PSI_STEPS" --batch-size 32 --lr 1e-3 ${PSI[@]+"${PSI[@]}"}
    for v in "$@"; do
        step "$run/s3/$v" "$FP2" train force-policy --compressor "$run/s2" --dataset "$W/demos/$task" \
            --variant "$v" --out "$run/s3/$v" --steps "$POLICY" --batch-size 64 --lr 1e-3 ${PI[@]+"${PI[@]}"}
    done
}
adapt() {  # OUT BACKEND TASK [BASE]
    local base=(); [[ -n "${4:-}" ]] && base=(--base "$4")
    step "$1" "$FP2" adapt --backend "$2" ${base[@]+"${base[@]}"} --dataset "$W/demos/$3" --out "$1" \
        --steps "$ADAPT" --batch-size 32 --lr 1e-3 --lora-rank 16
}

# --- Table I ----------------------------------------------------------------------------------------
table1() {
    local i task backend run all=()
    for i in "${!TASKS[@]}"; do demos "${TASKS[$i]}" "$i"; all+=(--dataset "$W/demos/${TASKS[$i]}"); done
    if [[ " ${BACKENDS[*]} " == *" toy "* ]]; then
        step "$W/toy_s0" "$FP2" pretrain --backend toy "${all[@]}" --out "$W/toy_s0" --steps "$PRETRAIN" \
            --batch-size 32 --lr 1e-3 --seed 0 "${TOY[@]}"
        step "$W/toy_wrench_s0" "$FP2" pretrain --backend toy "${all[@]}" --out "$W/toy_wrench_s0" \
            --steps "$PRETRAIN" --batch-size 32 --lr 1e-3 --seed 0 "${TOY[@]}" --set wrench_token=true
    fi
    for backend in "${BACKENDS[@]}"; do
        for task in "${TASKS[@]}"; do
            run="$W/$backend/$task"
            adapt "$run/s1" "$backend" "$task" "$([[ $backend == toy ]] && echo "$W/toy_s0")"
            train_stack "$run" "$task" fp2 "fp2_wrist+regen"
            queue_eval "$W/eval/${backend}_${task}_foundation" --task "$task" --no-fp2 --adapted "$run/s1" \
                --demos "$W/demos/$task"
            queue_eval "$W/eval/${backend}_${task}_fp2" --task "$task" --force-policy "$run/s3/fp2"
            queue_eval "$W/eval/${backend}_${task}_force_policy_like" --task "$task" --regen \
                --force-policy "$run/s3/fp2_wrist+regen"
            if [[ $backend == toy ]]; then
                adapt "$run/s1_wrench" toy "$task" "$W/toy_wrench_s0"
                queue_eval "$W/eval/toy_${task}_force_aware_rfm" --task "$task" --no-fp2 \
                    --adapted "$run/s1_wrench" --demos "$W/demos/$task"
            fi
        done
    done
}

# --- Table II ---------------------------------------------------------------------------------------
table2() {
    local task=flip_box run="$W/toy/flip_box" variants objects v obj flag
    read -r -a variants <<<"$("$PY" -c 'from fp2.force_policy.config import FORCE_POLICY_VARIANTS as V; print(*V)')"
    read -r -a objects <<<"seen $("$PY" -c 'from fp2_plugins.mujoco.tasks import task_variants as t; print(*t("flip_box"))')"
    [[ $size == tiny ]] && variants=(fp2 "fp2_wrist+regen") objects=(seen color)
    demos "$task" 1
    adapt "$run/s1" toy "$task" "$("$PY" -c 'from fp2_adapters.toy.foundation import foundation_dir as f; print(f())')"
    train_stack "$run" "$task" "${variants[@]}"
    for v in "${variants[@]}"; do
        flag=(); [[ $v == *+regen ]] && flag=(--regen)
        for obj in "${objects[@]}"; do
            local where=(); [[ $obj != seen ]] && where=(--variant "$obj")
            queue_eval "$W/eval/${v/+/_}_$obj" --task "$task" --force-policy "$run/s3/$v" \
                ${flag[@]+"${flag[@]}"} ${where[@]+"${where[@]}"}
        done
    done
}

start=$(date +%s)
"table$which"
run_evals
if [[ $dry == 1 ]]; then
    say "$FP2" report --which "$which" --out "$out" ${overwrite[@]+"${overwrite[@]}"} "${EVAL_DIRS[@]}"
    exit 0
fi
"$FP2" report --which "$which" --out "$out" ${overwrite[@]+"${overwrite[@]}"} "${EVAL_DIRS[@]}"
echo "tables.sh: table $which ($size) in $(( $(date +%s) - start )) s" >&2
