#!/usr/bin/env bash
# The horizon-bootstrap ablation of models/README.md: the same MAPPO fine-tune of the shipped
# weights with the horizon as a termination (`ppo.bootstrap_at_horizon: false`) and as a
# truncation (`true`), on the training plans only, then both on the paired training set (every
# `train/` plan, 3 episodes, seed 300, 300 steps) at N = 3 and 4. About 45 minutes on 2 cores.
# Usage: deploy/local/ablate-horizon-bootstrap.sh [OUT] (default runs/ablate-bootstrap).
set -euo pipefail
cd "$(dirname "$0")/../.."
out="${1:-runs/ablate-bootstrap}"
mkdir -p "$out"
cargo build --release -p mantm-learner
mantm=./target/release/mantm
for v in false true; do
  cat > "$out/bootstrap-$v.yaml" <<YAML
ppo:
  actor_lr: 0.00005
  critic_lr: 0.0005
  critic_warmup_updates: 5
  target_kl: 0.02
  bootstrap_at_horizon: $v
YAML
  "$mantm" train --local --name "bootstrap-$v" --runs-dir "$out" --maps ../shared/floorplans/train --procedural 8 \
    --horizon 300 --agents 3,4 --init models/htp.safetensors --config "$out/bootstrap-$v.yaml" \
    --episodes-per-update 16 --max-updates 24 --minutes 120 --eval-every 0 --seed 90 --fresh
  for n in 3 4; do
    "$mantm" eval --planner "htp:$out/bootstrap-$v/htp.safetensors" --maps ../shared/floorplans/train \
      --agents "$n" --episodes 3 --seed 300 --horizon 300 --json "$out/eval-$v-$n.json"
  done
done
echo "paired results: $out/eval-{false,true}-{3,4}.json (same maps and seeds, episode by episode)"
