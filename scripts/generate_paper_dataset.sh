#!/usr/bin/env bash
# The paper-scale dataset (appendix D.2): 12000 / 1200 / 1200 train / val / test tuples on known
# objects, plus 1200 test tuples on unknown objects (300 per object count 1-4). Seeds are disjoint
# per split. Resumable: re-run after an interruption. Usage: scripts/generate_paper_dataset.sh [DIR] [WORKERS]
set -euo pipefail
DIR="${1:-data}"
WORKERS="${2:-2}"
mkdir -p "$DIR"
run() {  # split tuples set seed
  sqpd generate --out "$DIR/$1" --tuples "$2" --objects 1-4 --set "$3" --seed "$4" \
    --workers "$WORKERS" --json "$DIR/$1.generate.json"
}
run val 1200 known 2
run test_known 1200 known 3
run test_unknown 1200 unknown 4
run train 12000 known 1
