#!/usr/bin/env bash
# Remakes the shipped HTP weights (models/htp.safetensors) from fresh ones, on the training plans
# only (never `test/`), in about 46 minutes on 2 cores: behaviour cloning of CoScan with 2 DAgger
# rounds, one round of DAgger with the privileged oracle as teacher, then 107 MAPPO updates of 16
# episodes each. Usage: deploy/local/train-htp.sh [RUN_PREFIX] (default `htp`); the weights end
# in runs/<prefix>-mappo/htp.safetensors. A cloning stage whose output exists is not run again;
# the MAPPO stage resumes from its checkpoint. The shipped file's MAPPO stage used sample
# minibatches, the default then; decision minibatches (the default now) gave an equally good
# file from the same student (models/README.md, "Decision minibatches"). Add
# `minibatch_by: sample` under `ppo:` in models/htp-finetune.yaml for the old stage.
set -euo pipefail
cd "$(dirname "$0")/../.."
prefix="${1:-htp}"
cargo build --release -p mantm-learner
mantm=./target/release/mantm
plans=(--maps ../shared/floorplans/train --procedural 8)
clone=(--horizon 0 --agents 2,3,4 --max-updates 0 --eval-episodes 8 --dagger-episodes 64 --dagger-epochs 3 --fresh)
if [ ! -f "runs/$prefix-coscan/htp-dagger-2.safetensors" ]; then
  "$mantm" train --local --name "$prefix-coscan" "${plans[@]}" "${clone[@]}" \
    --teacher coscan --bc-episodes 96 --bc-epochs 10 --dagger-rounds 2 --seed 81
fi
if [ ! -f "runs/$prefix-oracle/htp-dagger-1.safetensors" ]; then
  "$mantm" train --local --name "$prefix-oracle" "${plans[@]}" "${clone[@]}" \
    --init "runs/$prefix-coscan/htp-dagger-2.safetensors" --teacher oracle --bc-episodes 64 --bc-epochs 3 --dagger-rounds 1 --seed 82
fi
"$mantm" train --local --name "$prefix-mappo" "${plans[@]}" --horizon 300 --agents 3,4 \
  --init "runs/$prefix-oracle/htp-dagger-1.safetensors" --config models/htp-finetune.yaml \
  --episodes-per-update 16 --max-updates 107 --minutes 120 --eval-every 5 --eval-episodes 6 --seed 84
echo "weights: runs/$prefix-mappo/htp.safetensors"
