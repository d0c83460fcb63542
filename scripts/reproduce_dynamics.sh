#!/usr/bin/env bash
# Every figure of the dynamics issue, from the paper-scale dataset in DATA (see
# generate_paper_dataset.sh): train SQPD-Net and the MLP baseline (in parallel, one core each),
# evaluate all four backends on test_known and test_unknown, the equivariance study, the service
# benchmark. Outputs go to RUNS. Usage: scripts/reproduce_dynamics.sh [DATA] [RUNS] [EPOCHS]
set -euo pipefail
DATA="${1:-data}"
RUNS="${2:-runs}"
EPOCHS="${3:-80}"
mkdir -p "$RUNS"
# SQPD-Net: the TrainConfig defaults (symmetric orientation loss, cosine schedule, 80 epochs);
# the MLP baseline: the paper's cosine loss at a constant rate, 60 epochs, as shipped.
sqpd train dynamics --model sqpdnet --train "$DATA/train" --val "$DATA/val" \
  --out "$RUNS/sqpdnet" --epochs "$EPOCHS" --seed 1 --threads 1 \
  > "$RUNS/sqpdnet.train.log" 2>&1 &
sqpd train dynamics --model mlp --train "$DATA/train" --val "$DATA/val" --out "$RUNS/mlp" \
  --epochs 60 --orientation-loss cosine --lr-schedule constant --seed 1 --threads 1 \
  > "$RUNS/mlp.train.log" 2>&1 &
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
