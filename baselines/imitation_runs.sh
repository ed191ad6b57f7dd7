#!/usr/bin/env bash
# The student runs of RESULTS.md's "Imitation" section, one after the other (a finished run is skipped), then the
# test-suite scoring. Usage: bash baselines/imitation_runs.sh [PART]..., PART one of ideal-dagger, realistic-dagger,
# ideal-bc, realistic-bc, realistic-dagger-memory, realistic-dagger-memory-long, realistic-dagger-near-singular,
# realistic-dagger-mpc, realistic-dagger-mpc-near-singular, score
# (default: all but the two memory parts, the students with memory of the memory ablation, the near-singular
# students, trained on reference_distribution=near-singular and chosen on near-singular-validation, and the MPC's
# students, on the test references' distribution and near the singularities, in that order). The ideal DAgger runs use
# train.py's default imitation settings (ur3_gym.training.students: 10 rounds of 8000 gradient steps); for the two cores' time, the realistic DAgger
# runs 6 rounds of 4000 (SHORT below) and BC 3 rounds of the expert's episodes, 4000 steps each (BC_SHORT).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-runs/imitation}
ENVS=(UR3LineTracking-v0 UR3CircleTracking-v0 UR3FigureEightTracking-v0)
SEEDS=(0 1 2)
SHORT=(--rounds 6 --fit-steps 4000)
BC_SHORT=(--rounds 3 --fit-steps 4000)
# The memory ablation's students: the last 2 observations and the last 2 executed commands (RESULTS.md, "Memory").
MEMORY=(--frame-stack 2 --command-history 2)
MEMORY_ENVS=(UR3LineTracking-v0 UR3FigureEightTracking-v0)
# The teacher of the near-singular students: the privileged teacher with a tenth of the default damping and
# threshold (its adaptive DLS damps the wrist singularity's joint speeds away): on the first 25 realistic
# near-singular test references of the line it succeeds on 100 % (0.26 mm mean), the default on 28 % (4.5 mm).
NEAR_SINGULAR_TEACHER=privileged-clik:horizon=2,eps=0.01,damping=0.01
# The MPC's students (the realistic track's MPC, which reads the observation only): they read what it reads, the
# 10 previewed poses (train.py builds the env with the preview the expert declares), and its memory, the commands
# still in flight and the last observation; train.py's default budget (10 rounds of 8000 gradient steps), which took
# the line's validation median from 0.24 mm (SHORT) to 0.18 mm.
MPC_SEEDS=(${MPC_SEEDS:-0 1 2})

run() {  # run NAME ARGS...: train.py into $OUT/NAME unless it finished there
  local name=$1; shift
  if [[ -f $OUT/$name/status.json ]] && grep -q '"state": "finished"' "$OUT/$name/status.json"; then
    echo "skip $name (finished)"; return
  fi
  echo "== $name ($(date -Is), load $(cut -d' ' -f1-3 /proc/loadavg))"
  python train.py --sim kinematic --overwrite --out "$OUT/$name" "$@" > "$OUT/$name.log" 2>&1 \
    || { echo "failed: $name (see $OUT/$name.log)"; return 0; }
  tail -n 2 "$OUT/$name.log"
}

mkdir -p "$OUT"
for part in "${@:-ideal-dagger realistic-dagger ideal-bc realistic-bc score}"; do
  for p in $part; do
    case $p in
      ideal-dagger)
        for s in "${SEEDS[@]}"; do for env in "${ENVS[@]}"; do
          run "dagger_${env}_ideal_s$s" --algo dagger --env "$env" --expert privileged-clik:horizon=1 --seed "$s"
        done; done ;;
      ideal-bc)
        for env in "${ENVS[@]}"; do for s in "${SEEDS[@]}"; do
          run "bc_${env}_ideal_s$s" --algo bc --env "$env" --expert privileged-clik:horizon=1 --seed "$s" \
            "${BC_SHORT[@]}"
        done; done ;;
      realistic-dagger|realistic-bc)
        algo=${p#realistic-}
        if [[ $algo == bc ]]; then short=("${BC_SHORT[@]}"); else short=("${SHORT[@]}"); fi
        for env in "${ENVS[@]}"; do for s in "${SEEDS[@]}"; do
          run "${algo}_${env}_realistic_s$s" --algo "$algo" --env "$env" --env-kwargs realism=typical \
            --expert privileged-clik:horizon=2 --seed "$s" "${short[@]}"
        done; done ;;
      realistic-dagger-memory)
        for env in "${MEMORY_ENVS[@]}"; do for s in "${SEEDS[@]}"; do
          run "dagger_memory_${env}_realistic_s$s" --algo dagger --env "$env" --env-kwargs realism=typical \
            --expert privileged-clik:horizon=2 --seed "$s" "${SHORT[@]}" "${MEMORY[@]}"
        done; done ;;
      realistic-dagger-memory-long)  # train.py's default budget: 10 rounds of 8000 gradient steps
        for env in "${MEMORY_ENVS[@]}"; do for s in "${SEEDS[@]}"; do
          run "dagger_memory_long_${env}_realistic_s$s" --algo dagger --env "$env" --env-kwargs realism=typical \
            --expert privileged-clik:horizon=2 --seed "$s" "${MEMORY[@]}"
        done; done ;;
      realistic-dagger-near-singular)  # students of the singularities: trained and chosen near them
        for s in "${SEEDS[@]}"; do for env in "${ENVS[@]}"; do
          run "dagger_near_singular_${env}_realistic_s$s" --algo dagger --env "$env" \
            --env-kwargs realism=typical reference_distribution=near-singular --expert "$NEAR_SINGULAR_TEACHER" \
            --seed "$s" --validation-suite near-singular-validation "${SHORT[@]}" "${MEMORY[@]}"
        done; done ;;
      realistic-dagger-mpc)
        for s in "${MPC_SEEDS[@]}"; do for env in "${ENVS[@]}"; do
          run "dagger_mpc_${env}_realistic_s$s" --algo dagger --env "$env" --env-kwargs realism=typical \
            --expert mpc --seed "$s" "${MEMORY[@]}"
        done; done ;;
      realistic-dagger-mpc-near-singular)  # the MPC's students of the singularities, trained and chosen near them (SHORT: its labels cost a QP each)
        for s in "${MPC_SEEDS[@]}"; do for env in "${ENVS[@]}"; do
          run "dagger_mpc_near_singular_${env}_realistic_s$s" --algo dagger --env "$env" \
            --env-kwargs realism=typical reference_distribution=near-singular --expert mpc --seed "$s" \
            --validation-suite near-singular-validation "${SHORT[@]}" "${MEMORY[@]}"
        done; done ;;
      score)  # the students beside the controllers and the PPO agents: baselines/leaderboard.py
        python baselines/leaderboard.py --sweep runs/leaderboard/ideal runs/leaderboard/realistic "$OUT" \
          --sim kinematic ;;
      *) echo "unknown part $p"; exit 2 ;;
    esac
  done
done
