#!/usr/bin/env bash
# Sequential queue of the baseline runs (one training process at a time, niced).
#   nohup bash scripts/run_baselines.sh > runs/baselines_queue.log 2>&1 &
# Env overrides: ENV_STEPS (300000), SEEDS ("0 1 2"), ALGOS ("shield_ppo"),
# OUT_ROOT (benchmarks/results/runs), COMMIT=1 to git-commit each finished run's small files.
# Order: every algo for seed 0, then seed 1, then seed 2. A run whose result.json exists is
# skipped; an interrupted run resumes from its checkpoint.
set -u
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
ENV_STEPS=${ENV_STEPS:-300000}
SEEDS=${SEEDS:-"0 1 2"}
ALGOS=${ALGOS:-"shield_ppo"}
OUT_ROOT=${OUT_ROOT:-benchmarks/results/runs}
COMMIT=${COMMIT:-0}
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1

for seed in $SEEDS; do
  for algo in $ALGOS; do
    out="$OUT_ROOT/$algo/seed$seed"
    if [ -f "$out/result.json" ]; then echo "skip $out (done)"; continue; fi
    resume=""
    [ -f "$out/checkpoint.pt" ] && resume="--resume"
    echo "$(date -u +%FT%TZ) start $algo seed $seed"
    nice -n 5 "$PY" scripts/train_baseline.py --algo "$algo" --seed "$seed" \
      --env-steps "$ENV_STEPS" --out "$out" --no-progress $resume || { echo "FAILED $out"; continue; }
    echo "$(date -u +%FT%TZ) done $algo seed $seed"
    if [ "$COMMIT" = 1 ]; then
      for i in 1 2 3 4 5 6 7 8 9 10; do
        [ -f .git/index.lock ] || break
        sleep 3
      done
      git add "$out/result.json" "$out/curve.jsonl" "$out/train_log.jsonl" "$out/policy.pt" \
        && git commit -m "Baseline run $algo seed $seed ($ENV_STEPS env steps)" -- \
          "$out/result.json" "$out/curve.jsonl" "$out/train_log.jsonl" "$out/policy.pt" \
        || echo "commit failed for $out"
    fi
  done
done
echo "$(date -u +%FT%TZ) queue finished"
