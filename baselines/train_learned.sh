#!/usr/bin/env bash
# Trains the learned agents of baselines/RESULTS.md (configs: ur3_gym/configs/hyperparams.yaml), two runs at
# a time, into runs/; then `python baselines/results.py` scores them and draws the learning curves.
# Budgets fit a 2-core CPU machine: PPO 300k steps (~3 min a run), SAC 30k steps (~8 min a run).
# Usage: bash baselines/train_learned.sh [SIMS] [PPO_SEEDS] [SAC_SEEDS]   (defaults: "kinematic pybullet" "0 1 2" "0 1")
set -euo pipefail
cd "$(dirname "$0")/.."
sims=${1:-"kinematic pybullet"}
ppo_seeds=${2:-"0 1 2"}
sac_seeds=${3:-"0 1"}
mkdir -p runs
jobs=()
for sim in $sims; do
  for env in UR3LineTracking-v0 UR3CircleTracking-v0; do
    for seed in $ppo_seeds; do jobs+=("ppo $env $sim $seed"); done
    for seed in $sac_seeds; do jobs+=("sac $env $sim $seed"); done
  done
done
printf '%s\n' "${jobs[@]}" | xargs -P 2 -L 1 bash -c '
  algo=$0 env=$1 sim=$2 seed=$3
  out=runs/${algo}_${env}_${sim}_s${seed}
  if grep -qs "\"state\": \"finished\"" "$out/status.json"; then echo "skip $out (done)"; exit 0; fi
  echo "start $out"
  # An unfinished run (failed or interrupted) is started again from scratch.
  python train.py --algo "$algo" --env "$env" --sim "$sim" --seed "$seed" --out "$out" --overwrite --no-progress \
    > "$out.log" 2>&1 || { echo "FAILED $out (see $out.log)"; exit 1; }
  echo "done $out"
'
