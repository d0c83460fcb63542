#!/usr/bin/env bash
# Every figure of the dynamics issue, from the paper-scale dataset in DATA (see
# generate_paper_dataset.sh): train SQPD-Net and the MLP baseline (in parallel, one core each),
# evaluate all four backends on test_known and test_unknown, the equivariance study, the service
# benchmark. Outputs go to RUNS. Usage: scripts/reproduce_dynamics.sh [DATA] [RUNS] [EPOCHS]
set -euo pipefail
DATA="${1:-data}"
RUNS="${2:-runs}"
EPOCHS="${3:-60}"
mkdir -p "$RUNS"
for model in sqpdnet mlp; do
  sqpd train dynamics --model "$model" --train "$DATA/train" --val "$DATA/val" \
    --out "$RUNS/$model" --epochs "$EPOCHS" --batch-size 32 --seed 1 --threads 1 \
    > "$RUNS/$model.train.log" 2>&1 &
done
wait
for split in test_known test_unknown; do
  sqpd eval dynamics --data "$DATA/$split" --sqpdnet "$RUNS/sqpdnet/best.pt" \
    --mlp "$RUNS/mlp/best.pt" --json "$RUNS/eval_$split.json" --plot "$RUNS/eval_$split.png" \
    > "$RUNS/eval_$split.log" 2>&1 &
done
wait
sqpd eval equivariance --data "$DATA/val" --checkpoint "$RUNS/sqpdnet/best.pt" \
  --json "$RUNS/equivariance.json" --plot "$RUNS/equivariance.png" > "$RUNS/equivariance.log" 2>&1
sqpd bench --checkpoint "$RUNS/sqpdnet/best.pt" --json "$RUNS/bench.json" > "$RUNS/bench.log" 2>&1
