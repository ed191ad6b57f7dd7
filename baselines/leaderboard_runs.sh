#!/usr/bin/env bash
# The PPO runs of RESULTS.md's leaderboard, both tracks, one after the other (a finished run is skipped).
# Usage: bash baselines/leaderboard_runs.sh [ideal|realistic|near-singular]... (default ideal and realistic). Every run: the large-batch PPO of
# baselines/leaderboard.yaml with the precision settings (--variant precision / precision-residual), random
# references, TIMESTEPS steps on the ideal track (default 1 M; the pure agents of the circle and the figure-eight
# LONG_TIMESTEPS, default 4 M: at 1 M their curves were still falling) and REALISTIC_TIMESTEPS on the realistic one
# (default 500 k): what the two cores allowed in one session beside the students' runs.
# Ideal track: the arm is the controllers' model. Realistic track: realism=typical (a new calibration draw each
# episode, delay, lag, noise). The residual base is the adaptive DLS on both tracks (the stateful delay-compensated
# CLIK cannot be a residual's base: ur3_gym.policies.residual.make_base).
# near-singular: the gated residual agents (--variant near-singular-residual, NEAR_SINGULAR_TIMESTEPS steps, default
# 300 k, seeds NEAR_SINGULAR_SEEDS), both tracks, trained on near-singular references (reference_distribution) and
# selected on the near-singular validation suite, into $OUT/near_singular/<track>.
# Then: python baselines/leaderboard.py --sweep runs/leaderboard --track ideal (and --track realistic), and for the
# gated residuals python baselines/leaderboard.py --near-singular --sweep runs/leaderboard/near_singular/ideal
# runs/leaderboard/near_singular/realistic.
set -euo pipefail
cd "$(dirname "$0")/.."
# One torch thread a run: this script runs beside imitation_runs.sh (and more) on the machine's cores, where two
# threads on busy cores spin against each other (README, Training).
export UR3_GYM_TORCH_THREADS=${UR3_GYM_TORCH_THREADS:-1}
OUT=${OUT:-runs/leaderboard}
TIMESTEPS=${TIMESTEPS:-1000000}
REALISTIC_TIMESTEPS=${REALISTIC_TIMESTEPS:-500000}
LONG_TIMESTEPS=${LONG_TIMESTEPS:-4000000}
NEAR_SINGULAR_TIMESTEPS=${NEAR_SINGULAR_TIMESTEPS:-300000}
NEAR_SINGULAR_SEEDS=${NEAR_SINGULAR_SEEDS:-0 1 2}
ENVS=(UR3LineTracking-v0 UR3CircleTracking-v0 UR3FigureEightTracking-v0)
SEEDS=(0 1 2)
DLS=clik-adaptive-dls:gain=10,damping=0.05,eps=0.05

run() {  # run FOLDER ARGS...: train.py into FOLDER unless it finished there
  local dir=$1; shift
  if [[ -f $dir/status.json ]] && grep -q '"state": "finished"' "$dir/status.json"; then
    echo "skip $dir (finished)"; return
  fi
  mkdir -p "$(dirname "$dir")"
  echo "== $dir ($(date -Is), load $(cut -d' ' -f1-3 /proc/loadavg))"
  python train.py --algo ppo --sim kinematic --config baselines/leaderboard.yaml \
    --no-progress --overwrite --out "$dir" "$@" > "$dir.log" 2>&1 || { echo "failed: $dir (see $dir.log)"; return 0; }
  tail -n 1 "$dir.log"
}

for track in "${@:-ideal realistic}"; do
  for t in $track; do
    if [[ $t == near-singular ]]; then  # the gated residual agents of RESULTS.md's near-singular section
      for g in ideal realistic; do
        kwargs=(randomize=true reference_distribution=near-singular); [[ $g == realistic ]] && kwargs+=(realism=typical)
        for env in "${ENVS[@]}"; do for s in $NEAR_SINGULAR_SEEDS; do
          run "$OUT/near_singular/$g/ppo_${env}_gated_residual_s$s" --env "$env" --env-kwargs "${kwargs[@]}" \
            --variant near-singular-residual --residual "$DLS" --residual-scale 0.5 --seed "$s" \
            --timesteps "$NEAR_SINGULAR_TIMESTEPS"
        done; done
      done
      continue
    fi
    case $t in
      ideal) kwargs=(randomize=true); base=$DLS; steps=$TIMESTEPS ;;
      realistic) kwargs=(randomize=true realism=typical); base=$DLS; steps=$REALISTIC_TIMESTEPS ;;
      *) echo "unknown track $t"; exit 2 ;;
    esac
    for env in "${ENVS[@]}"; do for s in "${SEEDS[@]}"; do
      pure_steps=$steps
      if [[ $t == ideal && $env != UR3LineTracking-v0 ]]; then pure_steps=$LONG_TIMESTEPS; fi
      run "$OUT/$t/ppo_${env}_pure_s$s" --env "$env" --env-kwargs "${kwargs[@]}" --variant precision --seed "$s" \
        --timesteps "$pure_steps"
      run "$OUT/$t/ppo_${env}_residual_s$s" --env "$env" --env-kwargs "${kwargs[@]}" --variant precision-residual \
        --residual "$base" --seed "$s" --timesteps "$steps"
    done; done
  done
done
